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
updates a block of replicates in a loop the compiler vectorises (replicates are
the contiguous axis, ``e`` is time-major), and the products accumulate from a
ring buffer of the last ``p + 2`` samples of the block that stays in cache:
several times faster than filtering and FFT lag products, to rounding the same
products (docs/performance-notes.md#bootstrap-replicate-filtering). The loads
and stores of the accumulators bound the loop, so it takes four AR lags and two
time steps of lag products per pass. With ``index`` the kernel also gathers the
resampled residuals itself, so the nonparametric bootstrap never writes its
``(T, B)`` innovations out either.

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

from cpa_stream.assess.resample_indices import warm_up as resample_indices_warm_up
from cpa_stream.models.ar import LagProducts
from cpa_stream.models.ar_kernels import nested_ls_products, solve_nested
from cpa_stream.errors import InvalidParameterError, NonFiniteDataError

__all__ = ["shared_model_products", "warm_up"]


#: replicates filtered together: their ring buffers stay in cache over the whole series
_BLOCK = 256


@numba.njit(cache=True, nogil=True)
def _recursion_step(cur, ring, innov, ar, ma, t):  # pragma: no cover (compiled)
    """``cur`` ← ``Σ ma_j e_{t−j} − Σ ar_j y_{t−j}`` (``cur`` holds ``e_t`` on entry); four AR lags per pass."""
    ring_len, q = ring.shape[0], ma.size - 1
    width = cur.size
    for j in range(1, min(q, t) + 1):
        c, ej = ma[j], innov[(t - j) % (q + 1)]
        for b in range(width):
            cur[b] += c * ej[b]
    top, j = min(ar.size - 1, t), 1
    while j + 3 <= top:
        c1, c2, c3, c4 = ar[j], ar[j + 1], ar[j + 2], ar[j + 3]
        p1, p2 = ring[(t - j) % ring_len], ring[(t - j - 1) % ring_len]
        p3, p4 = ring[(t - j - 2) % ring_len], ring[(t - j - 3) % ring_len]
        for b in range(width):
            cur[b] -= (c1 * p1[b] + c2 * p2[b]) + (c3 * p3[b] + c4 * p4[b])
        j += 4
    for j in range(j, top + 1):
        c, prev = ar[j], ring[(t - j) % ring_len]
        for b in range(width):
            cur[b] -= c * prev[b]


@numba.njit(cache=True, nogil=True)
def _add_products(lags, ring, t, w, n, max_lag):  # pragma: no cover (compiled)
    """Add the window's lag products of times ``w − 1`` and ``w`` (``w`` odd), or of ``w`` alone (the last, even ``w``)."""
    ring_len, width = ring.shape
    cur = ring[t % ring_len]
    if w % 2 == 1:
        old = ring[(t - 1) % ring_len]
        for k in range(min(max_lag, w) + 1):
            p0, lk = ring[(t - k) % ring_len], lags[k]
            if k < w:
                p1 = ring[(t - 1 - k) % ring_len]
                for b in range(width):
                    lk[b] += old[b] * p1[b] + cur[b] * p0[b]
            else:
                for b in range(width):
                    lk[b] += cur[b] * p0[b]
    elif w == n - 1:
        for k in range(min(max_lag, w) + 1):
            p0, lk = ring[(t - k) % ring_len], lags[k]
            for b in range(width):
                lk[b] += cur[b] * p0[b]


@numba.njit(cache=True, nogil=True)
def _filter_products(ar, ma, e, pool, index, gather, burn, max_lag, hold_back):  # pragma: no cover (compiled; tested through the wrapper)
    """Raw (not demeaned) lag products, sums, first ``hold_back`` and last ``max_lag`` window samples, and
    whether every index was in range.

    The innovations at time ``t`` are ``e[t]``, or with ``gather`` ``pool[index[t]]``
    (the resampled residuals, gathered here instead of stored as a ``(T, B)`` array).
    Replicates go through in blocks of :data:`_BLOCK`.
    """
    t_len, rows = index.shape if gather else e.shape
    n, q = t_len - burn, ma.size - 1
    ring_len = max(ar.size - 1, max_lag) + 2
    lags, sums = np.zeros((max_lag + 1, rows)), np.zeros(rows)
    head, tail = np.empty((hold_back, rows)), np.empty((max_lag, rows))
    for lo in range(0, rows, _BLOCK):
        hi = min(rows, lo + _BLOCK)
        width = hi - lo
        ring, innov = np.zeros((ring_len, width)), np.zeros((q + 1, width))  # the last samples and innovations
        blags, bsums = np.zeros((max_lag + 1, width)), np.zeros(width)
        for t in range(t_len):
            cur, et = ring[t % ring_len], innov[t % (q + 1)]
            if gather:
                it = index[t, lo:hi]
                for b in range(width):
                    i = it[b]
                    if i < 0 or i >= pool.size:
                        return lags, sums, head, tail, False
                    et[b] = pool[i]
            else:
                et[:] = e[t, lo:hi]
            for b in range(width):
                cur[b] = ma[0] * et[b]
            _recursion_step(cur, ring, innov, ar, ma, t)
            w = t - burn
            if w < 0:
                continue
            _add_products(blags, ring, t, w, n, max_lag)
            for b in range(width):
                bsums[b] += cur[b]
            if w < hold_back:
                head[w, lo:hi] = cur
            if w >= n - max_lag:
                tail[w - (n - max_lag), lo:hi] = cur
        lags[:, lo:hi] = blags
        sums[lo:hi] = bsums
    return lags, sums, head, tail, True


def shared_model_products(ar, ma, e, *, burn: int, max_lag: int, hold_back: int, index=None) -> LagProducts:
    """Filter every column of ``e`` through ``ma/ar`` and return the window's :class:`~cpa_stream.models.ar.LagProducts`.

    Parameters
    ----------
    ar, ma : array_like
        Monic lag polynomials of the one model shared by all replicates
        (``lfilter(ma, ar, ·)``, zero initial state).
    e : ndarray, shape (T, B), or shape (M,) with ``index``
        Innovations, time-major (replicates on the contiguous axis); with
        ``index``, the pool they are drawn from.
    burn : int
        Leading samples discarded; the window is ``T - burn`` samples.
    max_lag : int
        Largest lag ``p`` of the products (and length of the tail).
    hold_back : int
        Leading window samples kept (the LS hold-back, ``>= max_lag``).
    index : ndarray of int, shape (T, B), optional
        The innovations are ``e[index]``, gathered while filtering rather than
        stored (the resampled residuals of the nonparametric bootstrap).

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
    gather = index is not None
    if gather:   # e is the pool, the kernel reads e[index]
        pool, e, index = e, np.zeros((0, 0)), np.ascontiguousarray(index)
        if pool.ndim != 1 or index.ndim != 2 or index.dtype.kind not in "iu":
            raise InvalidParameterError(f"e, index: expected a pool of shape (M,) and integer indices of shape (T, B), "
                                        f"got shapes {pool.shape} and {index.shape} ({index.dtype})")
    else:
        pool, index = np.zeros(1), np.zeros((0, 0), dtype=np.int32)
        if e.ndim != 2:
            raise InvalidParameterError(f"e: expected time-major innovations of shape (T, B), got shape {e.shape}")
    t_len = (index if gather else e).shape[0]
    n = t_len - int(burn)
    if not (0 <= burn and 1 <= max_lag <= hold_back < n):
        raise InvalidParameterError(
            f"burn, max_lag, hold_back: expected 0 <= burn, 1 <= max_lag <= hold_back < window length, "
            f"got burn={burn}, max_lag={max_lag}, hold_back={hold_back} for {t_len} samples")
    raw, sums, head, tail, in_range = _filter_products(ar, ma, e, pool, index, gather, int(burn), int(max_lag),
                                                       int(hold_back))
    if not in_range:
        raise InvalidParameterError(f"index: expected indices into the {pool.size} innovations of e, "
                                    f"got {index.min()}..{index.max()}")
    if not np.isfinite(raw[0]).all():
        raise NonFiniteDataError("e: replicate series overflowed or hold NaN (an unstable model or non-finite "
                                 "innovations)")
    return LagProducts.from_raw(raw, sums, head, tail, n)


def warm_up() -> None:
    """Compile (or load from numba's on-disk cache) the replicate path's kernels now, not on the first window:
    this module's, the resampling indices' and the nested LS refit's."""
    resample_indices_warm_up()
    nested_ls_products(np.array([[2.0, 0.5]]), np.array([[0.1]]), np.array([[0.2]]), 1, 1)
    solve_nested(np.array([[[1.0, 0.0], [0.5, 1.0]]]), np.array([1]))
    shared_model_products(np.array([1.0, -0.5]), np.ones(1), np.zeros((8, 2)) + np.arange(8.0)[:, None],
                          burn=2, max_lag=1, hold_back=1)
    shared_model_products(np.array([1.0, -0.5]), np.ones(1), np.arange(3.0), index=np.arange(16, dtype=np.int32).reshape(8, 2) % 3,
                          burn=2, max_lag=1, hold_back=1)
