"""Sieve bootstrap of FIR estimates (T4.10–T4.16, T4.28–T4.30; docs/methods.md#sieve-bootstrap).

``v̂ = y − ĝ * u`` is modelled by a VAR (order by AIC); its residual *rows* are
resampled jointly across channels, run through the VAR with a burn-in, added
to the fixed ``ĝ * u`` (open loop: ``u`` is kept) and all B replicates are
re-estimated in one linear solve (:class:`~cpa_stream.mismatch.correlation.FIREstimator`
factors the u-dependent normal matrix once).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Iterator, Literal

import numpy as np
from scipy import fft as sp_fft
from scipy import signal, stats

from cpa_stream.errors import InvalidParameterError
from cpa_stream.mismatch._var import VARFit, fit_var, simulate_var
from cpa_stream.mismatch.correlation import (
    FIREstimator,
    FIRFit,
    _channels,
    fir_response,
)

__all__ = ["SieveFIRResult", "sieve_bootstrap_fir", "sieve_innovations", "first_significant", "summarise"]

#: replicates generated per block, to bound memory at (channels, block, N)
BLOCK = 500


@dataclass(frozen=True)
class SieveFIRResult:
    """Sieve-bootstrap bands of FIR coefficients and gains.

    Attributes
    ----------
    fit : FIRFit
        The point estimate.
    g_se, g_lo, g_hi : ndarray, shape (n_out, n_in, n_coef)
        Bootstrap standard error and percentile band (order statistics at
        ``(B+1)·α/2`` and ``(B+1)(1−α/2)``, docs/methods.md#order-statistics) of each coefficient.
    g_lo_normal, g_hi_normal : ndarray
        Normal band ``ĝ ± z se``.
    gain, gain_se, gain_lo, gain_hi, gain_lo_normal, gain_hi_normal : ndarray, shape (n_out, n_in)
        The same for the steady-state gain ``Σ_k g(k)``.
    delay_samples : ndarray of int, shape (n_out, n_in)
        First lag whose band excludes zero (normal band at ``delay_alpha``);
        −1 where no coefficient is significant.
    delay_lo, delay_hi : ndarray of int, shape (n_out, n_in)
        Percentile interval of the same rule applied to each replicate
        (``n_coef`` stands for "none significant").
    g_star : ndarray, shape (B, n_out, n_in, n_coef)
        The replicates, for other interval methods.
    var_order : int
        VAR order chosen for ``v̂``.
    level, delay_alpha : float
    """

    fit: FIRFit
    g_se: np.ndarray
    g_lo: np.ndarray
    g_hi: np.ndarray
    g_lo_normal: np.ndarray
    g_hi_normal: np.ndarray
    gain: np.ndarray
    gain_se: np.ndarray
    gain_lo: np.ndarray
    gain_hi: np.ndarray
    gain_lo_normal: np.ndarray
    gain_hi_normal: np.ndarray
    delay_samples: np.ndarray
    delay_lo: np.ndarray
    delay_hi: np.ndarray
    g_star: np.ndarray
    var_order: int
    level: float
    delay_alpha: float

    @property
    def n_boot(self) -> int:
        return self.g_star.shape[0]


def check_boot_args(n_boot: int, level: float, burn_in: int) -> None:
    if int(n_boot) != n_boot or n_boot < 20:
        raise InvalidParameterError(f"n_boot must be an integer >= 20, got {n_boot!r}")
    if not 0.5 < level < 1:
        raise InvalidParameterError(f"level must be in (0.5, 1), got {level!r}")
    if int(burn_in) != burn_in or burn_in < 0:
        raise InvalidParameterError(f"burn_in must be an integer >= 0, got {burn_in!r}")


def sieve_innovations(var: VARFit, n: int, n_boot: int, rng: np.random.Generator, burn_in: int) -> Iterator[np.ndarray]:
    """Yield blocks of regenerated disturbances ``v*`` of shape (k, b, n), rows resampled jointly."""
    e = var.resid - var.resid.mean(axis=0)
    for start in range(0, n_boot, BLOCK):
        b = min(BLOCK, n_boot - start)
        idx = rng.integers(0, e.shape[0], size=(b, n + burn_in))  # one index for every channel
        v = simulate_var(var.coefs, e[idx])[:, burn_in:]
        yield np.ascontiguousarray(v.transpose(2, 0, 1))


def solve_resampled_input(y: np.ndarray, u: np.ndarray, n_coef: int, method: str) -> np.ndarray:
    """Batched estimate when every replicate has its own input: y (b, n_out, N), u (b, n_in, N) → (b, n_out, n_in, n_coef)."""
    n = y.shape[-1]
    y = y - y.mean(axis=-1, keepdims=True)
    u = u - u.mean(axis=-1, keepdims=True)
    nfft = sp_fft.next_fast_len(n + n_coef, real=True)
    fy, fu = sp_fft.rfft(y, nfft), sp_fft.rfft(u, nfft)
    c_yu = sp_fft.irfft(fy[:, :, None] * np.conj(fu)[:, None], nfft)[..., :n_coef] / n  # (b, o, l, τ)
    lags = np.arange(-n_coef + 1, n_coef) % nfft
    c_uu = sp_fft.irfft(fu[:, :, None] * np.conj(fu)[:, None], nfft)[..., lags] / n  # (b, a, c, m)
    b, n_out, n_in = y.shape[0], y.shape[1], u.shape[1]
    rhs = c_yu.reshape(b, n_out, n_in * n_coef)
    if method == "white":
        var = c_uu[:, np.arange(n_in), np.arange(n_in), n_coef - 1]
        return (c_yu / var[:, None, :, None]).reshape(b, n_out, n_in, n_coef)
    diff = np.arange(n_coef)[:, None] - np.arange(n_coef)[None, :] + n_coef - 1
    blocks = c_uu.transpose(0, 2, 1, 3)[..., diff]  # (b, l, j, τ, k) = c_{u_j u_l}(τ−k)
    r = blocks.transpose(0, 1, 3, 2, 4).reshape(b, n_in * n_coef, n_in * n_coef)
    sol = np.linalg.solve(r[:, None], rhs[..., None])[..., 0]
    return sol.reshape(b, n_out, n_in, n_coef)


def first_significant(g: np.ndarray, se: np.ndarray, alpha: float) -> np.ndarray:
    """First lag (last axis) with ``|g| > z_{1−α/2} se``; −1 where none."""
    sig = np.abs(g) > stats.norm.ppf(1 - alpha / 2) * se
    return np.where(sig.any(axis=-1), sig.argmax(axis=-1), -1)


def summarise(g: np.ndarray, g_star: np.ndarray, level: float) -> dict[str, np.ndarray]:
    """Standard error, percentile (T2.20) and normal (T2.16) bands of ``g`` from replicates on axis 0."""
    alpha = 1 - level
    se = g_star.std(axis=0, ddof=1)
    lo, hi = np.quantile(g_star, [alpha / 2, 1 - alpha / 2], axis=0, method="weibull")
    z = stats.norm.ppf(1 - alpha / 2)
    return {"se": se, "lo": lo, "hi": hi, "lo_normal": g - z * se, "hi_normal": g + z * se}


def delay_band(g: np.ndarray, g_star: np.ndarray, se: np.ndarray, alpha: float, level: float):
    """Point delay (first significant lag) and the percentile interval of the same rule over replicates."""
    n_coef = g.shape[-1]
    d = first_significant(g, se, alpha)
    d_star = first_significant(g_star, se[None], alpha)
    d_star = np.where(d_star < 0, n_coef, d_star)
    a = 1 - level
    lo, hi = np.quantile(d_star, [a / 2, 1 - a / 2], axis=0, method="inverted_cdf")
    return d, lo.astype(int), hi.astype(int)


def sieve_bootstrap_fir(
    y,
    u,
    n_coef: int,
    *,
    n_boot: int = 1000,
    method: Literal["toeplitz", "white", "prewhiten"] = "toeplitz",
    max_order: int = 20,
    order: int | Literal["aic"] = "aic",
    level: float = 0.95,
    delay_alpha: float | None = None,
    burn_in: int = 200,
    input_resampling: Literal["fixed", "sieve"] = "fixed",
    seed: int | np.random.Generator | None = None,
) -> SieveFIRResult:
    """Sieve-bootstrap bands of open-loop FIR estimates ``y ← u``.

    Parameters
    ----------
    y, u : array_like, shapes (N,) / (n_out, N) and (N,) / (n_in, N)
    n_coef : int
        Coefficients per model.
    n_boot : int
        Replicates B.
    method : {"toeplitz", "white", "prewhiten"}
        FIR estimator (see :func:`~cpa_stream.mismatch.correlation.estimate_fir`).
    max_order, order :
        VAR order of ``v̂``: AIC over ``0..max_order`` or fixed.
    level : float
        Band level ``1 − α``.
    delay_alpha : float, optional
        Per-coefficient level of the delay rule; default ``α / n_coef``
        (Bonferroni across the coefficients, so that a chance excursion of one
        of many leading zero coefficients does not set the delay).
    burn_in : int
        Samples discarded at the start of each regenerated ``v*``.
    input_resampling : {"fixed", "sieve"}
        ``"fixed"`` keeps the observed ``u`` (inference conditional on the
        input; the normal matrix is factored once). ``"sieve"`` regenerates
        ``u*`` too, from one VAR of the stacked rows ``[v̂; u]`` (the thesis writes
        ``y* = ĝ * u* + v*``): the bands then also carry the spread of the
        input's sample covariances, which matters when ``n_coef/N`` is not small
        (docs/performance-notes.md#interval-calibration). Not with ``method="prewhiten"``.
    seed : int or Generator, optional

    Returns
    -------
    SieveFIRResult

    Examples
    --------
    >>> import numpy as np
    >>> from scipy import signal
    >>> rng = np.random.default_rng(0)
    >>> u = rng.standard_normal(1000)
    >>> y = signal.lfilter([0, 0, 0.5], [1, -0.5], u) + signal.lfilter([1], [1, -0.6], 0.3 * rng.standard_normal(1000))
    >>> res = sieve_bootstrap_fir(y, u, n_coef=20, n_boot=200, seed=1)
    >>> int(res.delay_samples[0, 0]), bool(res.gain_lo[0, 0] < 1.0 < res.gain_hi[0, 0])
    (2, True)
    """
    check_boot_args(n_boot, level, burn_in)
    rng = np.random.default_rng(seed)
    est = FIREstimator(u, n_coef, method, max_order=max_order)
    yy = _channels(y, "y", est.n)
    yd = yy - yy.mean(axis=1, keepdims=True)
    g = est.solve(yd)
    y_hat = fir_response(g, est.u)
    resid = yd - y_hat
    fit = FIRFit(g=g, gain=g.sum(axis=-1), resid=resid, method=method, nobs=est.nobs)
    if input_resampling == "fixed":
        var = fit_var(resid[:, n_coef:], max_order=max_order, order=order)  # skip the start-up transient of ĝ*u
        blocks = [est.solve(np.add(v, y_hat[:, None, :], out=v)) for v in sieve_innovations(var, est.n, n_boot, rng, burn_in)]
        g_star = np.concatenate(blocks, axis=1).transpose(1, 0, 2, 3)  # (B, n_out, n_in, n_coef)
    elif input_resampling == "sieve" and method != "prewhiten":
        n_out = resid.shape[0]
        var = fit_var(np.concatenate([resid, est.u])[:, n_coef:], max_order=max_order, order=order)
        blocks = []
        for w in sieve_innovations(var, est.n, n_boot, rng, burn_in):
            u_star = w[n_out:].transpose(1, 0, 2)  # (b, n_in, N)
            y_star = w[:n_out].transpose(1, 0, 2) + np.stack(
                [sum(signal.lfilter(g[i, j], [1.0], u_star[:, j], axis=-1) for j in range(est.n_in)) for i in range(n_out)],
                axis=1,
            )
            blocks.append(solve_resampled_input(y_star, u_star, n_coef, method))
        g_star = np.concatenate(blocks)
    else:
        raise InvalidParameterError(
            f"input_resampling must be 'fixed' or 'sieve' (not with method='prewhiten'), got {input_resampling!r} with {method!r}"
        )
    return _result(fit, g_star, var.order, level, (1 - level) / n_coef if delay_alpha is None else delay_alpha)


def _result(fit: FIRFit, g_star: np.ndarray, var_order: int, level: float, delay_alpha: float) -> SieveFIRResult:
    cg = summarise(fit.g, g_star, level)
    ck = summarise(fit.gain, g_star.sum(axis=-1), level)
    d, d_lo, d_hi = delay_band(fit.g, g_star, cg["se"], delay_alpha, level)
    return SieveFIRResult(
        fit=fit, g_se=cg["se"], g_lo=cg["lo"], g_hi=cg["hi"], g_lo_normal=cg["lo_normal"], g_hi_normal=cg["hi_normal"],
        gain=fit.gain, gain_se=ck["se"], gain_lo=ck["lo"], gain_hi=ck["hi"],
        gain_lo_normal=ck["lo_normal"], gain_hi_normal=ck["hi_normal"],
        delay_samples=d, delay_lo=d_lo, delay_hi=d_hi, g_star=g_star,
        var_order=var_order, level=level, delay_alpha=delay_alpha,
    )
