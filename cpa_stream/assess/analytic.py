"""Analytic comparators of the Harris-index interval (T2.7–T2.12; docs/methods.md#analytic-comparators).

They exist so that users and the validation can compare the bootstrap intervals
with the classical ones on the same window; the thesis found the normal and
linearisation methods under-estimate the variance tenfold at ``N = 50``. Each
returns an :class:`AnalyticIntervalResult` whose ``ci`` is ``(lo, hi)``, the
shape of :attr:`cpa_stream.assess.results.IndexEstimate.ci` entries, with ξ's lower
limit truncated at 1 as for the bootstrap (docs/methods.md#truncation).

All three work on a least-squares AR(p) fit of the window (the AR route):
``S(θ) = Σ (y_t − ŷ_{t|t−1})²`` is the conditional sum of squares over
``t = p..N−1`` and ``Cov(θ) = σ̂² (XᵀX)⁻¹`` the LS covariance (statsmodels
``AutoReg``). :func:`normal_method_variance` also takes ARMA polynomials.

Profile-likelihood quantile
---------------------------
The interval is ``{d : N ln(S(θ̂_d)/S(θ̂)) ≤ q}``. The likelihood-ratio statistic
of one constraint is asymptotically χ²₁, so the two-sided ``1 − α`` interval uses
``q = χ²₁(1 − α)`` (3.84 at 95 %); that is the default. The thesis text writes
``χ²(1 − α/2)`` (5.02 at 95 %), which gives a wider, 97.5 % interval; pass
``quantile=chi2.ppf(1 - alpha/2, 1)`` to reproduce it.

Examples
--------
>>> import numpy as np
>>> ar = np.array([1.0, -0.5])
>>> round(normal_method_variance(ar, delay_samples=1, nobs=1) / 4, 6)   # ξ²·Σ_{k≥1} ρ_k² / 1
0.592593
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy.optimize import brentq, minimize
from scipy.special import ndtri
from scipy.stats import chi2
from statsmodels.tsa.ar_model import AutoReg
from statsmodels.tsa.arima_process import arma_acf
from statsmodels.tsa.tsatools import lagmat

from cpa_stream.models.ar import check_series
from cpa_stream.errors import InvalidParameterError, UnstableModelError
from cpa_stream.assess.indices import harris_index, impulse_response
from cpa_stream.models.lagpoly import is_stable, step_down, step_up
from cpa_stream.assess.intervals import check_level

__all__ = [
    "AnalyticIntervalResult",
    "normal_method_variance",
    "normal_method_interval",
    "delta_method_interval",
    "profile_likelihood_interval",
    "profile_quantile",
]

_ACF_TAIL = 1e-12  # relative size of the neglected ρ_k² tail
_MAX_ACF_LAGS = 100_000


@dataclass(frozen=True)
class AnalyticIntervalResult:
    """An analytic interval of ξ.

    Attributes
    ----------
    method : str
        ``"normal_method"`` (T2.7–T2.8), ``"delta"`` (T2.9) or ``"profile_likelihood"`` (T2.10–T2.12).
    estimate : float
        ``ξ̂`` of the fitted model.
    se : float
        Standard error the interval uses (NaN for the profile likelihood, which has none).
    ci : tuple[float, float]
        ``(lo, hi)``, lower limit truncated at 1.
    level : float
        ``1 − α``.
    model : str
        ``"ar(p)"``.
    """

    method: Literal["normal_method", "delta", "profile_likelihood"]
    estimate: float
    se: float
    ci: tuple[float, float]
    level: float
    model: str


def _check_order(order) -> int:
    if isinstance(order, bool) or not isinstance(order, (int, np.integer)) or order < 1:
        raise InvalidParameterError(f"order: expected an integer AR order >= 1, got {order!r}")
    return int(order)


@dataclass(frozen=True)
class _LSFit:
    phi: np.ndarray  # statsmodels sign: y_t = Σ φ_i y_{t−i} + a_t
    cov: np.ndarray
    gram: np.ndarray
    ssr: float
    nobs: int


def _ls_fit(y, order: int) -> _LSFit:
    p = _check_order(order)
    arr, _ = check_series(y, min_length=2 * p + 2)
    x = arr[0] - arr[0].mean()
    res = AutoReg(x, lags=p, trend="n").fit()
    design = lagmat(x, p, trim="both")  # rows t = p..N−1, column i = lag i+1: AutoReg's regressors
    phi = np.asarray(res.params, dtype=float)
    if not bool(is_stable(np.r_[1.0, -phi])):
        raise UnstableModelError(f"y: the least-squares AR({p}) fit is unstable; no analytic interval exists")
    return _LSFit(phi, np.asarray(res.cov_params(), float), design.T @ design, float(res.ssr), int(res.nobs))


def _poly(phi: np.ndarray) -> np.ndarray:
    phi = np.atleast_2d(phi)
    return np.concatenate([np.ones((phi.shape[0], 1)), -phi], axis=1)


def _acf_lags(ar: np.ndarray) -> int:
    radius = float(np.abs(np.roots(ar)).max()) if ar.size > 1 else 0.0
    if radius <= 0:
        return 64
    return int(min(_MAX_ACF_LAGS, max(64, math.ceil(math.log(_ACF_TAIL) / (2 * math.log(radius))))))


def normal_method_variance(ar, ma=None, *, delay_samples: int, nobs: int) -> float:
    """``Var(ξ̂)`` by the normal method (T2.7) at the model ``ma/ar``.

    ``(4/N) ξ² [Σ_{k=1}^{b−1}(ρ_k − ρ_{e,k})² + Σ_{k≥b} ρ_k²]`` with ``ρ_k`` the model
    autocorrelation of ``y`` (statsmodels ``arma_acf``) and ``ρ_{e,k}`` that of the
    ``b``-step prediction error ``Σ_{i<b} ψ_i a_{t−i}``. The infinite sum is
    truncated where the slowest pole has decayed ``ρ_k²`` below 1e-12.
    """
    if isinstance(nobs, bool) or not isinstance(nobs, (int, np.integer)) or nobs < 1:
        raise InvalidParameterError(f"nobs: expected a sample count >= 1, got {nobs!r}")
    a = np.asarray(ar, dtype=float)
    c = np.ones(1) if ma is None else np.asarray(ma, dtype=float)
    if a.ndim != 1 or c.ndim != 1:
        raise InvalidParameterError(f"ar, ma: expected one model (1-D lag polynomials), got shapes {a.shape}, {c.shape}")
    if not bool(is_stable(a)):
        raise UnstableModelError(f"ar: the model {a.tolist()} is unstable; T2.7 needs a stationary y")
    xi = float(harris_index(a, c, delay_samples=delay_samples))
    b = int(delay_samples)
    rho = arma_acf(a, c, lags=max(_acf_lags(a), b + 1) + c.size)
    psi = impulse_response(a, c, b)
    gam_e = np.correlate(psi, psi, mode="full")[b - 1 :]  # lags 0..b−1 of the MA(b−1) error
    rho_e = gam_e / gam_e[0]
    head = float(np.sum((rho[1:b] - rho_e[1:b]) ** 2))
    return 4.0 / nobs * xi**2 * (head + float(np.sum(rho[b:] ** 2)))


def _z(level: float) -> float:
    return float(ndtri(1.0 - (1.0 - level) / 2.0))


def _symmetric(method, xi: float, se: float, level: float, p: int) -> AnalyticIntervalResult:
    half = _z(level) * se
    return AnalyticIntervalResult(method, xi, se, (max(1.0, xi - half), max(1.0, xi + half)), level, f"ar({p})")


def normal_method_interval(y, *, delay_samples: int, order: int, level: float = 0.95) -> AnalyticIntervalResult:
    """``ξ̂ ± z √Var`` with the normal-method variance at the fitted AR(order) (T2.7–T2.8).

    Examples
    --------
    >>> import numpy as np
    >>> from scipy.signal import lfilter
    >>> y = lfilter([1], [1, -0.6], np.random.default_rng(0).standard_normal(1000))
    >>> r = normal_method_interval(y, delay_samples=2, order=1)
    >>> r.ci[0] < r.estimate < r.ci[1]
    True
    """
    level = check_level(level)
    fit = _ls_fit(y, order)
    ar = _poly(fit.phi)[0]
    xi = float(harris_index(ar, delay_samples=delay_samples))
    var = normal_method_variance(ar, delay_samples=delay_samples, nobs=fit.nobs)
    return _symmetric("normal_method", xi, math.sqrt(var), level, fit.phi.size)


def _xi_gradient(phi: np.ndarray, delay_samples: int) -> np.ndarray:
    """Central-difference ``∇ξ(φ)``, all ``2p`` perturbed models in one batched call."""
    p = phi.size
    step = np.cbrt(np.finfo(float).eps) * np.maximum(1.0, np.abs(phi))
    pert = np.concatenate([phi + np.diag(step), phi - np.diag(step)])
    xi = harris_index(_poly(pert), delay_samples=delay_samples)
    return (xi[:p] - xi[p:]) / (2 * step)


def delta_method_interval(y, *, delay_samples: int, order: int, level: float = 0.95) -> AnalyticIntervalResult:
    """Linearisation (delta) method: ``Var(ξ̂) = ∇ξᵀ Cov(θ) ∇ξ`` (T2.9).

    ``∇ξ`` by central differences, ``Cov(θ)`` the LS covariance of the AR parameters.
    """
    level = check_level(level)
    fit = _ls_fit(y, order)
    xi = float(harris_index(_poly(fit.phi)[0], delay_samples=delay_samples))
    grad = _xi_gradient(fit.phi, delay_samples)
    return _symmetric("delta", xi, math.sqrt(float(grad @ fit.cov @ grad)), level, fit.phi.size)


def profile_quantile(level: float = 0.95, convention: Literal["chi2_1", "thesis"] = "chi2_1") -> float:
    """Cut-off of ``N ln(S_d/S)``: ``χ²₁(level)`` (3.84 at 95 %) or the thesis's ``χ²₁(1 − α/2)`` (5.02).

    Examples
    --------
    >>> round(profile_quantile(0.95), 2), round(profile_quantile(0.95, "thesis"), 2)
    (3.84, 5.02)
    """
    level = check_level(level)
    if convention == "chi2_1":
        return float(chi2.ppf(level, 1))
    if convention == "thesis":
        return float(chi2.ppf(1.0 - (1.0 - level) / 2.0, 1))
    raise InvalidParameterError(f"convention: expected 'chi2_1' or 'thesis', got {convention!r}")


class _Profile:
    """``S(θ̂_d) = min S(φ) s.t. ξ(φ) = d``; ``S`` is exactly quadratic for LS AR."""

    def __init__(self, fit: _LSFit, delay_samples: int):
        self.fit, self.b = fit, delay_samples
        self.start = fit.phi.copy()

    def _xi(self, phi: np.ndarray) -> float:
        xi = float(harris_index(_poly(phi)[0], delay_samples=self.b))
        return xi if math.isfinite(xi) else 1e6  # keep SLSQP's line search finite

    def _kkt(self, grad_s: np.ndarray, phi: np.ndarray) -> bool:
        """First-order optimality on ξ = d: ∇S parallel to ∇ξ (SLSQP may stop at its precision limit there)."""
        grad_xi = _xi_gradient(phi, self.b)
        ns, nx = np.linalg.norm(grad_s), np.linalg.norm(grad_xi)
        return bool(ns < 1e-12 or (nx > 0 and abs(grad_s @ grad_xi) >= (1 - 1e-8) * ns * nx))

    def ssr(self, d: float) -> float:
        f = self.fit
        if d <= 1.0:
            return f.ssr + float(f.phi @ f.gram @ f.phi)  # ξ = 1 only at φ = 0 for a pure AR
        gram = f.gram / f.ssr  # objective S/Ŝ − 1: dimensionless, so SLSQP's absolute ftol means the same everywhere
        s = lambda phi: float((phi - f.phi) @ gram @ (phi - f.phi))  # noqa: E731
        ds = lambda phi: 2.0 * gram @ (phi - f.phi)  # noqa: E731
        cons = {"type": "eq", "fun": lambda phi: self._xi(phi) - d, "jac": lambda phi: _xi_gradient(phi, self.b)[None, :]}
        for start in (self.start, f.phi):  # warm start first, the unconstrained optimum if that fails
            res = minimize(s, start, jac=ds, constraints=[cons], method="SLSQP", options={"ftol": 1e-13, "maxiter": 200})
            if abs(self._xi(res.x) - d) < 1e-6 * max(1.0, d) and (res.success or self._kkt(ds(res.x), res.x)):
                self.start = res.x
                return f.ssr * (1.0 + s(res.x))
        phi = self._stationary_fit(d, gram)
        if phi is not None:
            self.start = phi
            return f.ssr * (1.0 + s(phi))
        raise UnstableModelError(f"profile likelihood: the constrained fit at xi = {d:.6g} did not converge ({res.message})")

    def _stationary_fit(self, d: float, gram: np.ndarray) -> np.ndarray | None:
        """The same constrained fit over reflection coefficients ``κ = tanh u``: every iterate is stationary.

        In ``φ`` the line search steps past the unit circle, where ξ is infinite
        and its gradient meaningless; SLSQP then stops ("Rank-deficient equality
        constraint subproblem"), which is the usual case for the upper limit of
        short windows (docs/performance-notes.md#profile-likelihood-fallback). Over ``u`` the constraint is
        finite and smooth everywhere; gradients are central differences in ``u``
        (2p models per evaluation, batched). ``None`` if this fails too.
        """
        f, p = self.fit, self.fit.phi.size
        u0 = np.arctanh(np.clip(step_down(_poly(self.start))[0], -1 + 1e-9, 1 - 1e-9))
        phi_of = lambda u: -step_up(np.tanh(np.atleast_2d(u)))[:, 1:]  # noqa: E731
        s_of = lambda phi: np.einsum("bi,ij,bj->b", phi - f.phi, gram, phi - f.phi)  # noqa: E731
        cache: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}

        def grads(u):
            key = u.tobytes()
            if key not in cache:
                h = 1e-6
                pert = phi_of(np.concatenate([u + h * np.eye(p), u - h * np.eye(p)]))
                sv, xv = s_of(pert), harris_index(_poly(pert), delay_samples=self.b)
                cache.clear()
                cache[key] = ((sv[:p] - sv[p:]) / (2 * h), (xv[:p] - xv[p:]) / (2 * h))
            return cache[key]

        cons = {"type": "eq", "fun": lambda u: self._xi(phi_of(u)[0]) - d, "jac": lambda u: grads(u)[1][None, :]}
        res = minimize(lambda u: float(s_of(phi_of(u))[0]), u0, jac=lambda u: grads(u)[0], constraints=[cons],
                       method="SLSQP", options={"ftol": 1e-12, "maxiter": 300})
        phi = phi_of(res.x)[0]
        if abs(self._xi(phi) - d) < 1e-6 * max(1.0, d) and (res.success or self._kkt(2.0 * gram @ (phi - f.phi), phi)):
            return phi
        return None


def profile_likelihood_interval(
    y, *, delay_samples: int, order: int, level: float = 0.95, quantile: float | None = None
) -> AnalyticIntervalResult:
    """Profile-likelihood interval ``{d : N ln(S(θ̂_d)/S(θ̂)) ≤ q}`` of ξ (T2.10–T2.12).

    Parameters
    ----------
    quantile : float, optional
        ``q``; default :func:`profile_quantile` ``(level)`` = ``χ²₁(level)`` (module docstring).
    """
    level = check_level(level)
    q = profile_quantile(level) if quantile is None else float(quantile)
    if not q > 0:
        raise InvalidParameterError(f"quantile: expected a chi-square cut-off > 0, got {quantile!r}")
    fit = _ls_fit(y, order)
    xi = float(harris_index(_poly(fit.phi)[0], delay_samples=delay_samples))
    prof = _Profile(fit, delay_samples)
    g = lambda d: fit.nobs * math.log(prof.ssr(d) / fit.ssr) - q  # noqa: E731
    lo = 1.0 if xi <= 1.0 or g(1.0) <= 0 else brentq(g, 1.0, xi, xtol=1e-8)
    prof.start = fit.phi.copy()
    step = max(0.05 * (xi - 1.0), 1e-3)
    hi = xi + step
    for _ in range(60):
        if g(hi) > 0:
            break
        step *= 2.0
        hi = xi + step
    else:  # pragma: no cover - ξ → ∞ as a root nears the unit circle, so the loop always breaks
        raise UnstableModelError("profile likelihood: no upper limit found")
    prof.start = fit.phi.copy()
    hi = brentq(g, xi, hi, xtol=1e-8)
    return AnalyticIntervalResult("profile_likelihood", xi, math.nan, (lo, hi), level, f"ar({fit.phi.size})")
