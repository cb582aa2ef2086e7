"""*Name*: which effect of the fixed vocabulary explains a mismatched pair, with estimate and interval (docs/methods.md#name-step).

For a mismatched pair the plant's impulse response is estimated directly,
``g̃ = ĝ + θ̂`` (and ``g̃* = ĝ + θ̂*`` for every sieve-bootstrap replicate), and
the model element's own family is fitted to it by least squares:

    g̃ ≈ s · h(ρ τ̂, θ̂_dead + k·Ts)       s: gain ratio, ρ: time-constant ratio, k: dead-time shift

Order of resolution. The dead-time shift ``k`` is discrete and everything
else is meaningless at the wrong delay (Theorem 2: ``θ``'s first coefficient
moves with it), so ``k`` is profiled outermost; for each ``(k, ρ)`` on a grid
the gain ratio is the closed-form least-squares scale; ``ρ`` is taken from the
grid minimum. This is the "dead time first, then gain, then time constant"
order done jointly instead of one after the other, which avoids the bias a gain
estimated at a wrong delay would carry. Every replicate is fitted the same way
in one batched product ``(B, n) @ (n, K·R)``; intervals are percentiles.

Decision. An effect is named when its interval excludes the null (``k = 0``,
``s = 1``, ``ρ = 1``); the parameters not named are then fixed at the model's
values and the named ones re-fitted (the reported estimates come from this
restricted fit). If the restricted fit still leaves a coefficient of ``g̃``
outside its Bonferroni band, the element's family cannot explain the data:
``unmodelled_dynamics``, corrected by the additive remainder. A mismatched pair
with no significant parameter and no significant remainder is reported as
ambiguous between the parameters, never silently assigned.
A model element that is zero is fitted with a first order plus dead time
family (``missing_interaction``).
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Literal

import numpy as np
from scipy import stats

from cpa_stream.config.model_file import ElementSpec, ProcessModel
from cpa_stream.sim.transfer import ContinuousTF, discretise, fopdt
from cpa_stream.mismatch.workflow.results import Effect

__all__ = ["ElementFit", "fit_element", "name_pair"]

RHO_GRID = np.exp(np.linspace(np.log(0.2), np.log(5.0), 161))
RHO_GRID[80] = 1.0  # the null value on the grid exactly


@dataclass(frozen=True)
class ElementFit:
    """The fitted family for one pair (point estimate and replicates).

    Attributes
    ----------
    spec : ElementSpec
        Corrected element (parametric part; ``theta_fir`` holds the additive remainder if any).
    effects : tuple of Effect
    ambiguous : bool
    note : str
    """

    spec: ElementSpec
    effects: tuple[Effect, ...]
    ambiguous: bool
    note: str


def _interval(x: np.ndarray, level: float) -> tuple[float, float]:
    a = 1 - level
    lo, hi = np.quantile(x, [a / 2, 1 - a / 2], method="weibull")
    return float(lo), float(hi)


def _scaled(spec: ElementSpec, rho: float, dead_s: float) -> ContinuousTF:
    if spec.is_lag_form:
        from cpa_stream.sim.transfer import lags

        return lags(1.0, tuple(rho * t for t in spec.tau_s), spec.lead_s, dead_s)
    den = np.asarray(spec.den, float) * rho ** np.arange(len(spec.den) - 1, -1, -1)
    return ContinuousTF(spec.num, tuple(den), dead_s)


def _templates(make, rhos: np.ndarray, shifts: np.ndarray, ts_s: float, n: int) -> np.ndarray:
    """Impulse responses ``(K, R, n)`` for whole-sample dead-time shifts and time-constant ratios."""
    base = np.stack([discretise(make(r), ts_s).impulse_response(n + max(0, -shifts.min())) for r in rhos])
    out = np.zeros((shifts.size, rhos.size, n))
    for a, k in enumerate(shifts):
        if k >= 0:
            out[a, :, k:] = base[:, : n - k]
        else:
            out[a] = base[:, -k : n - k]
    return out


def _fit(x: np.ndarray, tmpl: np.ndarray, free_gain: bool):
    """Least squares over the template grid for each row of ``x`` (M, n): ``(index, scale, sse)``."""
    flat = tmpl.reshape(-1, tmpl.shape[-1])
    cross = x @ flat.T
    tt = np.einsum("kn,kn->k", flat, flat)
    xx = np.einsum("mn,mn->m", x, x)[:, None]
    if free_gain:
        scale = cross / np.where(tt > 0, tt, 1.0)
        sse = xx - scale * cross
    else:
        scale = np.ones_like(cross)
        sse = xx - 2 * cross + tt
    best = sse.argmin(axis=1)
    rows = np.arange(x.shape[0])
    return best, scale[rows, best], sse[rows, best]


def _remainder(g: np.ndarray, gs: np.ndarray, fitted: np.ndarray, alpha: float):
    """Additive remainder ``g̃ − fit`` and whether some coefficient leaves its Bonferroni band."""
    se = gs.std(axis=0, ddof=1)
    z = stats.norm.ppf(1 - alpha / (2 * g.size))
    rem = g - fitted
    return rem, bool(np.any(np.abs(rem) > z * np.where(se > 0, se, np.inf)))


def _text(label: str, eff: str, est: float, lo: float, hi: float) -> str:
    if eff == "gain":
        return f"gain of {label} is {est:.3g}× the model's [{lo:.3g}, {hi:.3g}]"
    if eff == "time_constant":
        return f"time constants of {label} are {est:.3g}× the model's [{lo:.3g}, {hi:.3g}]"
    if eff == "dead_time":
        return f"dead time of {label} is {est:+.0f} samples against the model's [{lo:+.0f}, {hi:+.0f}]"
    if eff == "missing_interaction":
        return f"{label} is zero in the model, but the plant has gain {est:.3g} [{lo:.3g}, {hi:.3g}]"
    return f"{label} has dynamics outside the model's family; additive term of gain {est:.3g} [{lo:.3g}, {hi:.3g}]"


def _direction(eff: str, est: float) -> str:
    if eff == "missing_interaction":
        return "missing"
    if eff == "unmodelled_dynamics":
        return "additive"
    null = 0.0 if eff == "dead_time" else 1.0
    return "under" if est > null else "over"


def _effect(label, eff, est, ci, unit) -> Effect:
    return Effect(eff, float(est), (float(ci[0]), float(ci[1])), _direction(eff, est), unit, _text(label, eff, est, *ci))


def _parametric(spec: ElementSpec, g, gs, ts_s, level, max_shift, only=None):
    """Joint fit, decision, restricted refit: ``(named, estimates, fitted impulse)``.

    ``only``: a subset of the significant effects to keep (the rest fixed at the model's values).
    """
    n = g.size
    b0 = int(np.floor(spec.dead_time_s / ts_s + 1e-9))
    shifts = np.arange(-b0, max_shift + 1)
    rhos = RHO_GRID if spec.tau_s or (not spec.is_lag_form and len(spec.den) > 1) else np.ones(1)
    tmpl = _templates(lambda r: _scaled(spec, r, spec.dead_time_s), rhos, shifts, ts_s, n)
    tmpl = tmpl * spec.continuous().gain
    x = np.vstack([g[None], gs])
    best, scale, _ = _fit(x, tmpl, True)
    k_all, r_all = shifts[best // rhos.size], rhos[best % rhos.size]
    lo_k, hi_k = _interval(k_all[1:], level)
    lo_s, hi_s = _interval(scale[1:], level)
    lo_r, hi_r = _interval(r_all[1:], level)
    tol = 1e-9
    named = {"dead_time": lo_k > 0 or hi_k < 0, "gain": lo_s > 1 + tol or hi_s < 1 - tol,
             "time_constant": rhos.size > 1 and (lo_r > 1 + tol or hi_r < 1 - tol)}
    if only is not None:
        named = {e: v and e in only for e, v in named.items()}
    k_sel = shifts if named["dead_time"] else np.zeros(1, int)
    r_idx = np.arange(rhos.size) if named["time_constant"] else np.array([int(np.argmin(np.abs(np.log(rhos))))])
    r_sel = rhos[r_idx]
    sub = tmpl[np.searchsorted(shifts, k_sel)][:, r_idx]
    best, scale, _ = _fit(x, sub, named["gain"])
    kk, rr = k_sel[best // r_sel.size], r_sel[best % r_sel.size]
    fitted = scale[0] * sub.reshape(-1, n)[best[0]]
    return named, {"dead_time": kk, "gain": scale, "time_constant": rr}, fitted


def _missing(g, gs, ts_s, level):
    n = g.size
    taus = ts_s * np.exp(np.linspace(np.log(0.3), np.log(max(n / 3, 1.0)), 121))
    shifts = np.arange(0, n // 2)
    tmpl = _templates(lambda t: fopdt(1.0, t, 0.0), taus, shifts, ts_s, n)
    best, scale, _ = _fit(np.vstack([g[None], gs]), tmpl, True)
    k, tau = shifts[best // taus.size], taus[best % taus.size]
    fitted = scale[0] * tmpl.reshape(-1, n)[best[0]]
    return scale, k, tau, fitted


def fit_element(pm: ProcessModel, i: int, j: int, theta: np.ndarray, theta_star: np.ndarray, *,
                level: float = 0.95, alpha: float = 0.05, max_shift: int | None = None,
                remainder: Literal["auto", "never", "always"] = "auto", only=None) -> ElementFit:
    """Name the effect(s) on pair ``(i, j)`` from ``θ̂_ij`` (n,) and its replicates (B, n).

    ``remainder``: ``"auto"`` adds ``unmodelled_dynamics`` when a coefficient of the
    remainder leaves its Bonferroni band at ``alpha``; ``"never"`` / ``"always"``
    leave that decision to the caller (:func:`~cpa_stream.mismatch.workflow.run.run_workflow`
    decides it on the data: does the parametric correction still leave the
    dither correlation significant?). ``only`` restricts the named parameters to a
    subset of the significant ones (the caller's smallest sufficient set).
    """
    n = theta.size
    label = pm.label(i, j)
    spec = pm.elements.get((i, j))
    g_model = pm.tf_matrix()[i, j].impulse_response(n) if spec is not None else np.zeros(n)
    g, gs = g_model + theta, g_model[None] + theta_star
    if spec is None:
        scale, k, tau, fitted = _missing(g, gs, pm.ts_s, level)
        new = ElementSpec(gain=float(scale[0]), tau_s=(float(tau[0]),), dead_time_s=float(k[0]) * pm.ts_s)
        effects = [_effect(label, "missing_interaction", scale[0], _interval(scale[1:], level), "gain")]
        rem, significant = _remainder(g, gs, fitted, alpha)
    elif spec.theta_fir:
        new, effects, rem, significant = spec, [], g - g_model, True
    else:
        ms = n // 3 if max_shift is None else max_shift
        named, est, fitted = _parametric(spec, g, gs, pm.ts_s, level, ms, only)
        units = {"dead_time": "samples", "gain": "ratio", "time_constant": "ratio"}
        effects = [_effect(label, e, est[e][0], _interval(est[e][1:], level), units[e])
                   for e in ("dead_time", "gain", "time_constant") if named[e]]
        new = _apply(spec, pm.ts_s, float(est["gain"][0]), int(est["dead_time"][0]), float(est["time_constant"][0]))
        rem, significant = _remainder(g, gs, fitted, alpha)
    significant = {"auto": significant, "never": False, "always": True}[remainder]
    if significant:
        rem_star = gs - (g - rem)[None]
        effects.append(_effect(label, "unmodelled_dynamics", rem.sum(), _interval(rem_star.sum(axis=1), level), "gain"))
        new = replace(new, theta_fir=tuple(float(v) for v in rem + np.r_[new.theta_fir, np.zeros(n)][:n]))
    if not effects:
        return ElementFit(new, (), True, f"{label}: θ̂ is significant but no single parameter is, and the model family "
                                           "fits; more data or a hold experiment is needed")
    return ElementFit(new, tuple(effects), False, "")


def _apply(spec: ElementSpec, ts_s: float, scale: float, shift: int, rho: float) -> ElementSpec:
    dead = max(spec.dead_time_s + shift * ts_s, 0.0)
    if spec.is_lag_form:
        return ElementSpec(gain=spec.gain * scale, tau_s=tuple(rho * t for t in spec.tau_s), lead_s=spec.lead_s, dead_time_s=dead)
    den = tuple(float(v) for v in np.asarray(spec.den) * rho ** np.arange(len(spec.den) - 1, -1, -1))
    return ElementSpec(num=tuple(scale * v for v in spec.num), den=den, dead_time_s=dead)


def name_pair(pm: ProcessModel, i: int, j: int, theta_result, *, level: float = 0.95, remainder="auto",
              only=None) -> ElementFit:
    """:func:`fit_element` on pair ``(i, j)`` of a :class:`~cpa_stream.mismatch.workflow.theta.ThetaFit`."""
    return fit_element(pm, i, j, theta_result.theta[i, j], theta_result.theta_star[:, i, j], level=level,
                       alpha=1 - level, remainder=remainder, only=only)
