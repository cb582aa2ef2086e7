"""Exact Gaussian likelihood of ARMA(p, q), batched across rows (``fit_arma(method="ml")``).

Why: CSS ignores the start-up of the process. For short windows and the
over-parameterised ARMA(5, 5) of the ARMA route (docs/methods.md#arma-estimators) it lets AR roots drift to the unit
circle (CSS pays nothing for the implied huge variance of the first samples),
so ξ̂ gets a heavy right tail at N ≤ 100; the exact likelihood's initial-state
term penalises that. At N ≥ 500 the two agree closely.

Method: Kalman filter of the Harvey state-space form (state dimension
``r = max(p, q + 1)``), initial state covariance from the discrete Lyapunov
equation, variance concentrated out. With one-step innovations ``v_t`` and their
variances ``f_t`` (for ``σ² = 1``), ``−2 ln L = N ln(2π σ̂²) + N + Σ ln f_t`` with
``σ̂² = Σ v_t²/f_t / N``; minimising it is minimising the sum of squares of

    w_t = v_t / √f_t · exp(Σ ln f_s / (2N)),

so :func:`cpa_stream.models.arma.refine` (Levenberg–Marquardt) applies unchanged, with a
forward-difference Jacobian (all ``k + 1`` parameter points of all rows are
filtered as one batch). The time loop is a Python loop vectorised over rows:
cost grows with ``N``, so this is meant for short windows, where it matters.
"""
from __future__ import annotations

import numpy as np

__all__ = ["kalman_innovations", "exact_loglike", "ml_objective"]

_FD_STEP = 1e-6
_CHUNK = 2048  # rows per Lyapunov solve (the (r², r²) systems are the memory peak)


def _state_space(ar: np.ndarray, ma: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``φ`` (first column of T) and ``R`` of the Harvey form, both ``(M, r)``."""
    p, q = ar.shape[1] - 1, ma.shape[1] - 1
    r = max(p, q + 1)
    phi = np.zeros((ar.shape[0], r))
    phi[:, :p] = -ar[:, 1:]
    rvec = np.zeros((ar.shape[0], r))
    rvec[:, : q + 1] = ma
    return phi, rvec


def _initial_cov(phi: np.ndarray, rvec: np.ndarray) -> np.ndarray:
    """Stationary state covariance ``P = T P Tᵀ + R Rᵀ`` per row, ``(M, r, r)``."""
    m, r = phi.shape
    trans = np.zeros((m, r, r))
    trans[:, :, 0] = phi
    trans[:, np.arange(r - 1), np.arange(1, r)] = 1.0
    rhs = (rvec[:, :, None] * rvec[:, None, :]).reshape(m, r * r)
    out = np.empty((m, r * r))
    eye = np.eye(r * r)
    for lo in range(0, m, _CHUNK):
        t = trans[lo : lo + _CHUNK]
        kron = np.einsum("mij,mkl->mikjl", t, t).reshape(-1, r * r, r * r)
        out[lo : lo + _CHUNK] = np.linalg.solve(eye - kron, rhs[lo : lo + _CHUNK, :, None])[..., 0]
    return out.reshape(m, r, r)


def kalman_innovations(x: np.ndarray, ar: np.ndarray, ma: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One-step innovations ``v`` and their variances ``f`` (``σ² = 1``), both ``(M, N)``.

    ``x`` ``(M, N)`` (zero-mean), ``ar`` ``(M, p+1)``, ``ma`` ``(M, q+1)``; ``A`` must
    be stationary. ``f_t ≥ 1`` always (the state noise enters the observation).
    """
    phi, rvec = _state_space(ar, ma)
    rr = rvec[:, :, None] * rvec[:, None, :]
    cov = _initial_cov(phi, rvec)
    state = np.zeros_like(phi)
    v = np.empty_like(x)
    f = np.empty_like(x)
    for t in range(x.shape[1]):
        col = cov[:, :, 0]
        f[:, t] = col[:, 0]
        v[:, t] = x[:, t] - state[:, 0]
        gain = col / f[:, t, None]
        upd = state + gain * v[:, t, None]
        cov_u = cov - col[:, :, None] * gain[:, None, :]
        # predict with T = [φ | shift]: (T s)_i = φ_i s_0 + s_{i+1}
        state = phi * upd[:, :1]
        state[:, :-1] += upd[:, 1:]
        tp = phi[:, :, None] * cov_u[:, None, 0, :]
        tp[:, :-1] += cov_u[:, 1:]
        cov = tp[:, :, :1] * phi[:, None, :]
        cov[:, :, :-1] += tp[:, :, 1:]
        cov += rr
    return v, f


def exact_loglike(x: np.ndarray, ar: np.ndarray, ma: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Concentrated exact Gaussian log-likelihood ``(M,)``, ``σ̂²`` ``(M,)`` and innovations ``v``."""
    v, f = kalman_innovations(x, ar, ma)
    n = x.shape[1]
    sigma2 = np.sum(v**2 / f, axis=1) / n
    llf = -0.5 * (n * (np.log(2 * np.pi * sigma2) + 1) + np.sum(np.log(f), axis=1))
    return llf, sigma2, v


def _scaled(x, ar, ma) -> np.ndarray:
    # near a unit AR root the start-up covariance is numerically singular: let it give
    # non-finite values, which the refinement treats as a rejected step
    with np.errstate(all="ignore"):
        v, f = kalman_innovations(x, ar, ma)
        return v / np.sqrt(f) * np.exp(np.mean(np.log(f), axis=1, keepdims=True) / 2)


def ml_objective(x: np.ndarray, p: int):
    """``pass_fn(rows, ar, ma) -> (w, JJᵀ, Jw)`` of the exact likelihood for :func:`cpa_stream.models.arma.refine`."""

    def pass_fn(rows, ar, ma):
        b, k = rows.size, ar.shape[1] + ma.shape[1] - 2
        theta = np.concatenate([ar[:, 1:], ma[:, 1:]], axis=1)
        step = _FD_STEP * np.maximum(1.0, np.abs(theta))
        pts = np.repeat(theta[:, None, :], k + 1, axis=1)
        pts[:, 1:][:, np.arange(k), np.arange(k)] += step
        pts = pts.reshape(b * (k + 1), k)
        one = np.ones((pts.shape[0], 1))
        w = _scaled(np.repeat(x[rows], k + 1, axis=0), np.c_[one, pts[:, :p]], np.c_[one, pts[:, p:]])
        w = w.reshape(b, k + 1, -1)
        jac = (w[:, 1:] - w[:, :1]) / step[:, :, None]
        resid = w[:, 0]
        return resid, jac @ jac.transpose(0, 2, 1), (jac @ resid[..., None])[..., 0]

    return pass_fn
