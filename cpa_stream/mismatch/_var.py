"""Vector autoregression by batched least squares, and its simulation (sieve bootstrap helper).

statsmodels' ``VAR`` refuses a single channel, and the sieve needs one code path
for one output and for several, so the fit is a plain least-squares regression
on stacked lags (what ``VAR.fit`` does), order by AIC on a common sample.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy import signal

from cpa_stream.errors import InsufficientDataError, InvalidParameterError

__all__ = ["VARFit", "fit_var", "simulate_var"]


@dataclass(frozen=True)
class VARFit:
    """``x_t = Σ_i A_i x_{t-i} + e_t`` fitted to demeaned channels.

    Attributes
    ----------
    coefs : ndarray, shape (p, k, k)
        ``A_1..A_p`` (empty first axis for order 0).
    resid : ndarray, shape (T, k)
        Residual rows (one row = all channels at one time: resample rows jointly).
    sigma : ndarray, shape (k, k)
        Residual covariance ``RSS / T``.
    order : int
    aic : ndarray, shape (max_order + 1,)
        AIC of orders ``0..max_order`` on the common sample (NaN where not computed).
    mean : ndarray, shape (k,)
    """

    coefs: np.ndarray
    resid: np.ndarray
    sigma: np.ndarray
    order: int
    aic: np.ndarray
    mean: np.ndarray


def _lag_matrix(x: np.ndarray, p: int, hold: int) -> np.ndarray:
    """Rows ``t = hold..N-1`` of ``[x_{t-1}, …, x_{t-p}]`` for ``x`` of shape (N, k)."""
    n = x.shape[0]
    return np.concatenate([x[hold - i : n - i] for i in range(1, p + 1)], axis=1) if p else np.empty((n - hold, 0))


def _ls(x: np.ndarray, p: int, hold: int) -> tuple[np.ndarray, np.ndarray]:
    lags = _lag_matrix(x, p, hold)
    target = x[hold:]
    if p == 0:
        return np.empty((0, x.shape[1], x.shape[1])), target
    beta, *_ = np.linalg.lstsq(lags, target, rcond=None)  # (p*k, k)
    coefs = beta.reshape(p, x.shape[1], x.shape[1]).transpose(0, 2, 1)
    return coefs, target - lags @ beta


def fit_var(x, *, max_order: int = 20, order: int | Literal["aic"] = "aic") -> VARFit:
    """Fit a VAR to the rows (channels) of ``x`` of shape (k, N); order by AIC or fixed.

    Examples
    --------
    >>> import numpy as np
    >>> from scipy import signal
    >>> e = np.random.default_rng(1).standard_normal(2000)
    >>> fit_var(signal.lfilter([1], [1, -0.7], e)[None], max_order=5).order
    1
    """
    arr = np.atleast_2d(np.asarray(x, dtype=float))
    k, n = arr.shape
    if order != "aic" and (int(order) != order or order < 0):
        raise InvalidParameterError(f"order must be 'aic' or an integer >= 0, got {order!r}")
    p_max = int(max_order) if order == "aic" else int(order)
    if n - p_max < 2 * (p_max * k + 1) + 10:
        raise InsufficientDataError(
            f"VAR: {n} samples of {k} channel(s), but order {p_max} needs at least {2 * (p_max * k + 1) + 10 + p_max}"
        )
    mean = arr.mean(axis=1)
    xt = (arr - mean[:, None]).T
    aic = np.full(p_max + 1, np.nan)
    if order == "aic":
        t_common = n - p_max
        for p in range(p_max + 1):
            _, res = _ls(xt, p, p_max)
            _, logdet = np.linalg.slogdet(res.T @ res / t_common)
            aic[p] = logdet + 2.0 * p * k * k / t_common
        p_sel = int(np.nanargmin(aic))
    else:
        p_sel = p_max
    coefs, resid = _ls(xt, p_sel, p_sel)
    return VARFit(coefs=coefs, resid=resid, sigma=resid.T @ resid / resid.shape[0], order=p_sel, aic=aic, mean=mean)


def simulate_var(coefs: np.ndarray, innovations: np.ndarray) -> np.ndarray:
    """Run innovations of shape (B, T, k) through the VAR with zero initial state; same shape out."""
    p = coefs.shape[0]
    if p == 0:
        return innovations.copy()
    b, t_len, k = innovations.shape
    if k == 1:
        den = np.r_[1.0, -coefs[:, 0, 0]]
        return signal.lfilter([1.0], den, innovations[..., 0], axis=1)[..., None]
    # rows of M: A_p^T, …, A_1^T, so that the window x_{t-p..t-1} (a contiguous view per replicate) times M is x̂_t
    m = coefs[::-1].transpose(0, 2, 1).reshape(p * k, k)
    out = np.zeros((b, t_len + p, k))
    out[:, p:] = innovations
    for t in range(p, t_len + p):
        out[:, t] += out[:, t - p : t].reshape(b, p * k) @ m
    return out[:, p:]
