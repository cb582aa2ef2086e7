"""One ordered diagnosis per loop from the validity, oscillation, stiction and horizon results.

Order (most fundamental first, because each invalidates what follows):

1. data validity errors ("sensor frozen", "dead tag", "not controlling: OP saturated", …);
2. valve stiction ("check valve: stiction likely") on an oscillating loop; a stick-slip
   signature without a regular oscillation is only an information item ("stiction
   possible": non-oscillating linear loops show it too, 8 % of them on the panel);
3. oscillation ("oscillation at 12 min shared with FIC101, LIC204", or on its own;
   a strong cycle of under 3 samples is "sample faster", not a diagnosis);
4. an assumed horizon that ξ depends on ("check dead time: ξ 1.04–14.8 for b ± 1");
5. tuning from the numbers passed in: ξ above ``xi_limit`` without oscillation is
   "retune: sluggish"; with a linear oscillation "retune: aggressive or external
   oscillation"; a closed-loop settling time above ``settling_limit_s`` is sluggish too;
6. validity warnings (compression, quantisation, spikes, stamps) as information.

:func:`diagnose_loop` assembles results already computed; :func:`diagnose_window`
computes them for one window; :func:`diagnose_plant` runs a set of loops and
groups oscillations by period across them.

Examples
--------
>>> import numpy as np
>>> d = diagnose_window(np.full(500, 3.5e-44), name="LIC204", ts_s=10.0)
>>> d.items[0].recommendation
'sensor frozen: check the transmitter and the historian tag'
>>> d.to_dict()["primary"]
'sensor frozen: check the transmitter and the historian tag'
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from cpa_stream.errors import CpaError
from cpa_stream.diagnostics.deadtime import DeadTimeResult, HarrisSensitivity, harris_sensitivity
from cpa_stream.diagnostics.oscillation import OscillationResult, detect_oscillation, group_by_period
from cpa_stream.diagnostics.stiction import StictionResult, detect_stiction
from cpa_stream.diagnostics.stiction_size import StictionSizeFit
from cpa_stream.assess.validity import ValidityResult, check_validity

__all__ = ["DiagnosisItem", "LoopDiagnosis", "diagnose_loop", "diagnose_window", "diagnose_plant", "format_period",
           "share_oscillations"]

Severity = Literal["info", "warning", "error"]

_VALIDITY_ADVICE = {
    "dead_value": "sensor frozen: check the transmitter and the historian tag",
    "frozen": "sensor frozen: check the transmitter and the historian tag",
    "nonfinite": "bad data: the window holds NaN/inf samples",
    "unordered_stamps": "bad time stamps: the export is out of order",
    "op_saturated": "not controlling: OP saturated; check valve sizing, limits and windup",
    "frozen_span": "sensor frozen for part of the window: check the transmitter",
    "compressed": "historian compression: export raw data or tighten the compression deviation",
    "interpolated": "historian interpolation: export raw data",
    "quantised": "quantised signal: check the transmitter/ADC resolution",
    "spikes": "spikes: check the sensor wiring or the export",
    "duplicate_stamps": "duplicated time stamps in the export",
    "missing_stamps": "missing samples in the export",
}


@dataclass(frozen=True)
class DiagnosisItem:
    """One finding with its recommendation.

    Attributes
    ----------
    code : str
        Stable identifier ("frozen", "stiction", "oscillation", "sluggish", …).
    severity : {"info", "warning", "error"}
    message : str
        What was found, one line.
    recommendation : str
        What to do, one line.
    value : float
        The number behind it (NaN: none).
    estimate : StictionSizeFit or None
        The stiction size (S, J) with its intervals, on "stiction" and
        "stiction_possible" items when it was fitted (JSON key ``"estimate"``, only then).
    """

    code: str
    severity: Severity
    message: str
    recommendation: str
    value: float = float("nan")
    estimate: StictionSizeFit | None = None

    def to_dict(self) -> dict:
        v = self.value
        out = {"code": self.code, "severity": self.severity, "message": self.message,
               "recommendation": self.recommendation, "value": None if not math.isfinite(v) else float(v)}
        if self.estimate is not None:
            out["estimate"] = self.estimate.to_dict()
        return out


@dataclass(frozen=True)
class LoopDiagnosis:
    """The ordered diagnosis of one loop.

    Attributes
    ----------
    loop : str
    items : tuple of DiagnosisItem
        Most fundamental first; never empty (a healthy loop gets one "ok" item).
    assessable : bool
        No validity error: the Harris index of this window means something.
    """

    loop: str
    items: tuple[DiagnosisItem, ...]
    assessable: bool

    @property
    def primary(self) -> str:
        """The first recommendation."""
        return self.items[0].recommendation

    def codes(self) -> tuple[str, ...]:
        return tuple(i.code for i in self.items)

    def to_dict(self) -> dict:
        """JSON-safe (no NaN, plain types)."""
        return {"loop": self.loop, "assessable": self.assessable, "primary": self.primary,
                "items": [i.to_dict() for i in self.items]}


def format_period(period_s: float) -> str:
    """``95 s``, ``12 min``, ``3.5 h``.

    >>> format_period(720.0), format_period(45.0), format_period(12600.0)
    ('12 min', '45 s', '3.5 h')
    """
    if period_s < 120:
        return f"{period_s:.3g} s"
    if period_s < 7200:
        return f"{period_s / 60:.3g} min"
    return f"{period_s / 3600:.3g} h"


def _validity_items(v: ValidityResult, errors: bool) -> list[DiagnosisItem]:
    out = []
    for f in v.findings:
        if (f.severity == "error") == errors:
            advice = _VALIDITY_ADVICE.get(f.code, f.message)
            if f.code == "op_saturated" and f.severity != "error":
                advice = "OP often at a limit: check valve sizing and limits"
            out.append(DiagnosisItem(f.code, f.severity if errors else "info", f.message, advice, f.value))
    return out


def diagnose_loop(loop: str, *, validity: ValidityResult | None = None, oscillation: OscillationResult | None = None,
                  stiction: StictionResult | None = None, sensitivity: HarrisSensitivity | None = None,
                  dead_time: DeadTimeResult | None = None, xi: float | None = None,
                  settling_time_s: float | None = None, settling_limit_s: float | None = None,
                  xi_limit: float = 2.0, shared_with: Sequence[str] = ()) -> LoopDiagnosis:
    """Assemble one ordered diagnosis from results already computed (see module docstring).

    ``xi`` and ``settling_time_s`` are the Harris index and closed-loop settling
    time of the window (numbers from :mod:`cpa_stream.assess.indices`); ``shared_with``
    the other loops oscillating with the same period (:func:`group_by_period`).
    """
    items: list[DiagnosisItem] = []
    assessable = validity is None or validity.assessable
    possible = None
    if validity is not None:
        items += _validity_items(validity, errors=True)
    if assessable:
        osc = oscillation is not None and oscillation.oscillating
        sticky = stiction is not None and stiction.likely
        fast = (oscillation is not None and not osc and oscillation.regularity > 1
                and oscillation.period_samples < 3 and oscillation.acf_swing > 0.5)
        possible = None
        if sticky:
            votes = ", ".join(m.method for m in stiction.methods if m.verdict == "stiction")
            width = stiction.dead_band if math.isfinite(stiction.dead_band) else stiction.apparent_stiction
            extra = f"; dead band ≈ {width:.3g} (OP units)" if math.isfinite(width) else ""
            size = stiction.size if stiction.size is not None and stiction.size.estimable else None
            if size is not None:
                extra += f"; valve fit {size.describe()}"
            if osc:
                items.append(DiagnosisItem("stiction", "warning", f"valve stiction likely ({votes}){extra}",
                                           "check valve: stiction likely", width, size))
            else:   # a stick-slip shape without a regular cycle: linear loops show it too (docs/diagnostics.md)
                possible = DiagnosisItem("stiction_possible", "info",
                                         f"stiction signature ({votes}) without a regular oscillation{extra}",
                                         "watch the valve: stiction possible", width, size)
                sticky = False
        if osc:
            where = format_period(oscillation.period_s)
            msg = f"oscillation at {where} (regularity {oscillation.regularity:.3g})"
            if shared_with:
                msg = f"oscillation at {where} shared with {', '.join(shared_with)}"
            advice = ("find the common root cause of the shared oscillation" if shared_with and not sticky
                      else "the valve is the likely cause" if sticky
                      else "linear oscillation: retune (aggressive) or find the oscillating disturbance")
            items.append(DiagnosisItem("oscillation", "warning", msg, advice, oscillation.period_s))
        if fast:
            items.append(DiagnosisItem(
                "fast_cycle", "warning",
                f"strong cycle of {oscillation.period_samples:.2g} samples ({format_period(oscillation.period_s)}) "
                "at the sampling limit",
                "sample faster: a cycle at the Nyquist limit cannot be told apart (valve or tuning)",
                oscillation.period_s))
        if sensitivity is not None and sensitivity.warn:
            rec = "check dead time: ξ depends strongly on b"
            if dead_time is not None and dead_time.estimable:
                rec += f" (data suggest b = {dead_time.delay_samples}, interval {dead_time.interval})"
            items.append(DiagnosisItem("dead_time_sensitive", "warning", sensitivity.message, rec, sensitivity.ratio))
        if xi is not None and math.isfinite(xi) and xi > xi_limit and not (osc or sticky or fast):
            items.append(DiagnosisItem("sluggish", "warning", f"ξ = {xi:.3g} > {xi_limit:g} without oscillation",
                                       "retune: sluggish", float(xi)))
        if (settling_time_s is not None and settling_limit_s is not None and math.isfinite(settling_time_s)
                and settling_time_s > settling_limit_s and "sluggish" not in [i.code for i in items]):
            items.append(DiagnosisItem("sluggish", "warning",
                                       f"closed-loop settling time {settling_time_s:.3g} s > {settling_limit_s:.3g} s",
                                       "retune: sluggish", float(settling_time_s)))
    if validity is not None:
        items += _validity_items(validity, errors=False)
    if assessable and possible is not None:
        items.append(possible)
    if not any(i.severity != "info" for i in items):
        items.insert(0, DiagnosisItem("ok", "info", "no problem found" + (f" (ξ = {xi:.3g})" if xi is not None else ""),
                                      "no action", float("nan") if xi is None else float(xi)))
    return LoopDiagnosis(str(loop), tuple(items), bool(assessable))


@dataclass(frozen=True)
class _Computed:
    validity: ValidityResult
    oscillation: OscillationResult | None
    stiction: StictionResult | None
    sensitivity: HarrisSensitivity | None


def _compute(pv, op, sp, t, ts_s, delay_samples, op_limits, integrating, validity=None,
             judge_stiction: bool = True) -> _Computed:
    pv = np.asarray(pv, dtype=float)
    if validity is None:
        validity = check_validity(pv, op=op, t=t, ts_s=None if t is None else ts_s, op_limits=op_limits)
    if not validity.assessable or pv.size < 64:
        return _Computed(validity, None, None, None)
    e = pv - np.mean(pv) if sp is None else np.asarray(sp, dtype=float) - pv
    osc = detect_oscillation(e, ts_s=ts_s)
    sti = None if op is None or not judge_stiction else detect_stiction(
        op, pv, sp, delay_samples=max(int(delay_samples or 1) - 1, 0), integrating=integrating, oscillation=osc)
    sens = None
    if delay_samples is not None:
        try:
            sens = harris_sensitivity(e, int(delay_samples))
        except CpaError:         # no AR model fits (e.g. an exact sinusoid): nothing to say about b
            sens = None
    return _Computed(validity, osc, sti, sens)


def diagnose_window(pv, op=None, sp=None, t=None, *, name: str = "loop", ts_s: float = 1.0,
                    delay_samples: int | None = None, xi: float | None = None, settling_time_s: float | None = None,
                    settling_limit_s: float | None = None, op_limits: tuple[float, float] | None = None,
                    integrating: bool = False, shared_with: Sequence[str] = (), validity: ValidityResult | None = None,
                    judge_stiction: bool = True) -> LoopDiagnosis:
    """Validity, oscillation, stiction (with OP) and horizon sensitivity (with ``delay_samples``) of one window.

    The oscillation and the ξ sensitivity are computed on the control error
    ``sp − pv`` when a set-point is given, else on the mean-removed PV. ``t``
    (time stamps) must be in seconds, like ``ts_s``. ``delay_samples`` is the
    Harris horizon ``b``; the stiction cross-correlation removes ``b − 1`` samples.
    ``validity`` passes a check the caller already made; ``judge_stiction=False``
    skips the stiction tests (a dithered loop: the excitation looks like a stick-slip cycle).
    """
    c = _compute(pv, op, sp, t, ts_s, delay_samples, op_limits, integrating, validity, judge_stiction)
    return diagnose_loop(name, validity=c.validity, oscillation=c.oscillation, stiction=c.stiction,
                         sensitivity=c.sensitivity, xi=xi, settling_time_s=settling_time_s,
                         settling_limit_s=settling_limit_s, shared_with=shared_with)


def diagnose_plant(loops: Mapping[str, Mapping], *, rel_tol: float = 0.1) -> dict[str, LoopDiagnosis]:
    """:func:`diagnose_window` on every loop, with oscillations grouped by period across the plant.

    ``loops`` maps a loop name to the keyword arguments of :func:`diagnose_window`
    (``pv`` required; ``op``, ``sp``, ``t``, ``ts_s``, ``delay_samples``, ``xi``, …).

    >>> t = np.arange(2000)
    >>> w = lambda p: {"pv": np.sin(2 * np.pi * t / p), "ts_s": 10.0}
    >>> out = diagnose_plant({"FIC101": w(72), "LIC204": w(70), "TIC3": w(9)})
    >>> out["FIC101"].items[0].message
    'oscillation at 12 min shared with LIC204'
    """
    computed, periods = {}, {}
    for name, kw in loops.items():
        kw = dict(kw)
        c = _compute(kw.pop("pv"), kw.pop("op", None), kw.pop("sp", None), kw.pop("t", None), kw.get("ts_s", 1.0),
                     kw.get("delay_samples"), kw.get("op_limits"), kw.get("integrating", False))
        computed[name] = (c, kw)
        if c.oscillation is not None and c.oscillation.oscillating:
            periods[name] = c.oscillation.period_s
    shared: dict[str, tuple[str, ...]] = {}
    for g in group_by_period(periods, rel_tol=rel_tol):
        for n in g.names:
            shared[n] = tuple(m for m in g.names if m != n)
    out = {}
    for name, (c, kw) in computed.items():
        out[name] = diagnose_loop(name, validity=c.validity, oscillation=c.oscillation, stiction=c.stiction,
                                  sensitivity=c.sensitivity, xi=kw.get("xi"), settling_time_s=kw.get("settling_time_s"),
                                  settling_limit_s=kw.get("settling_limit_s"), shared_with=shared.get(name, ()))
    return out


def share_oscillations(diagnoses: Mapping[str, Mapping | None], *, rel_tol: float = 0.1) -> dict[str, dict]:
    """Plant-wide: loops whose latest diagnoses oscillate with one period name each other (one root cause?).

    ``diagnoses`` maps each loop to its latest :meth:`LoopDiagnosis.to_dict` (or None). Returns
    the same dicts, the ``oscillation`` item of each loop in a group of two or more reworded
    "oscillation at P shared with A, B" and ``shared_with`` added; others unchanged.

    >>> osc = lambda p: {"loop": "x", "assessable": True, "primary": "r", "items": [
    ...     {"code": "oscillation", "severity": "warning", "message": "m", "recommendation": "r", "value": p}]}
    >>> out = share_oscillations({"FIC101": osc(720.0), "LIC204": osc(700.0), "TIC3": osc(95.0), "PIC9": None})
    >>> out["FIC101"]["items"][0]["message"], out["FIC101"]["shared_with"], "shared_with" in out["TIC3"]
    ('oscillation at 11.8 min shared with LIC204', ['LIC204'], False)
    """
    periods = {}
    for loop, d in diagnoses.items():
        item = next((i for i in (d or {}).get("items", ()) if i.get("code") == "oscillation"), None)
        if item is not None and item.get("value"):
            periods[loop] = float(item["value"])
    out = {k: (None if d is None else dict(d)) for k, d in diagnoses.items()}
    for group in group_by_period(periods, rel_tol=rel_tol):
        for loop in group.names:
            others = [m for m in group.names if m != loop]
            d = out[loop]
            items = [dict(i) for i in d["items"]]
            for i in items:
                if i["code"] == "oscillation":
                    i["message"] = f"oscillation at {format_period(group.period_s)} shared with {', '.join(others)}"
                    if i["recommendation"].startswith("linear oscillation"):
                        i["recommendation"] = "find the common root cause of the shared oscillation"
            d.update(items=items, shared_with=others, primary=items[0]["recommendation"])
    return out
