"""``θ̂ = Π̂ Ω̂⁻¹`` with a bootstrap of the *disturbance* (the workflow's interval engine).

Why not the joint ``[v¹; v²]`` sieve of :func:`~cpa_stream.mismatch.closed_loop.closed_loop_theta`:
in closed loop ``v² = u − Ω r`` and ``v¹ = eps − Π r`` are two filtered copies of
the same disturbance (``v² ≈ −Q v¹`` under IMC), and the error of ``θ̂`` is the
small difference ``v¹ − θ v²``; a VAR that is slightly off on either channel
misstates it. Measured on the SISO IMC case of :mod:`.cases` (30 data sets,
N = 2000): the joint sieve gave a gain-ratio s.e. 0.014 against a Monte Carlo
s.d. of 0.020 (coverage 83 % at nominal 95 %).

Here the error is used in its exact linear form. With ``eps = θ u + v`` and the
dither ``d`` independent of ``v``, ``Π̂ = θ Ω̂ + ĉ(d, v) R⁻¹`` (Toeplitz solve), so

    θ̂ − θ = E Ω̂⁻¹,   E = the FIR estimate of v on d.

The bootstrap fits an AR sieve (VAR across outputs, order by AIC) to
``v̂ = eps − θ̂ * u``, regenerates ``v*`` with jointly resampled residual rows,
solves ``E*`` for all replicates in one batched solve and sets
``θ* = θ̂ + E* Ω̂⁻¹`` — ``d`` and ``Ω̂`` stay fixed (conditional on the dither)
(``resample="disturbance"``).

That misses two sources of variation: the finite dither realisation (the part
of ``eps`` the dither drives beyond the ``n_coef`` coefficients, ``θ`` and
``Ω`` tails, acts as dither-dependent noise) and the closed-loop regressors
(``Ω̂`` is itself estimated). ``resample="block"`` (the default) resamples the
*whole* closed loop instead: the estimating equations of ``Π̂`` and ``Ω̂`` are
sample moments ``Σ_t d_{t−k} eps_t``, ``Σ_t d_{t−k} u_t``, ``Σ_t d_t d_{t−m}``;
their per-sample products are summed over moving blocks (length ``≥ n_coef``,
Künsch 1989) drawn with replacement, and every replicate solves
``Π* = c*_{eps d} R*⁻¹``, ``Ω* = c*_{u d} R*⁻¹``, ``θ* = Π* Ω*⁻¹``. The products
are formed on the original series, so block junctions never mix lags.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from ..errors import InvalidParameterError
from ..mismatch._var import fit_var
from ..mismatch.closed_loop import fir_matrix_inverse, fir_matrix_product
from ..mismatch.correlation import FIREstimator, fir_response
from ..mismatch.sieve import check_boot_args, delay_band, sieve_innovations, summarise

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


def _products(x: np.ndarray, d: np.ndarray, n_coef: int) -> np.ndarray:
    """``x_o,t · d_a,t−k`` for k < n_coef: shape (N, n_x, n_d, n_coef) (zero before the window)."""
    n = x.shape[1]
    out = np.zeros((n, x.shape[0], d.shape[0], n_coef))
    for k in range(n_coef):
        out[k:, :, :, k] = x[:, k:].T[:, :, None] * d[:, : n - k].T[:, None, :]
    return out


def _dd_products(d: np.ndarray, n_coef: int) -> np.ndarray:
    """``d_a,t · d_b,t−m`` for |m| < n_coef: shape (N, n_d, n_d, 2·n_coef − 1), lag ``m`` at index ``m + n_coef − 1``."""
    n, nd = d.shape[1], d.shape[0]
    out = np.zeros((n, nd, nd, 2 * n_coef - 1))
    for m in range(-n_coef + 1, n_coef):
        if m >= 0:
            out[m:, :, :, m + n_coef - 1] = d[:, m:].T[:, :, None] * d[:, : n - m].T[:, None, :]
        else:
            out[: n + m, :, :, m + n_coef - 1] = d[:, : n + m].T[:, :, None] * d[:, -m:].T[:, None, :]
    return out


def _toeplitz_normal(cdd: np.ndarray, n_coef: int) -> np.ndarray:
    """``R[(l,τ),(j,k)] = ĉ_{d_j d_l}(τ − k)`` for cdd (..., n_d, n_d, 2n−1); same layout as ``FIREstimator``."""
    nd = cdd.shape[-2]
    diff = np.arange(n_coef)[:, None] - np.arange(n_coef)[None, :] + n_coef - 1
    blocks = np.swapaxes(cdd, -3, -2)[..., diff]            # (..., l, j, τ, k)
    blocks = np.swapaxes(blocks, -3, -2)                      # (..., l, τ, j, k)
    return blocks.reshape(cdd.shape[:-3] + (nd * n_coef, nd * n_coef))


def block_replicates(e: np.ndarray, uu: np.ndarray, d: np.ndarray, n_coef: int, n_boot: int, rng,
                     block: int | None = None) -> np.ndarray:
    """``θ*`` (B, n_out, n_in, n_coef) from moving-block resampling of the estimating equations (module docstring)."""
    n = d.shape[1]
    block = max(int(n_coef), 20) if block is None else int(block)
    block = min(block, n // 4)
    n_out, nd = e.shape[0], d.shape[0]
    dd = d - d.mean(axis=1, keepdims=True)
    prods = np.concatenate([_products(e, dd, n_coef).reshape(n, -1), _products(uu, dd, n_coef).reshape(n, -1),
                            _dd_products(dd, n_coef).reshape(n, -1)], axis=1)
    csum = np.concatenate([np.zeros((1, prods.shape[1])), np.cumsum(prods, axis=0)])
    sums = csum[block:] - csum[:-block]                     # (N − L + 1, P): every block's sum
    nb = int(np.ceil(n / block))
    out = []
    for start in range(0, n_boot, 100):
        b = min(100, n_boot - start)
        idx = rng.integers(0, sums.shape[0], size=(b, nb))
        mom = sums[idx].sum(axis=1) / (nb * block)          # (b, P)
        a1 = n_out * nd * n_coef
        a2 = a1 + uu.shape[0] * nd * n_coef
        c_e = mom[:, :a1].reshape(b, n_out, nd * n_coef)
        c_u = mom[:, a1:a2].reshape(b, uu.shape[0], nd * n_coef)
        r = _toeplitz_normal(mom[:, a2:].reshape(b, nd, nd, 2 * n_coef - 1), n_coef)
        sol = np.linalg.solve(r, np.concatenate([c_e, c_u], axis=1).transpose(0, 2, 1)).transpose(0, 2, 1)
        pi = sol[:, :n_out].reshape(b, n_out, nd, n_coef)
        om = sol[:, n_out:].reshape(b, uu.shape[0], nd, n_coef)
        out.append(fir_matrix_product(pi, fir_matrix_inverse(om, n_coef), n_coef))
    return np.concatenate(out)


def estimate_theta(eps: np.ndarray, u: np.ndarray, dither: np.ndarray, n_coef: int, *, n_boot: int = 200,
                   level: float = 0.95, max_order: int = 20, burn_in: int = 200, seed=None,
                   resample: Literal["block", "disturbance"] = "block", alpha: float | None = None) -> ThetaFit:
    """``θ̂`` and its disturbance-sieve bootstrap (module docstring).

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
    if resample == "block":
        star = block_replicates(e, uu, dither - dither.mean(axis=1, keepdims=True), n_coef, n_boot, rng)
        order = 0
    elif resample == "disturbance":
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
