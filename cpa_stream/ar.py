"""Batched autoregressive fitting (SPEC §1, AR route).

Series come as ``(B, N)`` arrays (one series per row; 1-D input is one series).
Models are returned as monic lag polynomials ``A = [1, α₁, …, α_p]`` in the
SPEC's sign convention ``A(z⁻¹) y_t = a_t`` — the *negative* of statsmodels'
``AutoReg`` coefficients.

This module is the seed contract; see :class:`ARFit` for the fields every
fitter returns.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import ConstantDataError, InsufficientDataError, InvalidParameterError, NonFiniteDataError

__all__ = ["ARFit", "fit_ar", "check_series"]


@dataclass(frozen=True)
class ARFit:
    """AR models fitted to a batch of series.

    Attributes
    ----------
    ar : ndarray, shape (B, p+1)
        Monic lag polynomials ``[1, α₁, …, α_p]``.
    sigma2 : ndarray, shape (B,)
        Innovation variance estimate, ``RSS / nobs`` (as ``AutoReg``).
    resid : ndarray, shape (B, nobs)
        One-step residuals over the fitted sample.
    order : ndarray of int, shape (B,)
        Order of each row (rows of a lower order are zero-padded in ``ar``).
    nobs : int
        Number of residuals per series (``N - hold_back``).
    mean : ndarray, shape (B,)
        The mean removed from each series before fitting.
    method : str
        ``"ls"``, ``"yule_walker"`` or ``"burg"``.
    """

    ar: np.ndarray
    sigma2: np.ndarray
    resid: np.ndarray
    order: np.ndarray
    nobs: int
    mean: np.ndarray
    method: str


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
    if not np.isfinite(arr).all():
        bad = int((~np.isfinite(arr)).sum())
        raise NonFiniteDataError(f"{name}: {bad} non-finite value(s) (NaN/inf); mark or remove them first")
    if (np.ptp(arr, axis=1) == 0).any():
        raise ConstantDataError(f"{name}: a series is constant (zero variance); no model can be fitted")
    return arr, single


def fit_ar(y, order: int, *, demean: bool = True, hold_back: int | None = None) -> ARFit:
    """Least-squares AR(order) fit of every row of ``y``.

    Equals ``statsmodels`` ``AutoReg(y - y.mean(), lags=order, trend="n")`` with
    ``hold_back=order`` (the default) per row.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> fit = fit_ar(rng.standard_normal((3, 500)), order=2)
    >>> fit.ar.shape
    (3, 3)
    """
    if int(order) != order or order < 1:
        raise InvalidParameterError(f"order must be an integer >= 1, got {order!r}")
    p = int(order)
    hb = p if hold_back is None else int(hold_back)
    if hb < p:
        raise InvalidParameterError(f"hold_back ({hb}) must be >= order ({p})")
    arr, _ = check_series(y, min_length=hb + p + 2)
    mean = arr.mean(axis=1) if demean else np.zeros(arr.shape[0])
    x = arr - mean[:, None]
    n = x.shape[1]
    target = x[:, hb:]
    lags = np.stack([x[:, hb - i : n - i] for i in range(1, p + 1)], axis=2)  # (B, nobs, p)
    gram = np.einsum("bti,btj->bij", lags, lags)
    rhs = np.einsum("bti,bt->bi", lags, target)
    phi = np.linalg.solve(gram, rhs[..., None])[..., 0]
    resid = target - np.einsum("bti,bi->bt", lags, phi)
    nobs = n - hb
    ar = np.concatenate([np.ones((arr.shape[0], 1)), -phi], axis=1)
    return ARFit(
        ar=ar,
        sigma2=np.sum(resid**2, axis=1) / nobs,
        resid=resid,
        order=np.full(arr.shape[0], p),
        nobs=nobs,
        mean=mean,
        method="ls",
    )
