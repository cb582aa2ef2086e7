"""Bootstrap replicate series through one shared model, reduced on the fly to lag products.

The residual bootstrap (docs/methods.md#residual-bootstrap) filters ``B`` innovation series through the
window's own model ``Ĉ/Â`` and refits each replicate. For an AR refit by least
squares, a replicate is needed only through its *lag products*
``c_k = Σ x_t x_{t-k}`` (``k = 0..p``) of the demeaned window, its first
``hold_back`` and last ``p`` samples and its mean: exactly what
:func:`cpa_stream.models.ar.lagged_gram` builds the Gram matrix from. This module
computes those while it filters, in one pass over time that never stores the
``(B, N)`` series.

Why compiled (numba): the filter is a recursion in time. numpy can vectorise it
only across replicates, one Python-level step per sample (:func:`cpa_stream.assess.bootstrap.filter_shared`);
``scipy.signal.lfilter`` runs row by row. The series then had to be written out,
demeaned, zero-padded and Fourier transformed to get ``c_k``. Here each time step
updates all ``B`` replicates in a loop the compiler vectorises (replicates are
the contiguous axis, ``e`` is time-major), and the products accumulate from a
ring buffer of the last ``p + 1`` samples that stays in cache: several times
faster than filtering and FFT lag products, to rounding the same products
(docs/performance-notes.md#bootstrap-replicate-filtering).

The series equal ``lfilter(ma, ar, e[:, b])[burn:]`` (zero initial state, the
first ``burn`` samples discarded), as in :func:`~cpa_stream.assess.bootstrap.filter_shared`,
to rounding (tested).

Examples
--------
>>> import numpy as np
>>> from scipy.signal import lfilter
>>> e = np.random.default_rng(0).standard_normal((250, 3))            # (T, B): time-major
>>> prod = shared_model_products(np.array([1.0, -0.5]), np.ones(1), e, burn=50, max_lag=2, hold_back=2)
>>> x = lfilter([1.0], [1.0, -0.5], e[:, 1])[50:]
>>> x = x - x.mean()
>>> bool(np.isclose(prod.lags[1, 1], x[1:] @ x[:-1])), prod.head.shape, prod.tail.shape
(True, (3, 2), (3, 2))
"""
from __future__ import annotations

import numba
import numpy as np

from cpa_stream.models.ar import LagProducts
from cpa_stream.errors import InvalidParameterError, NonFiniteDataError

__all__ = ["shared_model_products", "warm_up"]


@numba.njit(cache=True, nogil=True)
def _filter_products(ar, ma, e, burn, max_lag, hold_back):  # pragma: no cover (compiled; tested through the wrapper)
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


def shared_model_products(ar, ma, e, *, burn: int, max_lag: int, hold_back: int) -> LagProducts:
    """Filter every column of ``e`` through ``ma/ar`` and return the window's :class:`~cpa_stream.models.ar.LagProducts`.

    Parameters
    ----------
    ar, ma : array_like
        Monic lag polynomials of the one model shared by all replicates
        (``lfilter(ma, ar, ·)``, zero initial state).
    e : ndarray, shape (T, B)
        Innovations, time-major (replicates on the contiguous axis).
    burn : int
        Leading samples discarded; the window is ``T - burn`` samples.
    max_lag : int
        Largest lag ``p`` of the products (and length of the tail).
    hold_back : int
        Leading window samples kept (the LS hold-back, ``>= max_lag``).

    Returns
    -------
    LagProducts
        Of the *demeaned* window: the products are corrected for the mean from
        the raw sums and the window's edges,
        ``Σ (y_t − m)(y_{t−k} − m) = c_k − m (S − H_k) − m (S − T_k) + (N − k) m²``
        with ``H_k``, ``T_k`` the sums of its first and last ``k`` samples.
    """
    ar = np.ascontiguousarray(np.asarray(ar, dtype=float).ravel())
    ma = np.ascontiguousarray(np.asarray(ma, dtype=float).ravel())
    e = np.ascontiguousarray(e, dtype=float)
    if e.ndim != 2:
        raise InvalidParameterError(f"e: expected time-major innovations of shape (T, B), got shape {e.shape}")
    n = e.shape[0] - int(burn)
    if not (0 <= burn and 1 <= max_lag <= hold_back < n):
        raise InvalidParameterError(
            f"burn, max_lag, hold_back: expected 0 <= burn, 1 <= max_lag <= hold_back < window length, "
            f"got burn={burn}, max_lag={max_lag}, hold_back={hold_back} for {e.shape[0]} samples")
    raw, sums, head, tail = _filter_products(ar, ma, e, int(burn), int(max_lag), int(hold_back))
    if not np.isfinite(raw[0]).all():
        raise NonFiniteDataError("e: replicate series overflowed or hold NaN (an unstable model or non-finite "
                                 "innovations)")
    return LagProducts.from_raw(raw, sums, head, tail, n)


def warm_up() -> None:
    """Compile (or load from numba's on-disk cache) the kernel now, not on the first window."""
    shared_model_products(np.array([1.0, -0.5]), np.ones(1), np.zeros((8, 2)) + np.arange(8.0)[:, None],
                          burn=2, max_lag=1, hold_back=1)
