"""``θ̂ = Π̂ Ω̂⁻¹`` and its bootstrap (the workflow's interval engine): IV form with a block bootstrap (default).

Why not the joint ``[v¹; v²]`` sieve of :func:`~cpa_stream.mismatch.closed_loop.closed_loop_theta`:
in closed loop ``v² = u − Ω r`` and ``v¹ = eps − Π r`` are two filtered copies of
the same disturbance (``v² ≈ −Q v¹`` under IMC), and the error of ``θ̂`` is the
small difference ``v¹ − θ v²``; a VAR that is slightly off on either channel
misstates it: its bands were too narrow on the SISO IMC case of :mod:`.cases`
(docs/performance-notes.md#interval-calibration).

Here the error is used in its exact linear form. With ``eps = θ u + v`` and the
dither ``d`` independent of ``v``, ``Π̂ = θ Ω̂ + ĉ(d, v) R⁻¹`` (Toeplitz solve), so

    θ̂ − θ = E Ω̂⁻¹,   E = the FIR estimate of v on d.

The bootstrap fits an AR sieve (VAR across outputs, order by AIC) to
``v̂ = eps − θ̂ * u``, regenerates ``v*`` with jointly resampled residual rows,
solves ``E*`` for all replicates in one batched solve and sets
``θ* = θ̂ + E* Ω̂⁻¹`` — ``d`` and ``Ω̂`` stay fixed (conditional on the dither)
(``resample="disturbance"``).

That misses two sources of variation, and the power-series route adds one:
the finite dither realisation and the closed-loop regressors. ``Π̂`` contains
``θ`` convolved with the *sample* cross-covariance of ``u`` and ``d`` at
negative lags (``u`` against future dither: zero in expectation, ``O(1/√N)``
in a sample, and multiplied by ``θ`` and by all of ``u``, the controller's
non-dither moves included), which ``Ω̂`` (causal lags only) does not divide
out. With a large mismatch this term dominates the error and no
disturbance bootstrap sees it.

``resample="block"`` (the default) therefore uses the instrumental-variable
form of the same estimator: with ``Z`` the lagged dither (``d_{t−k}``,
``k < n_coef``) and ``U`` the lagged input,

    θ̂ = (Zᵀ eps)ᵀ (Zᵀ U)⁻ᵀ,    θ̂ − θ = (Zᵀ v)ᵀ (Zᵀ U)⁻ᵀ

exactly (``Zᵀ U`` holds every sample cross-covariance, anticausal lags
included; the ``θ`` tail beyond ``n_coef`` is uncorrelated with ``Z`` because
``u`` does not depend on future dither). Its bootstrap resamples the products
``v̂_t d_{t−k}`` (``v̂ = eps − θ̂ * u``, filtered on the original series) over
moving blocks (length ``≥ n_coef``, Künsch 1989) and sets
``θ* = θ̂ + (Z*ᵀ v̂)ᵀ (Zᵀ U)⁻ᵀ``: the disturbance and the dither realisation
(the products vary jointly) both enter, the remaining ``Zᵀ U`` variation is of
second order. The first ``n_coef − 1`` samples, whose lags reach before the
segment, are left out of every sum.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from cpa_stream.errors import InvalidParameterError
from cpa_stream.mismatch._var import fit_var
from cpa_stream.mismatch.closed_loop import fir_matrix_inverse, fir_matrix_product
from cpa_stream.mismatch.correlation import FIREstimator, fir_response
from cpa_stream.mismatch.sieve import (
    check_boot_args,
    delay_band,
    sieve_innovations,
    summarise,
)

__all__ = ["ThetaFit", "estimate_theta"]


@dataclass(frozen=True)
class ThetaFit:
    """``θ̂`` with bootstrap bands; the fields the workflow reads, named as in ``ClosedLoopThetaResult``.

    Attributes
    ----------
    theta : ndarray, shape (n_out, n_in, n_coef)
    theta_star : ndarray, shape (B, n_out, n_in, n_coef)
    theta_se, theta_lo, theta_hi : ndarray, like ``theta``
    gain, gain_se, gain_lo, gain_hi : ndarray, shape (n_out, n_in)
    delay_samples : ndarray of int, shape (n_out, n_in)
        First coefficient whose normal band at ``alpha`` excludes zero (−1: none).
    mismatched : ndarray of bool, shape (n_out, n_in)
    var_order : int
    level, alpha : float
        ``alpha`` = ``(1 − level)/(n_coef·n_out·n_in)`` (Bonferroni over lags and pairs).
    """

    theta: np.ndarray
    theta_star: np.ndarray
    theta_se: np.ndarray
    theta_lo: np.ndarray
    theta_hi: np.ndarray
    gain: np.ndarray
    gain_se: np.ndarray
    gain_lo: np.ndarray
    gain_hi: np.ndarray
    delay_samples: np.ndarray
    mismatched: np.ndarray
    var_order: int
    level: float
    alpha: float


def _lagged(x: np.ndarray, n_coef: int) -> np.ndarray:
    """``X[t, a, k] = x_a,t−k`` for ``t ≥ n_coef − 1`` (rows that need no sample before the segment)."""
    n = x.shape[1]
    out = np.empty((n - n_coef + 1, x.shape[0], n_coef))
    for k in range(n_coef):
        out[:, :, k] = x[:, n_coef - 1 - k : n - k].T
    return out


def iv_theta(e: np.ndarray, uu: np.ndarray, d: np.ndarray, n_coef: int):
    """``(θ̂, Zᵀ U / N, Z)``: the instrumental-variable estimate (module docstring), shape (n_out, n_in, n_coef)."""
    z = _lagged(d, n_coef).reshape(-1, d.shape[0] * n_coef)
    x = _lagged(uu, n_coef).reshape(-1, uu.shape[0] * n_coef)
    m = z.T @ x / z.shape[0]
    rhs = z.T @ e[:, n_coef - 1 :].T / z.shape[0]       # (nd·n, n_out)
    theta = np.linalg.solve(m, rhs).T.reshape(e.shape[0], uu.shape[0], n_coef)
    return theta, m, z


def block_replicates(theta: np.ndarray, e: np.ndarray, uu: np.ndarray, m: np.ndarray, z: np.ndarray, n_coef: int,
                     n_boot: int, rng, block: int | None = None) -> np.ndarray:
    """``θ*`` (B, n_out, n_in, n_coef): moving blocks of the dither-indexed products through ``(Zᵀ U)⁻¹``.

    ``Zᵀ v̂`` is summed by *dither sample*: ``w_s[o, a, k] = d_a,s · v̂_o,s+k``, so ``Σ_s w_s`` is the same
    sum as ``Σ_t v̂_t d_{t−k}``. For a white dither independent of the disturbance the ``w_s`` are
    uncorrelated over ``s`` (``E[d_s d_s'] = 0``), while the products at one *time* are correlated
    with those up to ``n_coef`` samples away (shared dither samples at different lags), which short
    time blocks would cut. Blocks over ``s`` (default 10 samples) keep a coloured dither's short memory.
    """
    v_hat = (e - fir_response(theta, uu))[:, n_coef - 1 :]
    v_hat = v_hat - v_hat.mean(axis=1, keepdims=True)
    n, n_out = v_hat.shape[1], v_hat.shape[0]
    nd = z.shape[1] // n_coef
    d0 = z.reshape(n, nd, n_coef)[:, :, 0]                  # d_s on the same rows as v̂
    w = np.zeros((n, n_out, nd, n_coef))
    for k in range(n_coef):
        w[: n - k, :, :, k] = d0[: n - k, None, :] * v_hat[:, k:].T[:, :, None]
    w = w.reshape(n, -1)
    block = min(10 if block is None else int(block), n // 4)
    csum = np.concatenate([np.zeros((1, w.shape[1])), np.cumsum(w, axis=0)])
    sums = csum[block:] - csum[:-block]
    nb = int(np.ceil(n / block))
    m_inv_t = np.linalg.inv(m).T
    out = []
    for start in range(0, n_boot, 100):
        b = min(100, n_boot - start)
        idx = rng.integers(0, sums.shape[0], size=(b, nb))
        c = sums[idx].sum(axis=1).reshape(b, n_out, -1) / (nb * block)   # (b, n_out, nd·n)
        out.append(theta[None] + (c @ m_inv_t).reshape(b, n_out, uu.shape[0], n_coef))
    return np.concatenate(out)


def estimate_theta(eps: np.ndarray, u: np.ndarray, dither: np.ndarray, n_coef: int, *, n_boot: int = 200,
                   level: float = 0.95, max_order: int = 20, burn_in: int = 200, seed=None,
                   resample: Literal["block", "disturbance"] = "block", alpha: float | None = None) -> ThetaFit:
    """``θ̂`` and its bootstrap (module docstring); ``var_order`` is 0 for the block bootstrap (no sieve).

    Parameters
    ----------
    eps : ndarray, shape (n_out, N)
    u : ndarray, shape (n_in, N)
    dither : ndarray, shape (n_in, N)
        The instrument (input dither, or set-point dither when ``n_out == n_in``).
    n_coef : int
    resample : {"block", "disturbance"}
        Bootstrap of the whole closed loop (default) or of the disturbance only.
    alpha : float, optional
        Per-coefficient level of the significance bands (default
        ``(1 − level)/(n_coef·n_out·n_in)``, Bonferroni over lags and pairs).

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> d = rng.standard_normal((1, 3000)); u = d.copy()
    >>> eps = 0.5 * np.r_[0, u[0, :-1]][None] + 0.3 * rng.standard_normal((1, 3000))
    >>> fit = estimate_theta(eps, u, d, 5, n_boot=50, seed=1)
    >>> fit.delay_samples.tolist(), round(float(fit.theta[0, 0, 1]), 1), bool(fit.gain_hi[0, 0] - fit.gain_lo[0, 0] < 0.1)
    ([[1]], 0.5, True)
    """
    check_boot_args(n_boot, level, burn_in)
    rng = np.random.default_rng(seed)
    est = FIREstimator(dither, n_coef, "toeplitz")
    e = eps - eps.mean(axis=1, keepdims=True)
    uu = u - u.mean(axis=1, keepdims=True)
    n_out, n_in = e.shape[0], uu.shape[0]
    if resample == "block":
        theta, m, z = iv_theta(e, uu, dither - dither.mean(axis=1, keepdims=True), n_coef)
        star = block_replicates(theta, e, uu, m, z, n_coef, n_boot, rng)
        order = 0
    elif resample == "disturbance":
        pi = est.solve(e)                      # (n_out, n_r, n_coef)
        omega_inv = fir_matrix_inverse(est.solve(uu), n_coef)
        theta = fir_matrix_product(pi, omega_inv, n_coef)
        v_hat = e - fir_response(theta, uu)
        var = fit_var(v_hat[:, n_coef:], max_order=max_order)
        blocks = []
        for v in sieve_innovations(var, est.n, n_boot, rng, burn_in):
            err = np.moveaxis(est.solve(v), 1, 0)   # (b, n_out, n_r, n_coef)
            blocks.append(theta[None] + fir_matrix_product(err, omega_inv[None], n_coef))
        star = np.concatenate(blocks)
        order = var.order
    else:
        raise InvalidParameterError(f"resample: expected 'block' or 'disturbance', got {resample!r}")
    alpha = (1 - level) / (n_coef * n_out * n_in) if alpha is None else float(alpha)
    ct = summarise(theta, star, level)
    gain = theta.sum(axis=-1)
    ck = summarise(gain, star.sum(axis=-1), level)
    d, _, _ = delay_band(theta, star, ct["se"], alpha, level)
    return ThetaFit(theta=theta, theta_star=star, theta_se=ct["se"], theta_lo=ct["lo"], theta_hi=ct["hi"], gain=gain,
                    gain_se=ck["se"], gain_lo=ck["lo"], gain_hi=ck["hi"], delay_samples=d, mismatched=d >= 0,
                    var_order=order, level=level, alpha=alpha)
