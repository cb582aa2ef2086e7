"""Replicate series through a pure AR model *per replicate*, reduced on the fly to lag products.

The second level of the fast double bootstrap (:mod:`cpa_stream.assess.bootstrap`,
``fdb_*`` intervals, docs/validation.md#fast-double-bootstrap) draws one series from
each first-level replicate's own fitted AR model. It is
:func:`cpa_stream.assess.replicates.shared_model_products` with the coefficients
varying across the contiguous replicate axis: one compiled pass over time that
keeps a ring buffer of the last ``p + 1`` samples and never stores the series.

Examples
--------
>>> import numpy as np
>>> from scipy.signal import lfilter
>>> e = np.random.default_rng(0).standard_normal((250, 2))            # (T, B): time-major
>>> ar = np.array([[1.0, -0.5, 0.0], [1.0, 0.2, -0.3]])
>>> prod = row_model_products(ar, e, burn=50, max_lag=2, hold_back=2)
>>> x = lfilter([1.0], ar[1], e[:, 1])[50:]
>>> x = x - x.mean()
>>> bool(np.isclose(prod.lags[1, 2], x[2:] @ x[:-2]))
True
"""
from __future__ import annotations

import numba
import numpy as np

from cpa_stream.errors import InvalidParameterError, NonFiniteDataError
from cpa_stream.models.ar import LagProducts

__all__ = ["row_model_products"]


@numba.njit(cache=True, nogil=True)
def _filter_products_rows(ar, e, burn, max_lag, hold_back):  # pragma: no cover (compiled; tested through the wrapper)
    """Raw lag products, sums and edges of column ``b`` of ``e`` through ``1/ar[:, b]`` (``ar`` is ``(p+1, B)``)."""
    t_len, rows = e.shape
    n = t_len - burn
    pa = ar.shape[0] - 1
    ring_len = max(pa, max_lag) + 1
    ring = np.zeros((ring_len, rows))
    lags = np.zeros((max_lag + 1, rows))
    sums = np.zeros(rows)
    head = np.empty((hold_back, rows))
    tail = np.empty((max_lag, rows))
    for t in range(t_len):
        cur = ring[t % ring_len]
        et = e[t]
        for b in range(rows):
            cur[b] = et[b]
        for j in range(1, min(pa, t) + 1):
            cj = ar[j]
            prev = ring[(t - j) % ring_len]
            for b in range(rows):
                cur[b] -= cj[b] * prev[b]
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


def row_model_products(ar, e, *, burn: int, max_lag: int, hold_back: int) -> LagProducts:
    """Column ``b`` of ``e`` filtered through ``1/ar[b]`` (zero initial state, ``burn`` discarded), as lag products.

    Parameters
    ----------
    ar : array_like, shape (B, p+1)
        Monic AR polynomials, one per replicate, zero-padded to a common length.
    e : ndarray, shape (T, B)
        Innovations, time-major.
    burn, max_lag, hold_back : int
        As :func:`cpa_stream.assess.replicates.shared_model_products`.

    Returns
    -------
    LagProducts
        Of the demeaned windows (:meth:`~cpa_stream.models.ar.LagProducts.from_raw`).
    """
    a = np.asarray(ar, dtype=float)
    e = np.ascontiguousarray(e, dtype=float)
    if a.ndim != 2 or e.ndim != 2 or a.shape[0] != e.shape[1]:
        raise InvalidParameterError(f"ar, e: expected ar (B, p+1) and time-major e (T, B), got {a.shape} and {e.shape}")
    n = e.shape[0] - int(burn)
    if not (0 <= burn and 1 <= max_lag <= hold_back < n):
        raise InvalidParameterError(
            f"burn, max_lag, hold_back: expected 0 <= burn, 1 <= max_lag <= hold_back < window length, "
            f"got burn={burn}, max_lag={max_lag}, hold_back={hold_back} for {e.shape[0]} samples")
    raw, sums, head, tail = _filter_products_rows(np.ascontiguousarray(a.T), e, int(burn), int(max_lag),
                                                  int(hold_back))
    if not np.isfinite(raw[0]).all():
        raise NonFiniteDataError("e: replicate series overflowed or hold NaN (an unstable model or non-finite "
                                 "innovations)")
    return LagProducts.from_raw(raw, sums, head, tail, n)
