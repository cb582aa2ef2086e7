"""Mismatch impulse responses from closed-loop set-point dither: ``θ̂ = Π̂ Ω̂⁻¹`` (T4.33–T4.44; docs/methods.md#closed-loop-mismatch-estimate).

One experiment with a dither on the set-point of every output gives
``Ω̂: r → u`` and ``Π̂: r → eps`` by correlation analysis with ``r`` as the
input. Since ``eps = θ u + v`` and ``u = Ω r + …``, ``Π = θ Ω`` and
``θ = Π Ω⁻¹`` as impulse-response matrices: ``Ω̂⁻¹`` is the recursive inverse
of the matrix polynomial ``Ω̂(z⁻¹)`` (needs ``Ω̂₀`` invertible: every controller
here acts on the set-point without delay), truncated to ``n_theta`` lags.
Choose ``n_theta`` near the settling time: a non-minimum-phase ``Ω̂`` makes
the late coefficients of the recursive inverse diverge (the thesis saw this).

The sieve bootstrap models ``v¹ = eps − Π̂ r`` and ``v² = u − Ω̂ r`` by one
VAR on the stacked rows, so one shared resampling index serves both.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy import fft as sp_fft

from cpa_stream.errors import InvalidParameterError
from cpa_stream.mismatch._var import fit_var
from cpa_stream.mismatch.correlation import FIREstimator, _channels, fir_response
from cpa_stream.mismatch.sieve import (
    check_boot_args,
    delay_band,
    sieve_innovations,
    summarise,
)

__all__ = ["ClosedLoopThetaResult", "closed_loop_theta", "fir_matrix_inverse", "fir_matrix_product"]


def fir_matrix_product(a: np.ndarray, b: np.ndarray, n_terms: int) -> np.ndarray:
    """First ``n_terms`` coefficients of ``A(z⁻¹) B(z⁻¹)``; a (..., p, q, Ka), b (..., q, s, Kb) → (..., p, s, n_terms).

    By FFT of length ≥ ``Ka + Kb − 1`` (no wrap-around: exact up to rounding).
    """
    nfft = sp_fft.next_fast_len(a.shape[-1] + b.shape[-1] - 1, real=True)
    fa, fb = sp_fft.rfft(a, nfft), sp_fft.rfft(b, nfft)
    prod = (fa[..., :, :, None, :] * fb[..., None, :, :, :]).sum(axis=-3)
    out = sp_fft.irfft(prod, nfft)[..., :n_terms]
    if out.shape[-1] < n_terms:
        out = np.concatenate([out, np.zeros(out.shape[:-1] + (n_terms - out.shape[-1],))], axis=-1)
    return out


def fir_matrix_inverse(omega: np.ndarray, n_terms: int) -> np.ndarray:
    """First ``n_terms`` coefficients of ``Ω(z⁻¹)⁻¹`` for omega (..., n, n, K), by ``W_k = −Ω₀⁻¹ Σ_{m≥1} Ω_m W_{k−m}``.

    Each step is one batched matrix product ``[Ω_1 … Ω_k] [W_{k−1}; …; W_0]``.

    Examples
    --------
    >>> import numpy as np
    >>> w = fir_matrix_inverse(np.array([[[1.0, -0.5]]]), 4)   # 1/(1 − 0.5 z⁻¹)
    >>> w[0, 0].tolist()
    [1.0, 0.5, 0.25, 0.125]
    """
    om = np.moveaxis(omega, -1, -3)  # (..., K, n, n)
    n = om.shape[-1]
    cond = np.linalg.cond(om[..., 0, :, :])
    if not np.all(np.isfinite(cond)) or np.max(cond) > 1e10:
        raise InvalidParameterError(
            f"omega: the lag-0 coefficient r → u must be invertible (condition number {np.max(cond):.3g}); "
            "the controller must act on the set-point without delay"
        )
    lead = om.shape[:-3]
    w0 = np.linalg.inv(om[..., 0, :, :])
    w = np.zeros(lead + (n_terms, n, n))
    w[..., 0, :, :] = w0
    # horizontal stack [Ω_1, Ω_2, …]: (..., n, (K-1)·n)
    horiz = np.swapaxes(om[..., 1:, :, :], -3, -2).reshape(lead + (n, (om.shape[-3] - 1) * n))
    for k in range(1, n_terms):
        m = min(k, om.shape[-3] - 1)
        if m:
            vert = w[..., k - 1 :: -1, :, :][..., :m, :, :].reshape(lead + (m * n, n))  # [W_{k-1}; …; W_{k-m}]
            w[..., k, :, :] = -w0 @ (horiz[..., :, : m * n] @ vert)
    return np.moveaxis(w, -3, -1)


@dataclass(frozen=True)
class ClosedLoopThetaResult:
    """``θ̂ = Π̂ Ω̂⁻¹`` with sieve-bootstrap bands.

    Attributes
    ----------
    pi : ndarray, shape (n_out, n_r, n_coef)
        ``Π̂: r → eps``.
    omega : ndarray, shape (n_in, n_r, n_coef)
        ``Ω̂: r → u``.
    theta : ndarray, shape (n_out, n_in, n_theta)
    theta_se, theta_lo, theta_hi, theta_lo_normal, theta_hi_normal : ndarray, like ``theta``
        Bootstrap s.e., percentile and normal bands per coefficient.
    gain, gain_se, gain_lo, gain_hi, gain_lo_normal, gain_hi_normal : ndarray, shape (n_out, n_in)
        The same for ``Σ_k θ̂_ij(k)`` (the size of the mismatch).
    delay_samples, delay_lo, delay_hi : ndarray of int, shape (n_out, n_in)
        First significant coefficient (normal band at ``alpha``; −1 none) and
        its replicate percentile interval.
    mismatched : ndarray of bool, shape (n_out, n_in)
        Some coefficient band at per-coefficient level ``alpha`` excludes zero.
    theta_star : ndarray, shape (B, n_out, n_in, n_theta)
    var_order : int
    level, alpha : float
        ``alpha`` defaults to ``(1 − level)/(n_theta · n_out · n_in)``
        (Bonferroni across lags and pairs: family-wise level ``1 − level``).
    """

    pi: np.ndarray
    omega: np.ndarray
    theta: np.ndarray
    theta_se: np.ndarray
    theta_lo: np.ndarray
    theta_hi: np.ndarray
    theta_lo_normal: np.ndarray
    theta_hi_normal: np.ndarray
    gain: np.ndarray
    gain_se: np.ndarray
    gain_lo: np.ndarray
    gain_hi: np.ndarray
    gain_lo_normal: np.ndarray
    gain_hi_normal: np.ndarray
    delay_samples: np.ndarray
    delay_lo: np.ndarray
    delay_hi: np.ndarray
    mismatched: np.ndarray
    theta_star: np.ndarray
    var_order: int
    level: float
    alpha: float


def _theta(pi: np.ndarray, omega: np.ndarray, n_theta: int) -> np.ndarray:
    return fir_matrix_product(pi, fir_matrix_inverse(omega, n_theta), n_theta)


def closed_loop_theta(
    eps,
    u,
    r,
    n_coef: int,
    *,
    n_theta: int | None = None,
    n_boot: int = 1000,
    max_order: int = 10,
    order: int | Literal["aic"] = "aic",
    level: float = 0.95,
    alpha: float | None = None,
    burn_in: int = 200,
    seed: int | np.random.Generator | None = None,
) -> ClosedLoopThetaResult:
    """Estimate the mismatch ``θ = G − Ĝ`` from one closed-loop set-point-dither experiment.

    Parameters
    ----------
    eps : array_like, shape (n_out, N)
        Prediction errors ``y − ŷ``.
    u : array_like, shape (n_in, N)
        Manipulated variables.
    r : array_like, shape (n_r, N)
        Set-points (or set-point dithers), ``n_r == n_in``.
    n_coef : int
        Coefficients of ``Π̂`` and ``Ω̂``.
    n_theta : int, optional
        Coefficients kept of ``θ̂`` (default ``n_coef``).
    n_boot, max_order, order, level, burn_in, seed :
        As :func:`~cpa_stream.mismatch.sieve.sieve_bootstrap_fir`; the VAR is
        fitted to ``[v¹; v²]`` (``n_out + n_in`` channels).
    alpha : float, optional
        Per-coefficient level of ``mismatched`` / ``delay_samples``; default
        Bonferroni over all coefficients of all pairs (docs/methods.md#dither-cross-correlation-test: automated
        decisions control false alarms across lags and pairs).

    Returns
    -------
    ClosedLoopThetaResult
    """
    check_boot_args(n_boot, level, burn_in)
    rng = np.random.default_rng(seed)
    est = FIREstimator(r, n_coef, "toeplitz")
    e = _channels(eps, "eps", est.n)
    uu = _channels(u, "u", est.n)
    n_out, n_in = e.shape[0], uu.shape[0]
    if n_in != est.n_in:
        raise InvalidParameterError(f"r: need one set-point per input to invert Ω̂ (n_r == n_in = {n_in}), got {est.n_in}")
    nt = n_coef if n_theta is None else int(n_theta)
    sig = np.concatenate([e, uu])
    sig = sig - sig.mean(axis=1, keepdims=True)
    g = est.solve(sig)  # (n_out + n_in, n_r, n_coef)
    fitted = fir_response(g, est.u)
    var = fit_var((sig - fitted)[:, n_coef:], max_order=max_order, order=order)
    theta = _theta(g[:n_out], g[n_out:], nt)
    blocks = []
    for v in sieve_innovations(var, est.n, n_boot, rng, burn_in):
        v += fitted[:, None, :]
        gs = np.moveaxis(est.solve(v), 1, 0)  # (b, k, n_r, n_coef)
        blocks.append(_theta(gs[:, :n_out], gs[:, n_out:], nt))
    theta_star = np.concatenate(blocks)
    a = (1 - level) / (nt * n_out * n_in) if alpha is None else alpha
    ct = summarise(theta, theta_star, level)
    gain = theta.sum(axis=-1)
    ck = summarise(gain, theta_star.sum(axis=-1), level)
    d, d_lo, d_hi = delay_band(theta, theta_star, ct["se"], a, level)
    return ClosedLoopThetaResult(
        pi=g[:n_out], omega=g[n_out:], theta=theta, theta_se=ct["se"], theta_lo=ct["lo"], theta_hi=ct["hi"],
        theta_lo_normal=ct["lo_normal"], theta_hi_normal=ct["hi_normal"], gain=gain, gain_se=ck["se"],
        gain_lo=ck["lo"], gain_hi=ck["hi"], gain_lo_normal=ck["lo_normal"], gain_hi_normal=ck["hi_normal"],
        delay_samples=d, delay_lo=d_lo, delay_hi=d_hi, mismatched=d >= 0, theta_star=theta_star,
        var_order=var.order, level=level, alpha=a,
    )
