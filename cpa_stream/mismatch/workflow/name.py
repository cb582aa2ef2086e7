"""*Name*: which effect of the fixed vocabulary explains a mismatched pair, with estimate and interval (docs/methods.md#name-step).

For a mismatched pair the plant's impulse response is estimated directly,
``g̃ = ĝ + θ̂`` (and ``g̃* = ĝ + θ̂*`` for every bootstrap replicate), where
``ĝ`` is the *current* model's element. The *original* element's family is
fitted to it continuously (:func:`~cpa_stream.mismatch.workflow.element_fit.fit_family`:
gain ratio, time-constant ratio, dead time in fractions of a sample on the
exact ZOH discretisation). Because ``g̃`` estimates the plant whatever the
current model is, the estimates are always those of the plant against the
original model: rounds fold into one estimate instead of composing rough
corrections.

Decision. Forward selection: starting from the original element, of the
parameters whose standardised distance from their null (ratio 1, shift 0),
fitted together with those already named, exceeds the normal critical value
at the per-test level ``alpha`` the caller passes (the workflow's family-wise
budget split over pairs, parameters and rounds), the one leaving the least
squared error (weighted by ``1/se`` per coefficient) is added; parameters not named keep the original's values. (A
joint fit of all three first loses a real time-constant change to its
correlation with the dead time and the gain.) The reported intervals are the
final fit's simultaneous intervals at ``level``.

Remainder. ``g̃ − fit`` with its replicate band (Bonferroni over the
coefficients at ``alpha``) says whether the family leaves something
significant. ``remainder="auto"`` adds it (``unmodelled_dynamics``) when it
does; the workflow passes ``"never"`` and adds ``remainder_fir`` only when it
also improves a validation split (:mod:`.run`).

A model element that is zero is fitted with a first order plus dead time
family (``missing_interaction``).
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Literal

import numpy as np
from scipy import stats

from cpa_stream.config.model_file import ElementSpec, ProcessModel
from cpa_stream.mismatch.workflow.element_fit import PARAMS, FamilyFit, fit_family
from cpa_stream.mismatch.workflow.results import Effect

__all__ = ["ElementFit", "fit_element", "name_pair"]


@dataclass(frozen=True)
class ElementFit:
    """The fitted family for one pair.

    Attributes
    ----------
    spec : ElementSpec
        Corrected element (``theta_fir`` holds the additive remainder when it was added).
    effects : tuple of Effect
        Against the original element.
    ambiguous : bool
    note : str
    family : FamilyFit or None
    remainder_fir : tuple of float
        The additive remainder ``g̃ − fit`` when it is significant (empty otherwise), added or not.
    remainder_effect : Effect or None
    """

    spec: ElementSpec
    effects: tuple[Effect, ...]
    ambiguous: bool
    note: str
    family: FamilyFit | None = None
    remainder_fir: tuple[float, ...] = ()
    remainder_effect: Effect | None = None

    def with_remainder(self) -> "ElementFit":
        """This fit with the remainder added to the element (no-op without one)."""
        if not self.remainder_fir or self.remainder_effect is None:
            return self
        spec = replace(self.spec, theta_fir=self.remainder_fir)
        return ElementFit(spec, self.effects + (self.remainder_effect,), False, "", self.family, self.remainder_fir,
                          self.remainder_effect)


def _text(label: str, eff: str, est: float, lo: float, hi: float) -> str:
    if eff == "gain":
        return f"gain of {label} is {est:.3g}× the model's [{lo:.3g}, {hi:.3g}]"
    if eff == "time_constant":
        return f"time constants of {label} are {est:.3g}× the model's [{lo:.3g}, {hi:.3g}]"
    if eff == "dead_time":
        return f"dead time of {label} is {est:+.2f} samples against the model's [{lo:+.2f}, {hi:+.2f}]"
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


def _interval(x: np.ndarray, level: float) -> tuple[float, float]:
    a = 1 - level
    lo, hi = np.quantile(x, [a / 2, 1 - a / 2], method="weibull")
    return float(lo), float(hi)


def _remainder(g, gs, fam: FamilyFit, alpha: float):
    """``g̃ − fit``, its replicates, and whether some coefficient leaves its Bonferroni band."""
    rem, rem_star = g - fam.fitted, gs - fam.fitted_star
    se = rem_star.std(axis=0, ddof=1)
    z = stats.norm.ppf(1 - alpha / (2 * g.size))
    return rem, rem_star, bool(np.any(np.abs(rem) > z * np.where(se > 0, se, np.inf)))


def _named_fit(base: ElementSpec, g, gs, ts_s, alpha, level, only):
    """Forward selection: add the significant parameter whose fit (with those already named) leaves the least
    squared error, until none is significant; then drop any that stopped being significant. ``(named, fit)``."""
    z = stats.norm.ppf(1 - alpha / 2)
    allowed = [p for p in PARAMS if only is None or p in only]
    named: tuple = ()
    w = _weights(gs)
    fam = fit_family(base, g, gs, ts_s, (), level=level, weights=w)
    while True:
        best = None
        for p in allowed:
            if p in named:
                continue
            trial = fit_family(base, g, gs, ts_s, named + (p,), level=level, weights=w)
            sse = float(np.sum((w * (g - trial.fitted)) ** 2))
            if p in trial.free and trial.z(p) > z and (best is None or sse < best[2]):
                best = (p, trial, sse)
        if best is None:
            break
        named = tuple(q for q in PARAMS if q in named + (best[0],))
        fam = best[1]
    while named:
        keep = tuple(p for p in named if fam.z(p) > z)
        if keep == named:
            break
        named = keep
        fam = fit_family(base, g, gs, ts_s, named, level=level, weights=w)
    return named, fam


def _weights(gs: np.ndarray) -> np.ndarray:
    """``1/se`` per coefficient of ``g̃`` (late coefficients of ``θ̂`` are the noisiest), floored at a tenth of the median se."""
    se = gs.std(axis=0, ddof=1)
    floor = 0.1 * np.median(se[se > 0]) if np.any(se > 0) else 1.0
    return 1.0 / np.maximum(se, floor)


def _missing_base(g: np.ndarray, ts_s: float) -> ElementSpec:
    """A first-order start for an element the model lacks: τ from the response's centroid."""
    a = np.abs(np.cumsum(g))
    w = a / a.sum() if a.sum() > 0 else np.ones_like(a) / a.size
    tau = max(float((w * np.arange(g.size)).sum()) * ts_s / 2, 0.5 * ts_s)
    return ElementSpec(gain=1.0, tau_s=(tau,), dead_time_s=0.0)


def fit_element(pm: ProcessModel, i: int, j: int, theta: np.ndarray, theta_star: np.ndarray, *,
                level: float = 0.95, alpha: float = 0.05, max_shift: int | None = None,
                remainder: Literal["auto", "never", "always"] = "auto", only=None,
                base: ElementSpec | None = None, base_missing: bool | None = None) -> ElementFit:
    """Name the effect(s) on pair ``(i, j)`` from ``θ̂_ij`` (n,) and its replicates (B, n) against ``pm``.

    ``base``: the original element the estimates are expressed against (default
    ``pm``'s own); ``base_missing`` says the original model had ``Ĝ_ij = 0``
    (default: ``pm`` lacks the element). ``alpha``: per-test level of every
    decision (parameters, remainder). ``remainder``: ``"auto"`` adds
    ``unmodelled_dynamics`` when the remainder is significant, ``"never"`` leaves
    it in ``remainder_fir`` for the caller, ``"always"`` adds it. ``only``
    restricts the parameters that may be named. ``max_shift`` is kept for
    compatibility (the dead time is continuous and bounded by half the window).
    """
    n = theta.size
    label = pm.label(i, j)
    current = pm.elements.get((i, j))
    g_model = pm.tf_matrix()[i, j].impulse_response(n) if current is not None else np.zeros(n)
    g, gs = g_model + theta, g_model[None] + theta_star
    missing = (current is None) if base_missing is None else base_missing
    if missing:
        start = _missing_base(g, pm.ts_s)
        fam = fit_family(start, g, gs, pm.ts_s, PARAMS, level=level, weights=_weights(gs))
        new = fam.spec
        effects = [_effect(label, "missing_interaction", fam.value["gain"], fam.interval("gain"), "gain")]
    else:
        orig = current if base is None else base
        if orig.theta_fir and not orig.is_lag_form and not orig.den:
            return ElementFit(orig, (), True, f"{label}: the model element is an FIR term only; nothing to fit")
        named, fam = _named_fit(replace(orig, theta_fir=()), g, gs, pm.ts_s, alpha, level, only)
        units = {"dead_time": "samples", "gain": "ratio", "time_constant": "ratio"}
        effects = [_effect(label, e, fam.value[e], fam.interval(e), units[e]) for e in PARAMS if e in named]
        new = fam.spec
    rem, rem_star, significant = _remainder(g, gs, fam, alpha)
    rem_fir, rem_eff = (), None
    if significant or remainder == "always":
        rem_fir = tuple(float(v) for v in rem)
        rem_eff = _effect(label, "unmodelled_dynamics", rem.sum(), _interval(rem_star.sum(axis=1), level), "gain")
    out = ElementFit(new, tuple(effects), False, "", fam, rem_fir, rem_eff)
    if remainder == "always" or (remainder == "auto" and significant):
        out = out.with_remainder()
    if not out.effects:
        return ElementFit(new, (), True, f"{label}: θ̂ is significant but no single parameter is, and the model family "
                                         "fits; more data or a hold experiment is needed", fam, rem_fir, rem_eff)
    return out


def name_pair(pm: ProcessModel, i: int, j: int, theta_result, *, level: float = 0.95, alpha: float | None = None,
              remainder="auto", only=None, base: ElementSpec | None = None, base_missing: bool | None = None) -> ElementFit:
    """:func:`fit_element` on pair ``(i, j)`` of a :class:`~cpa_stream.mismatch.workflow.theta.ThetaFit`."""
    return fit_element(pm, i, j, theta_result.theta[i, j], theta_result.theta_star[:, i, j], level=level,
                       alpha=1 - level if alpha is None else alpha, remainder=remainder, only=only, base=base,
                       base_missing=base_missing)
