"""FIR models by correlation analysis (T4.1–T4.9, MIMO T4.20–T4.25; docs/methods.md#correlation-analysis).

Signals are channels × samples: ``y`` of shape (N,) or (n_out, N), ``u`` of
shape (N,) or (n_in, N). Means are removed first (deviation variables). The
model is ``y_i,t = Σ_j Σ_{k<n_coef} g_ij(k) u_j,t-k + v_i,t``; covariances are
the biased ``ĉ_ab(k) = (1/N) Σ_t a_t b_{t-k}``.

Every estimator here is *linear in y* for a fixed ``u``: :class:`FIREstimator`
factors the part that depends on ``u`` once and then solves for any stack of
outputs ``(..., N)`` — the sieve bootstrap uses that to re-estimate all
replicates in one call.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy import fft as sp_fft
from scipy import linalg, signal

from cpa_stream.errors import InsufficientDataError, InvalidParameterError, NonFiniteDataError
from cpa_stream.mismatch._var import fit_var

__all__ = ["FIRFit", "FIREstimator", "estimate_fir", "fir_response", "fir_covariance", "cross_covariance"]

Method = Literal["toeplitz", "white", "prewhiten"]
METHODS = ("toeplitz", "white", "prewhiten")


@dataclass(frozen=True)
class FIRFit:
    """FIR estimate of every output on every input.

    Attributes
    ----------
    g : ndarray, shape (n_out, n_in, n_coef)
        Impulse-response coefficients ``g_ij(0..n_coef-1)``.
    gain : ndarray, shape (n_out, n_in)
        Steady-state gains ``Σ_k g_ij(k)``.
    resid : ndarray, shape (n_out, N)
        Disturbance estimate ``v̂ = y − ĝ * u`` (deviation variables, zero
        initial conditions for ``u`` before the window).
    method : str
    nobs : int
        Samples that entered the covariances (``N − p`` after prewhitening by AR(p)).
    """

    g: np.ndarray
    gain: np.ndarray
    resid: np.ndarray
    method: str
    nobs: int


def _channels(x, name: str, n: int | None = None) -> np.ndarray:
    arr = np.asarray(x, dtype=float)
    arr = arr[None] if arr.ndim == 1 else arr
    if arr.ndim != 2:
        raise InvalidParameterError(f"{name}: expected shape (N,) or (channels, N), got {np.shape(x)}")
    if n is not None and arr.shape[1] != n:
        raise InvalidParameterError(f"{name}: expected {n} samples (as the input), got {arr.shape[1]}")
    if not np.isfinite(arr).all():
        raise NonFiniteDataError(f"{name}: {int((~np.isfinite(arr)).sum())} non-finite value(s); remove or mark them first")
    return arr


def cross_covariance(x: np.ndarray, z: np.ndarray, lags: np.ndarray) -> np.ndarray:
    """``ĉ_{x_a z_b}(k) = (1/N) Σ_t x_a,t z_b,t-k`` for (a, N), (b, N) and integer ``lags``; shape (a, b, len(lags))."""
    n = x.shape[-1]
    nfft = sp_fft.next_fast_len(n + int(np.max(np.abs(lags))) + 1, real=True)
    fx = np.fft.rfft(x, nfft)
    fz = np.fft.rfft(z, nfft)
    full = np.fft.irfft(fx[:, None, :] * np.conj(fz)[None, :, :], nfft)
    return full[..., np.asarray(lags) % nfft] / n


def lag_matrix(u: np.ndarray, n_coef: int) -> np.ndarray:
    """``Φ[t, j*n_coef + k] = u_j,t-k`` (zero before the window), shape (N, n_in*n_coef)."""
    n_in, n = u.shape
    phi = np.zeros((n, n_in, n_coef))
    for k in range(n_coef):
        phi[k:, :, k] = u[:, : n - k].T
    return phi.reshape(n, n_in * n_coef)


class FIREstimator:
    """The u-dependent part of a correlation-analysis FIR estimate, factored once.

    Parameters
    ----------
    u : array_like, shape (N,) or (n_in, N)
    n_coef : int
        Coefficients per model (``N_s + 1``).
    method : {"toeplitz", "white", "prewhiten"}
        ``"toeplitz"`` solves the (block-)Toeplitz normal equations (T4.2,
        T4.20–T4.25); ``"white"`` is the white-input shortcut
        ``ĉ_yu(k)/ĉ_u(0)`` (T4.5); ``"prewhiten"`` filters u and y with the AR
        model of u (order by AIC) and then applies the shortcut (T4.6–T4.8; one
        input only, since one filter cannot whiten several inputs and keep
        ``y = G u``).

    Examples
    --------
    >>> import numpy as np
    >>> u = np.random.default_rng(0).standard_normal(400)
    >>> est = FIREstimator(u, n_coef=3)
    >>> est.solve(np.stack([np.r_[0, u[:-1]], 2 * u])).round(2)[:, 0] + 0.0
    array([[0., 1., 0.],
           [2., 0., 0.]])
    """

    def __init__(self, u, n_coef: int, method: Method = "toeplitz", *, max_order: int = 20):
        if method not in METHODS:
            raise InvalidParameterError(f"method must be one of {METHODS}, got {method!r}")
        if int(n_coef) != n_coef or n_coef < 1:
            raise InvalidParameterError(f"n_coef must be an integer >= 1, got {n_coef!r}")
        arr = _channels(u, "u")
        n_in, n = arr.shape
        if n < 4 * n_coef * n_in:
            raise InsufficientDataError(
                f"u: {n} samples, but {n_in} input(s) x {n_coef} coefficients need at least {4 * n_coef * n_in}"
            )
        if method == "prewhiten" and n_in != 1:
            raise InvalidParameterError(f"method='prewhiten' needs one input, got {n_in} inputs; use 'toeplitz'")
        self.method, self.n_coef, self.n_in, self.n = method, int(n_coef), n_in, n
        self.u = arr - arr.mean(axis=1, keepdims=True)
        self.prefilter = np.ones(1)
        uf = self.u
        if method == "prewhiten":
            self.prefilter = np.r_[1.0, -fit_var(self.u, max_order=max_order).coefs[:, 0, 0]]
            uf = self._filter(self.u)
        self.nobs = uf.shape[1]
        self.phi = lag_matrix(uf, self.n_coef)
        self.cuu = cross_covariance(uf, uf, np.arange(-self.n_coef + 1, self.n_coef))
        if method == "toeplitz":
            self.factor = linalg.cho_factor(self._normal_matrix())

    def _filter(self, x: np.ndarray) -> np.ndarray:
        p = self.prefilter.size - 1
        return signal.lfilter(self.prefilter, [1.0], x, axis=-1)[..., p:] if p else x

    def _normal_matrix(self) -> np.ndarray:
        """``R[(l,τ),(j,k)] = ĉ_{u_j u_l}(τ − k)`` (T4.21)."""
        n, m = self.n_coef, self.n_in
        diff = np.arange(n)[:, None] - np.arange(n)[None, :] + n - 1  # τ − k, offset into cuu's lag axis
        blocks = self.cuu.transpose(1, 0, 2)[:, :, diff]  # [l, j, τ, k] = c_{u_j u_l}(τ−k)
        return blocks.transpose(0, 2, 1, 3).reshape(m * n, m * n)

    def solve(self, y: np.ndarray) -> np.ndarray:
        """FIR coefficients for outputs ``y`` of shape (..., N); returns (..., n_in, n_coef)."""
        if self.prefilter.size > 1:
            rhs = self._filter(y - y.mean(axis=-1, keepdims=True)) @ self.phi / self.nobs
        else:  # (y − ȳ)Φ = yΦ − ȳ·1ᵀΦ: no demeaned copy of a (…, B, N) block
            rhs = (y @ self.phi - y.mean(axis=-1)[..., None] * self.phi.sum(axis=0)) / self.nobs
        lead = rhs.shape[:-1]
        if self.method == "toeplitz":
            if self.n_in == 1 and rhs.ndim == 1:
                c0 = self.cuu[0, 0, self.n_coef - 1 :]
                sol = linalg.solve_toeplitz(c0, rhs)
            else:
                flat = rhs.reshape(-1, rhs.shape[-1]).T
                sol = linalg.cho_solve(self.factor, flat).T.reshape(rhs.shape)
        else:
            var = np.repeat(self.cuu[np.arange(self.n_in), np.arange(self.n_in), self.n_coef - 1], self.n_coef)
            sol = rhs / var
        return sol.reshape(*lead, self.n_in, self.n_coef)


def fir_response(g: np.ndarray, u: np.ndarray) -> np.ndarray:
    """``Σ_j g_ij * u_j`` for g of shape (n_out, n_in, n_coef) and u (n_in, N); returns (n_out, N)."""
    return np.stack([sum(signal.lfilter(g[i, j], [1.0], u[j]) for j in range(u.shape[0])) for i in range(g.shape[0])])


def estimate_fir(y, u, n_coef: int, *, method: Method = "toeplitz", max_order: int = 20) -> FIRFit:
    """Estimate FIR models ``y ← u`` by correlation analysis (docs/methods.md#correlation-analysis).

    Parameters
    ----------
    y : array_like, shape (N,) or (n_out, N)
    u : array_like, shape (N,) or (n_in, N)
    n_coef : int
        Number of coefficients per model (lags ``0..n_coef-1``).
    method : {"toeplitz", "white", "prewhiten"}
        See :class:`FIREstimator`; ``"toeplitz"`` has the lowest variance and
        is the default.
    max_order : int
        Largest AR order tried (AIC) when prewhitening.

    Returns
    -------
    FIRFit

    Examples
    --------
    >>> import numpy as np
    >>> from scipy import signal
    >>> rng = np.random.default_rng(0)
    >>> u = rng.standard_normal(2000)
    >>> y = signal.lfilter([0, 0.5, 0.25], [1], u) + 0.1 * rng.standard_normal(2000)
    >>> fit = estimate_fir(y, u, n_coef=5)
    >>> fit.g.shape, bool(abs(fit.gain[0, 0] - 0.75) < 0.03)
    ((1, 1, 5), True)
    """
    est = FIREstimator(u, n_coef, method, max_order=max_order)
    yy = _channels(y, "y", est.n)
    g = est.solve(yy)
    yd = yy - yy.mean(axis=1, keepdims=True)
    resid = yd - fir_response(g, est.u)
    return FIRFit(g=g, gain=g.sum(axis=-1), resid=resid, method=method, nobs=est.nobs)


def _bartlett_weights(max_lag: int) -> tuple[np.ndarray, np.ndarray]:
    m = np.arange(-max_lag, max_lag + 1)
    return m, 1.0 - np.abs(m) / (max_lag + 1)


def fir_covariance(y, u, fit: FIRFit, *, max_lag: int | None = None) -> np.ndarray:
    """Analytic (large-N) covariance of the FIR coefficients, the T4.9 comparator.

    ``"toeplitz"``: the least-squares sandwich conditional on ``u``,
    ``R⁻¹ [Σ_m w_m ĉ_vv(m) Γ(m)] R⁻¹ / N`` with ``Γ(m)`` the lag-``m``
    covariance of the regressor and Bartlett weights ``w_m`` up to
    ``max_lag`` (default ``n_coef``) so the result is positive semi-definite.
    ``"white"`` / ``"prewhiten"`` (one input): Bartlett's formula for the
    cross-covariance estimates with the input taken as white (the shortcut's
    own assumption), ``Cov(ĝ(h), ĝ(k)) ≈ [σ_u² ĉ_yy(h−k) + σ_u⁴ Σ_j ĝ(j+k) ĝ(h−j)] / (N σ_u⁴)``
    (on the prewhitened series for ``"prewhiten"``).

    Returns
    -------
    ndarray, shape (n_out, n_in*n_coef, n_in*n_coef)
        Covariance of ``g_i`` stacked input-major; the gain variance of pair
        (i, j) is the sum of the (j, j) block.
    """
    est = FIREstimator(u, fit.g.shape[-1], fit.method)
    yy = _channels(y, "y", est.n)
    n, nc = est.nobs, est.n_coef
    lag = nc if max_lag is None else int(max_lag)
    if est.method == "toeplitz":
        return _sandwich(est, fit.resid, lag)
    if est.n_in != 1:
        raise InvalidParameterError(f"fir_covariance: method {est.method!r} is supported for one input, got {est.n_in}")
    yf = est._filter(yy - yy.mean(axis=1, keepdims=True))
    uf = est._filter(est.u)
    # the shortcut assumes a white input, and so does its variance: ĉ_uu(m) = ĉ_uu(0) δ_m
    s2 = float(np.mean(uf**2))
    h = np.arange(nc)
    c_yy = np.diagonal(cross_covariance(yf, yf, np.arange(-nc + 1, nc)), axis1=0, axis2=1).T  # (n_out, 2nc-1)
    covs = []
    for g_i, c_i in zip(fit.g[:, 0], c_yy):
        term1 = s2 * c_i[h[:, None] - h[None, :] + nc - 1]
        gp = np.r_[np.zeros(3 * nc), g_i, np.zeros(3 * nc)]  # g at lag m ↔ index m + 3nc
        j = np.arange(-nc, nc)[:, None, None]
        term2 = s2**2 * (gp[j + h[None, None, :] + 3 * nc] * gp[h[None, :, None] - j + 3 * nc]).sum(axis=0)
        covs.append((term1 + term2) / (n * s2**2))
    return np.stack(covs)


def _sandwich(est: FIREstimator, resid: np.ndarray, lag: int) -> np.ndarray:
    nc, m_in = est.n_coef, est.n_in
    m, w = _bartlett_weights(lag)
    span = np.arange(-(lag + nc), lag + nc + 1)
    c_vv = np.diagonal(cross_covariance(resid, resid, m), axis1=0, axis2=1).T  # (n_out, 2lag+1)
    c_uu = cross_covariance(est.u, est.u, span)  # [a, b, h] = c_{u_a u_b}(h)
    tau = np.arange(nc)
    h_idx = m[:, None, None] + tau[None, None, :] - tau[None, :, None] + lag + nc  # [m, τ, k] = m + k − τ
    gam = c_uu[:, :, h_idx]  # (a, b, m, τ, k)
    gam = gam.transpose(2, 0, 3, 1, 4).reshape(m.size, m_in * nc, m_in * nc)
    s = np.einsum("om,mpq->opq", c_vv * w[None], gam)
    r_inv = linalg.cho_solve(est.factor, np.eye(m_in * nc))
    return r_inv[None] @ s @ r_inv[None] / est.nobs
