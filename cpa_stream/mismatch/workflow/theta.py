"""``θ̂ = Π̂ Ω̂⁻¹`` with a bootstrap of the *disturbance* (the workflow's interval engine).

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
``θ* = θ̂ + E* Ω̂⁻¹`` — ``d`` and ``Ω̂`` stay fixed (conditional on the dither).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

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


def estimate_theta(eps: np.ndarray, u: np.ndarray, dither: np.ndarray, n_coef: int, *, n_boot: int = 200,
                   level: float = 0.95, max_order: int = 20, burn_in: int = 200, seed=None) -> ThetaFit:
    """``θ̂`` and its disturbance-sieve bootstrap (module docstring).

    Parameters
    ----------
    eps : ndarray, shape (n_out, N)
    u : ndarray, shape (n_in, N)
    dither : ndarray, shape (n_in, N)
        The instrument (input dither, or set-point dither when ``n_out == n_in``).
    n_coef : int

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> d = rng.standard_normal((1, 3000)); u = d.copy()
    >>> eps = 0.5 * np.r_[0, u[0, :-1]][None] + 0.3 * rng.standard_normal((1, 3000))
    >>> fit = estimate_theta(eps, u, d, 5, n_boot=50, seed=1)
    >>> fit.delay_samples.tolist(), bool(fit.gain_lo[0, 0] < 0.5 < fit.gain_hi[0, 0])
    ([[1]], True)
    """
    check_boot_args(n_boot, level, burn_in)
    rng = np.random.default_rng(seed)
    est = FIREstimator(dither, n_coef, "toeplitz")
    e = eps - eps.mean(axis=1, keepdims=True)
    uu = u - u.mean(axis=1, keepdims=True)
    n_out, n_in = e.shape[0], uu.shape[0]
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
    alpha = (1 - level) / (n_coef * n_out * n_in)
    ct = summarise(theta, star, level)
    gain = theta.sum(axis=-1)
    ck = summarise(gain, star.sum(axis=-1), level)
    d, _, _ = delay_band(theta, star, ct["se"], alpha, level)
    return ThetaFit(theta=theta, theta_star=star, theta_se=ct["se"], theta_lo=ct["lo"], theta_hi=ct["hi"], gain=gain,
                    gain_se=ck["se"], gain_lo=ck["lo"], gain_hi=ck["hi"], delay_samples=d, mismatched=d >= 0,
                    var_order=var.order, level=level, alpha=alpha)
