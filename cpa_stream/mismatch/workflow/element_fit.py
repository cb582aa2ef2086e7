"""Continuous fit of a model element's family to an estimated impulse response, with replicate intervals.

The family of an element ``Ĝ_ij`` is ``s · Ĝ_ij(ρ τ̂, θ)``: a gain ratio ``s``,
a time-constant ratio ``ρ`` (every lag, or ``den(s) → den(ρ s)``) and a
dead time ``θ`` in seconds that need not be a multiple of the sample time.
Every trial response is the *exact* ZOH discretisation the simulator uses
(:func:`~cpa_stream.sim.transfer.discretise`, modified z-transform for the
fractional part), so a dead time of 2.1 samples is fitted as 2.1 samples, not
absorbed into the gain.

Estimation. Variable projection: for given ``(ρ, θ)`` the gain is the
closed-form least-squares scale; ``(log ρ, θ)`` start from the best point of a
coarse grid (whole-sample shifts × ratios) and are refined by bounded
Nelder–Mead on the exact responses.

Intervals. Each bootstrap replicate ``g*`` is mapped to parameters by one
Gauss–Newton step from the point estimate, ``p* = p̂ + J⁺ (g* − h(p̂))`` with
the Jacobian ``J`` of the exact response at ``p̂`` (central differences): the
replicates are continuous, so intervals never collapse onto a grid point, and
they are joint — with several free parameters the reported intervals are
simultaneous (sup-t: the ``level`` quantile of ``max_k |p*_k − p̂_k| / se_k``).
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy import optimize, stats

from cpa_stream.config.model_file import ElementSpec
from cpa_stream.sim.transfer import discretise

__all__ = ["FamilyFit", "fit_family", "element_response", "PARAMS"]

PARAMS = ("dead_time", "gain", "time_constant")
_RHO_GRID = np.exp(np.linspace(np.log(0.25), np.log(4.0), 29))


def _has_tau(spec: ElementSpec) -> bool:
    return bool(spec.tau_s) if spec.is_lag_form else len(spec.den) > 1


def scaled_spec(base: ElementSpec, s: float, rho: float, dead_s: float) -> ElementSpec:
    """``base`` with gain × ``s``, its lags (``den(s) → den(ρs)``) × ``rho`` and dead time ``dead_s`` (FIR term dropped).

    Leads and numerator dynamics are kept, as in :class:`~cpa_stream.sim.mismatch.Mismatch` ``tau_ratio``.
    """
    dead = max(float(dead_s), 0.0)
    if base.is_lag_form:
        return ElementSpec(gain=base.gain * s, tau_s=tuple(rho * t for t in base.tau_s), lead_s=base.lead_s, dead_time_s=dead)
    den = tuple(float(v) for v in np.asarray(base.den, float) * rho ** np.arange(len(base.den) - 1, -1, -1))
    return ElementSpec(num=tuple(float(v) * s for v in base.num), den=den, dead_time_s=dead)


def element_response(base: ElementSpec, s: float, rho: float, dead_s: float, ts_s: float, n: int) -> np.ndarray:
    """Impulse response ``g_0..g_{n−1}`` of :func:`scaled_spec` (exact fractional dead time)."""
    spec = scaled_spec(base, s, rho, dead_s)
    return discretise(spec.continuous(), ts_s).impulse_response(n)


@dataclass(frozen=True)
class FamilyFit:
    """A fitted family: point values, replicate values and the fitted responses.

    Attributes
    ----------
    free : tuple of str
        Parameters that were fitted (the others are the base element's).
    value : dict
        ``gain``: ratio to the base gain; ``time_constant``: ratio; ``dead_time``:
        samples added to the base dead time (continuous).
    star : dict of ndarray (B,)
        The same for every replicate (linearised, module docstring).
    se : dict of float
    crit : float
        Multiplier of ``se`` giving simultaneous intervals at ``level``.
    fitted, fitted_star : ndarray, shapes (n,) and (B, n)
    spec : ElementSpec
        The fitted element.
    """

    free: tuple[str, ...]
    value: dict
    star: dict
    se: dict
    crit: float
    fitted: np.ndarray
    fitted_star: np.ndarray
    spec: ElementSpec

    def interval(self, name: str) -> tuple[float, float]:
        """Simultaneous interval of ``name`` (ratios on the log scale, so they stay positive)."""
        v, se, c = self.value[name], self.se[name], self.crit
        if name == "time_constant":
            return float(v * np.exp(-c * se)), float(v * np.exp(c * se))
        return float(v - c * se), float(v + c * se)

    def z(self, name: str) -> float:
        """Standardised distance of ``name`` from its null (ratio 1, shift 0)."""
        v, se = self.value[name], self.se[name]
        d = np.log(v) if name == "time_constant" else (v - 1.0 if name == "gain" else v)
        return float(abs(d) / se) if se > 0 else (np.inf if d else 0.0)


def _sse_scale(g: np.ndarray, h: np.ndarray, free_gain: bool) -> tuple[float, float]:
    hh = float(h @ h)
    if free_gain:
        s = float(g @ h) / hh if hh > 0 else 0.0
    else:
        s = 1.0
    r = g - s * h
    return float(r @ r), s


def _initial(base, g, ts_s, free, n):
    """Best grid point ``(ρ, θ)``: time-constant ratios × whole-sample shifts of the base dead time."""
    rhos = _RHO_GRID if "time_constant" in free else np.ones(1)
    dead0 = base.dead_time_s
    if "dead_time" not in free:
        sse = [_sse_scale(g, element_response(base, 1.0, r, dead0, ts_s, n), "gain" in free)[0] for r in rhos]
        return float(rhos[int(np.argmin(sse))]), dead0
    whole0 = int(np.floor(dead0 / ts_s + 1e-9))
    frac_s = dead0 - whole0 * ts_s
    best = (np.inf, 1.0, dead0)
    for r in rhos:
        h0 = element_response(base, 1.0, r, frac_s, ts_s, n)
        for whole in range(0, max(n // 3, whole0 + 2)):
            h = np.zeros(n)
            h[whole:] = h0[: n - whole]
            sse = _sse_scale(g, h, "gain" in free)[0]
            if sse < best[0]:
                best = (sse, float(r), frac_s + whole * ts_s)
    return best[1], best[2]


def _unpack(x, free, rho0, dead0):
    k = 0
    rho, dead = rho0, dead0
    if "time_constant" in free:
        rho = float(np.exp(x[k]))
        k += 1
    if "dead_time" in free:
        dead = float(x[k])
    return rho, dead


def fit_family(base: ElementSpec, g: np.ndarray, g_star: np.ndarray, ts_s: float, free=PARAMS, *,
               level: float = 0.95, weights: np.ndarray | None = None) -> FamilyFit:
    """Fit ``s·base(ρτ, θ)`` to ``g`` (n,), map the replicates ``g_star`` (B, n); see the module docstring.

    ``free``: the parameters to fit; a parameter the element cannot have (no
    time constant) is dropped. ``weights`` (n,) scale the residuals (e.g. 1/se).

    Examples
    --------
    >>> import numpy as np
    >>> base = ElementSpec(gain=2.0, tau_s=(8.0,), dead_time_s=2.0)
    >>> g = element_response(base, 1.2, 1.0, 3.3, 1.0, 60)
    >>> fit = fit_family(base, g, g[None] + 1e-4 * np.random.default_rng(0).standard_normal((50, 60)), 1.0)
    >>> round(fit.value["gain"], 3), round(fit.value["dead_time"], 3), round(fit.value["time_constant"], 3)
    (1.2, 1.3, 1.0)
    """
    n = g.size
    free = tuple(p for p in PARAMS if p in free and (p != "time_constant" or _has_tau(base)))
    w = np.ones(n) if weights is None else np.asarray(weights, float)
    gw, gsw = g * w, g_star * w
    rho0, dead0 = 1.0, base.dead_time_s
    if "time_constant" in free or "dead_time" in free:
        rho0, dead0 = _initial(base, g, ts_s, free, n)
    resp = lambda rho, dead: element_response(base, 1.0, rho, dead, ts_s, n) * w  # noqa: E731
    x0 = [np.log(rho0)] * ("time_constant" in free) + [dead0] * ("dead_time" in free)
    if x0:
        def cost(x):
            rho, dead = _unpack(x, free, rho0, dead0)
            if dead < 0:
                return 1e300
            return _sse_scale(gw, resp(rho, dead), "gain" in free)[0]

        bounds = [(np.log(0.1), np.log(10.0))] * ("time_constant" in free) + [(0.0, n * ts_s / 2)] * ("dead_time" in free)
        steps = [0.1] * ("time_constant" in free) + [0.5 * ts_s] * ("dead_time" in free)
        simplex = np.array([x0] + [np.array(x0) + np.eye(len(x0))[k] * steps[k] for k in range(len(x0))])
        res = optimize.minimize(cost, x0, method="Nelder-Mead", bounds=bounds,
                                options={"initial_simplex": simplex, "xatol": 1e-5 * ts_s, "fatol": 1e-14, "maxiter": 600})
        rho, dead = _unpack(res.x, free, rho0, dead0)
    else:
        rho, dead = 1.0, base.dead_time_s
    h1 = resp(rho, dead)
    _, s = _sse_scale(gw, h1, "gain" in free)
    # Jacobian in (s, log ρ, θ) at the optimum, on the weighted scale
    cols, names = [], []
    if "gain" in free:
        cols.append(h1)
        names.append("gain")
    if "time_constant" in free:
        e = 0.02
        cols.append(s * (resp(rho * np.exp(e), dead) - resp(rho * np.exp(-e), dead)) / (2 * e))
        names.append("time_constant")
    if "dead_time" in free:
        e = 0.05 * ts_s
        lo = max(dead - e, 0.0)
        cols.append(s * (resp(rho, dead + e) - resp(rho, lo)) / (dead + e - lo))
        names.append("dead_time")
    fitted_w = s * h1
    if cols:
        jac = np.stack(cols, axis=1)
        step = np.linalg.lstsq(jac, (gsw - fitted_w[None]).T, rcond=None)[0].T   # (B, p)
    else:
        jac, step = np.zeros((n, 0)), np.zeros((g_star.shape[0], 0))
    fitted_star = (fitted_w[None] + step @ jac.T) / w
    base_p = {"gain": s, "time_constant": np.log(rho), "dead_time": dead}
    star_p = {nm: base_p[nm] + step[:, k] for k, nm in enumerate(names)}
    se_p = {nm: float(np.std(star_p[nm], ddof=1)) for nm in names}
    if names:
        dev = np.max(np.stack([np.abs(star_p[nm] - base_p[nm]) / (se_p[nm] if se_p[nm] > 0 else np.inf) for nm in names]), axis=0)
        crit = float(np.quantile(dev, level, method="weibull")) if len(names) > 1 else float(stats.norm.ppf(0.5 + level / 2))
    else:
        crit = float(stats.norm.ppf(0.5 + level / 2))
    value = {"gain": s, "time_constant": rho, "dead_time": (dead - base.dead_time_s) / ts_s}
    star = {"gain": star_p.get("gain", np.full(g_star.shape[0], s)),
            "time_constant": np.exp(star_p["time_constant"]) if "time_constant" in star_p else np.full(g_star.shape[0], rho),
            "dead_time": (star_p["dead_time"] - base.dead_time_s) / ts_s if "dead_time" in star_p else np.zeros(g_star.shape[0])}
    se = {"gain": se_p.get("gain", 0.0), "time_constant": se_p.get("time_constant", 0.0),
          "dead_time": se_p.get("dead_time", 0.0) / ts_s}
    spec = scaled_spec(base, s, rho, dead)
    if base.theta_fir:
        spec = replace(spec, theta_fir=())
    return FamilyFit(free, value, star, se, crit, fitted_w / w, fitted_star, spec)
