"""Batched autoregressive fitting, the AR route (docs/methods.md#ar-estimators).

Series come as ``(B, N)`` arrays (one series per row; 1-D input is one series,
returned as a batch of one). Models are returned as monic lag polynomials
``A = [1, α₁, …, α_p]`` in the sign convention ``A(z⁻¹) y_t = a_t`` — the
*negative* of statsmodels' ``AutoReg`` coefficients.

Speed comes from the structure of the lagged Gram matrix: with hold-back ``h``,
``G_ij = Σ_{t=h}^{N-1} x_{t-i} x_{t-j}`` is the full-sample lag product
``c_{|i-j|}`` (one FFT per series for all lags) minus head/tail corrections
that touch only the first ``h`` and last ``p`` samples (:func:`lagged_gram`).
Residuals reuse the same FFT. The one-pass solvers of every nested order
(Cholesky for LS and Yule-Walker, Burg's lattice) and order selection live in
:mod:`cpa_stream.models.ar_select`.

Accuracy: solving the normal equations squares the condition number. On
stationary data the fits equal statsmodels to ~1e-14; on a random walk to
~1e-12; on a doubly integrated walk AR(20) coefficients differ by ~1e-8 from
statsmodels' QR-based OLS. A lag that the earlier lags explain to within 1e-10
of its energy raises :class:`~cpa_stream.errors.ConstantDataError` suggesting
``difference=d`` (non-stationary windows are differenced anyway, docs/methods.md#stationarity-tests).

Examples
--------
>>> import numpy as np
>>> rng = np.random.default_rng(0)
>>> fit = fit_ar(rng.standard_normal((3, 500)), order=2)
>>> fit.ar.shape, fit.resid.shape, bool(fit.stable.all())
((3, 3), (3, 498), True)
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property, lru_cache
from typing import Literal

import numpy as np
import scipy.fft as sfft

from cpa_stream.checks import check_choice, check_int
from cpa_stream.errors import (
    ConstantDataError,
    InsufficientDataError,
    InvalidParameterError,
    NonFiniteDataError,
)
from cpa_stream.models.ar_kernels import burg_recursion, nested_coefficients, nested_ls, nested_ls_products, solve_nested
from cpa_stream.models.lagpoly import is_stable

__all__ = ["ARFit", "ARMethod", "METHODS", "fit_ar", "check_series", "prepare_series",
           "LagProducts", "fit_ar_products",
           "row_blocks", "prepare_blocks", "block_gram", "block_residuals", "SeriesBlock",
           "lag_products", "lagged_gram", "ar_residuals", "fft_length"]

ARMethod = Literal["ls", "yule_walker", "burg"]
#: Valid values of ``method``.
METHODS: tuple[str, ...] = ("ls", "yule_walker", "burg")


@dataclass(frozen=True)
class ARFit:
    """AR models fitted to a batch of series.

    Attributes
    ----------
    ar : ndarray, shape (B, p+1)
        Monic lag polynomials ``[1, α₁, …, α_p]``.
    sigma2 : ndarray, shape (B,)
        Innovation variance estimate. ``"ls"``: ``RSS / nobs`` (as ``AutoReg``);
        ``"yule_walker"``: ``r₀ − Σ rₖ ρₖ`` with ``rₖ = Σ x_t x_{t-k} / N``
        (statsmodels ``yule_walker(method="mle")``, squared); ``"burg"``: the mean
        of the squared forward and backward order-p prediction errors,
        ``(1 − k_p²) d_p / (2 (N − p))`` (statsmodels ``burg``).
    resid : ndarray, shape (B, nobs), or None
        One-step residuals ``A(z⁻¹) x_t`` for ``t = hold_back … N-1``; ``None``
        when the fit was asked for none (``residuals=False``, e.g. bootstrap
        replicates that only need the model: a quarter of the selection's time).
    order : ndarray of int, shape (B,)
        Order of each row (rows of a lower order are zero-padded in ``ar``).
    nobs : int
        Number of residuals per series (``N - d - hold_back``).
    mean : ndarray, shape (B,)
        The mean removed from each (differenced) series before fitting.
    method : str
        ``"ls"``, ``"yule_walker"`` or ``"burg"``.
    difference : int
        ``d``: the series was filtered by ``(1 − z⁻¹)^d`` before demeaning.
    hold_back : int or None
        First sample (0-based, of the differenced series) with a residual.
    ic : str or None
        Criterion used for order selection (``None`` for a fixed order).
    ic_table : ndarray, shape (B, max_order), or None
        Criterion of orders ``1..max_order`` per row (order selection only).
    """

    ar: np.ndarray
    sigma2: np.ndarray
    resid: np.ndarray | None
    order: np.ndarray
    nobs: int
    mean: np.ndarray
    method: str
    difference: int = 0
    hold_back: int | None = None
    ic: str | None = None
    ic_table: np.ndarray | None = None

    @cached_property
    def stable(self) -> np.ndarray:
        """``(B,)`` bool: every root of ``A(z)`` strictly inside the unit circle."""
        return np.atleast_1d(is_stable(self.ar))


def check_series(y, min_length: int, name: str = "y") -> tuple[np.ndarray, bool]:
    """Validate a batch of series; return it as ``(B, N)`` float and whether input was 1-D."""
    arr = np.asarray(y, dtype=float)
    single = arr.ndim == 1
    arr = np.atleast_2d(arr)
    if arr.ndim != 2:
        raise InvalidParameterError(f"{name}: expected shape (N,) or (B, N), got {np.shape(y)}")
    if arr.shape[1] < min_length:
        raise InsufficientDataError(
            f"{name}: {arr.shape[1]} samples, but at least {min_length} are needed"
        )
    _row_sums_checked(arr, name)
    return arr, single


def _row_sums_checked(arr: np.ndarray, name: str = "y") -> np.ndarray:
    """Row sums of a finite, non-constant ``(B, N)`` batch (else the errors of :func:`check_series`)."""
    sums = arr.sum(axis=1)  # cheap and propagates NaN/inf; count exactly only when one is seen
    if not np.isfinite(sums).all():
        bad = int((~np.isfinite(arr)).sum())
        raise NonFiniteDataError(f"{name}: {bad} non-finite value(s) (NaN/inf); mark or remove them first")
    if (arr.max(axis=1) == arr.min(axis=1)).any():
        raise ConstantDataError(f"{name}: a series is constant (zero variance); no model can be fitted")
    return sums


def prepare_series(
    y, order: int, hold_back: int, *, demean: bool, difference: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Validate, difference ``d`` times and demean; return ``(x, mean, padded)``.

    ``x`` (B, N - d) is a view of ``padded`` (B, n_fft): the rows followed by
    zeros up to the FFT length :func:`fft_length` ``(N - d + order)``, so the
    spectrum needs no copy. Raises :class:`InvalidParameterError` when ``order``
    is not below the window length and :class:`InsufficientDataError` when fewer
    than ``order + 2`` observations remain after the hold-back (the seed
    contract's minimum, shared with :class:`cpa_stream.models.incremental_ar.IncrementalAR`).
    """
    arr = _as_batch(y)
    n = arr.shape[1] - difference
    after = f" after differencing {difference} time(s)" if difference else ""
    if order >= n:
        raise InvalidParameterError(
            f"order ({order}) must be smaller than the window length, got a window of {n} samples{after}"
        )
    if n - hold_back < order + 2:
        raise InsufficientDataError(
            f"y: {n} samples{after} leave {n - hold_back} observation(s) after hold_back={hold_back}, "
            f"but an AR({order}) model needs at least {order + 2} (order + 2)"
        )
    sums = _row_sums_checked(arr)
    raw = np.diff(arr, n=difference, axis=1) if difference else arr
    if difference and (raw.max(axis=1) == raw.min(axis=1)).any():
        raise ConstantDataError(f"y: a series is constant{after} (zero variance); no model can be fitted")
    if not demean:
        mean = np.zeros(raw.shape[0])
    else:  # the row sums of the undifferenced series are the mean's own pass (np.mean sums the same way)
        mean = raw.mean(axis=1) if difference else sums / n
    padded = np.empty((raw.shape[0], fft_length(n + order)))
    np.subtract(raw, mean[:, None], out=padded[:, :n])
    padded[:, n:] = 0.0
    return padded[:, :n], mean, padded


def _as_batch(y) -> np.ndarray:
    arr = np.atleast_2d(np.asarray(y, dtype=float))
    if arr.ndim != 2 or arr.shape[0] == 0:
        raise InvalidParameterError(f"y: expected shape (N,) or (B, N) with B >= 1, got {np.shape(y)}")
    return arr


#: The (B, N)-sized steps (validation, FFTs, residuals) run on blocks of rows of
#: about this many bytes of padded series, which bounds the temporaries; the
#: small (B, p+1, p+1) algebra runs on the whole batch. Block sizes timed within
#: noise (docs/performance-notes.md#ar-fitting-kernels); retune on a quiet machine.
ROW_BLOCK_BYTES = 2**20
#: Up to this order, lag products and residuals are summed directly in time;
#: above it the FFT is faster (docs/performance-notes.md#ar-fitting-kernels).
DIRECT_MAX_ORDER = 2


def row_blocks(n_rows: int, n_fft: int) -> list[slice]:
    """Slices of at least 16 rows covering ``range(n_rows)``, about :data:`ROW_BLOCK_BYTES` each."""
    step = max(16, ROW_BLOCK_BYTES // (8 * n_fft))
    return [slice(s, min(s + step, n_rows)) for s in range(0, n_rows, step)]


@dataclass(frozen=True)
class SeriesBlock:
    """One block of prepared rows: the demeaned series, its spectrum and its lag products."""

    rows: slice
    x: np.ndarray  # a view of ``padded``
    padded: np.ndarray
    mean: np.ndarray
    spectrum: tuple[np.ndarray, int] | None
    lags: np.ndarray | None  # (b, p+1) full-sample lag products c_0..c_p


def prepare_blocks(y, order: int, hold_back: int, *, demean: bool, difference: int,
                   lags: bool = True) -> list[SeriesBlock]:
    """:func:`prepare_series`, spectrum and lag products of ``y``, block by block.

    A non-finite value is counted over the whole batch, not only its block.
    """
    arr = _as_batch(y)
    n_fft = fft_length(max(arr.shape[1] - difference + order, 1))
    blocks = []
    try:
        for rows in row_blocks(arr.shape[0], n_fft):
            x, mean, padded = prepare_series(arr[rows], order, hold_back, demean=demean, difference=difference)
            spectrum = _spectrum(x, order, padded) if order > DIRECT_MAX_ORDER else None
            blocks.append(SeriesBlock(rows, x, padded, mean, spectrum, lag_products(x, order, spectrum) if lags else None))
    except NonFiniteDataError:
        check_series(arr, min_length=1)  # re-raises with the count over the whole batch
        raise
    return blocks


@dataclass(frozen=True)
class LagProducts:
    """Everything an LS fit of order ``<= p`` with hold-back ``<= h`` needs of a batch of demeaned series.

    Built without the series themselves by
    :func:`cpa_stream.assess.replicates.shared_model_products` (bootstrap replicates);
    :func:`fit_ar_products` and :func:`cpa_stream.models.ar_select.select_ar_order_products`
    fit from it exactly as :func:`fit_ar` / ``select_ar_order`` fit the series.

    Attributes
    ----------
    lags : ndarray, shape (B, p+1)
        Full-sample lag products ``c_0..c_p`` (:func:`lag_products`).
    head : ndarray, shape (B, h)
        The first ``h`` samples.
    tail : ndarray, shape (B, p)
        The last ``p`` samples.
    mean : ndarray, shape (B,)
        The mean removed from each series.
    n : int
        Samples per series.
    """

    lags: np.ndarray
    head: np.ndarray
    tail: np.ndarray
    mean: np.ndarray
    n: int

    @classmethod
    def from_raw(cls, raw: np.ndarray, sums: np.ndarray, head: np.ndarray, tail: np.ndarray, n: int) -> "LagProducts":
        """The products of the *demeaned* series from raw (not demeaned) ones, time-major as the kernels give them.

        ``raw`` ``(p+1, B)`` holds ``c_k = Σ y_t y_{t−k}``, ``sums`` ``(B,)`` the sums, ``head``
        ``(h, B)`` and ``tail`` ``(p, B)`` the first ``h`` and last ``p`` samples; then
        ``Σ (y_t − m)(y_{t−k} − m) = c_k − m (S − H_k) − m (S − T_k) + (N − k) m²``
        with ``H_k``, ``T_k`` the sums of the first and last ``k`` samples.
        """
        max_lag = raw.shape[0] - 1
        mean = sums / n
        k = np.arange(max_lag + 1)[:, None]
        first = np.concatenate([np.zeros((1, sums.size)), np.cumsum(head[:max_lag], axis=0)])  # H_0..H_p
        last = np.concatenate([np.zeros((1, sums.size)), np.cumsum(tail[::-1], axis=0)])       # T_0..T_p
        lags = raw - mean * (sums - first) - mean * (sums - last) + (n - k) * mean**2
        return cls(lags=np.ascontiguousarray(lags.T), head=np.ascontiguousarray((head - mean).T),
                   tail=np.ascontiguousarray((tail - mean).T), mean=mean, n=n)

    def gram(self, p: int, hold_back: int) -> np.ndarray:
        """:func:`lagged_gram` of order ``p`` and ``hold_back``, ``(B, p+1, p+1)``."""
        self.gram_check(p, hold_back)
        have_p = self.lags.shape[1] - 1
        return np.moveaxis(_gram_batch_last(self.lags[:, : p + 1], self.head[:, :hold_back],
                                            self.tail[:, have_p - p :], p, hold_back), 2, 0)

    def gram_check(self, p: int, hold_back: int) -> None:
        """Raise unless these products serve an LS fit of order ``p`` with ``hold_back``."""
        have_p, have_h = self.lags.shape[1] - 1, self.head.shape[1]
        if not (1 <= p <= have_p and p <= hold_back <= have_h):
            raise InvalidParameterError(
                f"p, hold_back: these products serve 1 <= p <= {have_p} and p <= hold_back <= {have_h}, "
                f"got p={p}, hold_back={hold_back}")
        if self.n - hold_back < p + 2:
            raise InsufficientDataError(
                f"y: {self.n} samples leave {self.n - hold_back} observation(s) after hold_back={hold_back}, "
                f"but an AR({p}) model needs at least {p + 2} (order + 2)")


def fit_ar_products(prod: LagProducts, order: int) -> ARFit:
    """LS AR(``order``) fit (hold-back = order) from :class:`LagProducts`: :func:`fit_ar` without the series.

    No residuals (``resid`` is ``None``). Equals ``fit_ar(y, order, residuals=False)``
    of the series the products came from, to rounding (tested).
    """
    p = check_int(order, "order", 1, integral_float=True)
    prod.gram_check(p, p)
    chol, rss = nested_ls_products(prod.lags, prod.head, prod.tail, p, p)
    ar = solve_nested(chol, np.full(chol.shape[0], p))
    return ARFit(ar=ar, sigma2=rss[:, p] / (prod.n - p), resid=None, order=np.full(ar.shape[0], p),
                 nobs=prod.n - p, mean=prod.mean, method="ls", hold_back=p)


def _stack(blocks: list[SeriesBlock], part) -> np.ndarray:
    return np.concatenate([part(b) for b in blocks])


def block_gram(blocks: list[SeriesBlock], p: int, hold_back: int) -> np.ndarray:
    """Lagged Gram matrices of the whole batch, ``(B, p+1, p+1)`` (see :func:`lagged_gram`)."""
    n = blocks[0].x.shape[1]
    return np.moveaxis(_gram_batch_last(_stack(blocks, lambda b: b.lags), _stack(blocks, lambda b: b.x[:, :hold_back]),
                                        _stack(blocks, lambda b: b.x[:, n - p :]), p, hold_back), 2, 0)


def block_residuals(blocks: list[SeriesBlock], ar: np.ndarray, hold_back: int) -> np.ndarray:
    """:func:`ar_residuals` block by block, ``(B, N - hold_back)``.

    The FFT path filters into each block's ``padded`` buffer (the blocks are
    spent afterwards): fresh pages cost more than the arithmetic here (a VM page
    fault per 4 KiB), so the only new batch-sized array is the result.
    """
    n = blocks[0].x.shape[1]
    out = np.empty((ar.shape[0], n - hold_back))
    for b in blocks:
        if b.spectrum is None:
            out[b.rows] = ar_residuals(b.x, ar[b.rows], hold_back)
            continue
        spec, n_fft = b.spectrum
        a_spec = (ar[b.rows] @ _fft_bases(n_fft, ar.shape[1] - 1)[1]).view(np.complex128)
        a_spec *= spec
        np.fft.irfft(a_spec, n=n_fft, axis=1, out=b.padded)
        out[b.rows] = b.padded[:, hold_back:n]
    return out


@lru_cache(maxsize=32)
def _fft_bases(n_fft: int, p: int) -> tuple[np.ndarray, np.ndarray]:
    """Real matrices for lags 0..p of a zero-padded length-``n_fft`` real FFT.

    ``inv`` (F, p+1) turns the power spectrum into lag products; ``fwd`` (p+1, 2F)
    is the interleaved (re, im) rfft of a length-(p+1) sequence.
    """
    f = np.arange(n_fft // 2 + 1)
    w = np.full(f.size, 2.0)
    w[0] = 1.0
    if n_fft % 2 == 0:
        w[-1] = 1.0
    ang = 2 * np.pi * np.outer(f, np.arange(p + 1)) / n_fft  # (F, p+1)
    inv = w[:, None] * np.cos(ang) / n_fft
    fwd = np.stack([np.cos(ang.T), -np.sin(ang.T)], axis=2).reshape(p + 1, 2 * f.size)
    for arr in (inv, fwd):
        arr.flags.writeable = False
    return inv, fwd


def fft_length(n: int) -> int:
    """Zero-padded FFT length for ``n`` samples: a power of two unless a 5-smooth length is 20% shorter.

    numpy's pocketfft ran 1024 points ~40% faster than 1008 or 1040.
    """
    fast = sfft.next_fast_len(n, real=True)
    pow2 = 1 << (n - 1).bit_length()
    return pow2 if pow2 <= 1.2 * fast else fast


def _spectrum(x: np.ndarray, p: int, padded: np.ndarray | None = None) -> tuple[np.ndarray, int]:
    """rfft of every row zero-padded to a fast length >= N + p (no circular wrap for lags <= p).

    ``padded``, when given, already holds the rows and their zero padding.
    """
    if padded is None or padded.shape[1] < x.shape[1] + p:
        padded = np.zeros((x.shape[0], fft_length(x.shape[1] + p)))
        padded[:, : x.shape[1]] = x
    return np.fft.rfft(padded, axis=1), padded.shape[1]  # numpy's pocketfft beat scipy.fft 2x here


def lag_products(x: np.ndarray, p: int, spectrum=None) -> np.ndarray:
    """Full-sample lag products ``c_k = Σ_{t=k}^{N-1} x_t x_{t-k}``, ``k = 0..p``, shape ``(B, p+1)``.

    One zero-padded FFT per row; lags come from a small real matrix product
    with the power spectrum instead of a full inverse FFT. Without a
    ``spectrum`` and for ``p <= DIRECT_MAX_ORDER`` the sums are taken directly.
    """
    if spectrum is None and p <= DIRECT_MAX_ORDER:
        n = x.shape[1]
        return np.stack([np.einsum("bt,bt->b", x[:, k:], x[:, : n - k]) for k in range(p + 1)], axis=1)
    spec, n_fft = spectrum if spectrum is not None else _spectrum(x, p)
    power = np.square(spec.real)
    power += np.square(spec.imag)
    return power @ _fft_bases(n_fft, p)[0]


def lagged_gram(x: np.ndarray, p: int, hold_back: int, spectrum=None) -> np.ndarray:
    """Lagged Gram matrices ``G_ij = Σ_{t=h}^{N-1} x_{t-i} x_{t-j}``, ``i, j = 0..p``, shape ``(B, p+1, p+1)``.

    Index 0 is the regressand (lag 0). The first row is the full-sample lag
    product minus a head sum over the first ``h`` samples,
    ``G_0k = c_k − Σ_{s=k}^{h-1} x_s x_{s-k}``; every diagonal then follows from
    the rank-one edge updates ``G_{i+1,j+1} = G_ij + x_{h-1-i} x_{h-1-j} − x_{N-1-i} x_{N-1-j}``,
    which touch only the first ``h`` and last ``p`` samples.
    Equals the direct ``X.T @ X`` of the lag matrix to rounding (tested).
    """
    n = x.shape[1]
    return np.moveaxis(_gram_batch_last(lag_products(x, p, spectrum), x[:, :hold_back], x[:, n - p :], p, hold_back),
                       2, 0)


def _gram_batch_last(lags: np.ndarray, head: np.ndarray, tail: np.ndarray, p: int, h: int) -> np.ndarray:
    """:func:`lagged_gram` from lag products and edge samples, as a contiguous ``(p+1, p+1, B)`` array.

    Batch last: every slice below is a run of whole rows.
    """
    row0 = lags.copy()
    for k in range(min(p, h - 1) + 1):
        row0[:, k] -= np.einsum("bt,bt->b", head[:, k:], head[:, : h - k])
    u = np.ascontiguousarray(head[:, ::-1][:, :p].T)  # x_{h-1-l}, l = 0..p-1
    v = np.ascontiguousarray(tail[:, ::-1].T)  # x_{N-1-l}
    gram = np.empty((p + 1, p + 1, lags.shape[0]))
    gram[0] = row0.T
    for i in range(1, p + 1):
        row = gram[i, i:]
        np.multiply(u[i - 1], u[i - 1 : p], out=row)
        row -= v[i - 1] * v[i - 1 : p]
        row += gram[i - 1, i - 1 : p]
    lower = np.tril_indices(p + 1, -1)
    gram[lower] = gram[lower[::-1]]
    return gram


def ar_residuals(x: np.ndarray, ar: np.ndarray, hold_back: int, spectrum=None) -> np.ndarray:
    """One-step residuals ``A(z⁻¹) x_t`` for ``t = hold_back … N-1``, shape ``(B, N - hold_back)``.

    A linear convolution through the series' (possibly shared) zero-padded FFT;
    without a ``spectrum`` and for ``p <= DIRECT_MAX_ORDER``, a sum over lags.
    """
    n = x.shape[1]
    p = ar.shape[1] - 1
    if spectrum is None and p <= DIRECT_MAX_ORDER:
        resid = x[:, hold_back:].copy()
        for i in range(1, p + 1):
            resid += ar[:, i, None] * x[:, hold_back - i : n - i]
        return resid
    spec, n_fft = spectrum if spectrum is not None else _spectrum(x, p)
    if n_fft < n + p:  # a spectrum made for a lower order would wrap around
        spec, n_fft = _spectrum(x, p)
    a_spec = (ar @ _fft_bases(n_fft, p)[1]).view(np.complex128)
    a_spec *= spec
    return np.fft.irfft(a_spec, n=n_fft, axis=1)[:, hold_back:n]


def _yule_walker_gram(lags: np.ndarray, n: int) -> np.ndarray:
    """Toeplitz matrices ``r_{|i-j|}`` with ``r_k = c_k / N`` (statsmodels ``method="mle"``)."""
    p = lags.shape[1] - 1
    lag = np.abs(np.arange(p + 1)[:, None] - np.arange(p + 1)[None, :])
    return np.moveaxis((lags.T / n)[lag], 2, 0)


def fit_ar(
    y,
    order: int,
    *,
    method: ARMethod = "ls",
    demean: bool = True,
    hold_back: int | None = None,
    difference: int = 0,
    residuals: bool = True,
) -> ARFit:
    """AR(order) fit of every row of ``y``.

    ``"ls"`` equals statsmodels ``AutoReg(x - x.mean(), lags=order, trend="n",
    hold_back=hold_back)`` per row (params, sigma2, resid); ``"yule_walker"``
    equals ``yule_walker(x, order, method="mle")``; ``"burg"`` equals ``burg(x, order)``.
    Yule-Walker and Burg estimate from the whole (differenced, demeaned) series;
    for them ``hold_back`` only sets where the residuals start.

    Parameters
    ----------
    y : array_like, shape (N,) or (B, N)
    order : int
        ``p >= 1``.
    method : {"ls", "yule_walker", "burg"}
    demean : bool
        Remove each row's mean (after differencing) first.
    hold_back : int, optional
        First sample used as a regressand (``>= order``; default ``order``).
    difference : int
        Apply ``(1 − z⁻¹)^d`` before demeaning (non-stationary windows, docs/methods.md#stationarity-tests).
    residuals : bool
        Compute ``resid`` (else it is ``None``).

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(1)
    >>> walk = np.cumsum(rng.standard_normal(400))
    >>> fit = fit_ar(walk, order=1, method="burg", difference=1)
    >>> fit.difference, fit.nobs
    (1, 398)
    """
    p = check_int(order, "order", 1, integral_float=True)
    check_choice(method, "method", METHODS)
    d = check_int(difference, "difference", 0, integral_float=True)
    hb = p if hold_back is None else check_int(hold_back, "hold_back", 0, integral_float=True)
    if hb < p:
        raise InvalidParameterError(f"hold_back must be >= order ({p}), got {hb}")
    blocks = prepare_blocks(y, p, hb, demean=demean, difference=d, lags=method != "burg")
    n = blocks[0].x.shape[1]
    if method == "burg":
        fits = [burg_recursion(b.x, p) for b in blocks]
        ar, sigma2 = (np.concatenate([f[i][:, -1] for f in fits]) for i in (0, 1))
    else:
        gram = block_gram(blocks, p, hb) if method == "ls" else _yule_walker_gram(_stack(blocks, lambda b: b.lags), n)
        chol, rss = nested_ls(gram)
        ar = nested_coefficients(chol, np.full(gram.shape[0], p))
        sigma2 = rss[:, p] / (n - hb) if method == "ls" else rss[:, p]
    return ARFit(
        ar=ar,
        sigma2=sigma2,
        resid=block_residuals(blocks, ar, hb) if residuals else None,
        order=np.full(ar.shape[0], p),
        nobs=n - hb,
        mean=_stack(blocks, lambda b: b.mean),
        method=method,
        difference=d,
        hold_back=hb,
    )
