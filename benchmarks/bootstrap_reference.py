"""The bootstrap's AR replicate path as it was before the fused kernels (commit 5d09184), kept as the baseline.

:func:`replicate_fits` is ``cpa_stream.assess.bootstrap._replicate_fits`` of
that commit for the lag-product route (AR refits without nested methods):
numpy draws the resampling indices (``Generator.integers``), gathers a
``(N + N_b, B)`` float array of innovations, the old compiled kernel filters it
and forms the lag products (one time step per pass), and numpy's batched
Gram / Cholesky / back-substitution refit them. ``benchmarks/bootstrap_speed.py``
times it against the library in the same run, and ``tests/test_fused_replicates.py``
checks that the library's replicates equal it.
"""
from __future__ import annotations

import numba
import numpy as np

from cpa_stream.assess import bootstrap as bs
from cpa_stream.models.ar import ARFit, LagProducts
from cpa_stream.models.ar_kernels import nested_coefficients, nested_ls
from cpa_stream.models.ar_select import information_criterion

__all__ = ["replicate_fits", "old_products", "old_refit"]


@numba.njit(cache=False, nogil=True)
def _old_filter_products(ar, ma, e, burn, max_lag, hold_back):  # pragma: no cover (compiled; tested through the wrapper)
    """Raw (not demeaned) lag products, sums, first ``hold_back`` and last ``max_lag`` window samples."""
    t_len, rows = e.shape
    n = t_len - burn
    q, pa = ma.size - 1, ar.size - 1
    ring_len = max(pa, max_lag) + 1
    ring = np.zeros((ring_len, rows))
    lags = np.zeros((max_lag + 1, rows))
    sums = np.zeros(rows)
    head = np.empty((hold_back, rows))
    tail = np.empty((max_lag, rows))
    for t in range(t_len):
        cur = ring[t % ring_len]
        et = e[t]
        m0 = ma[0]
        for b in range(rows):
            cur[b] = m0 * et[b]
        for j in range(1, min(q, t) + 1):
            c = ma[j]
            ej = e[t - j]
            for b in range(rows):
                cur[b] += c * ej[b]
        for j in range(1, min(pa, t) + 1):
            c = ar[j]
            prev = ring[(t - j) % ring_len]
            for b in range(rows):
                cur[b] -= c * prev[b]
        w = t - burn
        if w < 0:
            continue
        for k in range(min(max_lag, w) + 1):
            prev = ring[(t - k) % ring_len]
            lk = lags[k]
            for b in range(rows):
                lk[b] += cur[b] * prev[b]
        for b in range(rows):
            sums[b] += cur[b]
        if w < hold_back:
            head[w, :] = cur
        if w >= n - max_lag:
            tail[w - (n - max_lag), :] = cur
    return lags, sums, head, tail



def old_products(ar, ma, e, burn: int, p: int) -> LagProducts:
    """``shared_model_products(ar, ma, e, burn=burn, max_lag=p, hold_back=p)`` of the old commit."""
    raw, sums, head, tail = _old_filter_products(np.ascontiguousarray(ar, dtype=float), np.ascontiguousarray(ma, dtype=float),
                                                 np.ascontiguousarray(e), int(burn), int(p), int(p))
    n = e.shape[0] - burn
    mean = sums / n
    k = np.arange(p + 1)[:, None]
    first = np.concatenate([np.zeros((1, sums.size)), np.cumsum(head[:p], axis=0)])
    last = np.concatenate([np.zeros((1, sums.size)), np.cumsum(tail[::-1], axis=0)])
    lags = raw - mean * (sums - first) - mean * (sums - last) + (n - k) * mean**2
    return LagProducts(lags=np.ascontiguousarray(lags.T), head=np.ascontiguousarray((head - mean).T),
                       tail=np.ascontiguousarray((tail - mean).T), mean=mean, n=n)


def old_refit(prod: LagProducts, p: int, fixed: bool) -> ARFit:
    """``fit_ar_products`` / ``select_ar_order_products`` (AIC) of the old commit: numpy's batched route."""
    chol, rss = nested_ls(prod.gram(p, p))
    nobs = prod.n - p
    if fixed:
        ar = nested_coefficients(chol, np.full(chol.shape[0], p))
        return ARFit(ar=ar, sigma2=rss[:, p] / nobs, resid=None, order=np.full(ar.shape[0], p), nobs=nobs,
                     mean=prod.mean, method="ls", hold_back=p)
    sigma2_all = rss[:, 1:] / nobs
    table = information_criterion(sigma2_all, nobs, "aic")
    order = np.argmin(table, axis=1) + 1
    ar = nested_coefficients(chol, order)
    return ARFit(ar=ar, sigma2=sigma2_all[np.arange(ar.shape[0]), order - 1], resid=None, order=order, nobs=nobs,
                 mean=prod.mean, method="ls", hold_back=p, ic="aic", ic_table=table)


def replicate_fits(point, config, fixed_order, rng, n: int, burn: int):
    """The old ``_replicate_fits`` (same signature) for the AR lag-product route, nonparametric draws."""
    if not (config.model == "ar" and not bs.needs_nested(config) and config.draw == "nonparametric"):
        raise ValueError("the reference covers the AR lag-product route with nonparametric draws only")
    centred = point.resid - point.resid.mean(axis=1, keepdims=True)
    idx = rng.integers(0, centred.shape[1], size=(n + burn, config.reps), dtype=np.int32)
    e = centred[0][idx]
    p = config.max_order if fixed_order is None else fixed_order
    f = old_refit(old_products(point.ar[0], point.ma[0], e, burn, p), p, fixed_order is not None)
    return bs._Fit(f.ar, np.ones((config.reps, 1)), f.sigma2, np.empty((config.reps, 0)), f.order.astype(int))
