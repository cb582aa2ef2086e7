"""The work done for one window, on the scheduler's worker: stationarity, assessment, ε–dither correlation.

The ``assess`` callable the pipeline is given has the signature::

    assess(y, *, loop: LoopConfig, seed: int, start_s: float, end_s: float,
           difference: int, stationary: bool | None) -> result

:func:`default_assess` maps it onto :func:`cpa_stream.assess.assessment.assess_window`
(imported lazily), translating the loop's settings into an ``AssessmentConfig``.

Seeds are derived from the base seed, the loop name and the window's start
index only (:func:`window_seed`), never from arrival order or wall time, so a
live run and a replay of its log give identical intervals.

Examples
--------
>>> window_seed(0, "FIC101", 250) == window_seed(0, "FIC101", 250) != window_seed(0, "FIC101", 500)
True
"""
from __future__ import annotations

import functools
import hashlib
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from cpa_stream.assess.assessment import AssessmentConfig, assess_window
from cpa_stream.config import GroupConfig, LoopConfig
from cpa_stream.errors import CpaError
from cpa_stream.assess.indices import SETTLING_REJECT_SAMPLES, harris_index
from cpa_stream.diagnostics.diagnosis import diagnose_loop, diagnose_window
from cpa_stream.assess.validity import check_validity
from cpa_stream.stream.records import WindowResult
from cpa_stream.assess.stationarity import check_stationarity
from cpa_stream.stream.window import WindowSnapshot

__all__ = ["WindowJob", "run_window", "window_seed", "default_assess", "required_roles", "Assess"]

Assess = Callable[..., Any]


def window_seed(base_seed: int, loop: str, start_index: int) -> int:
    """63-bit seed from ``blake2b(base_seed, loop, start_index)`` (stable across processes)."""
    digest = hashlib.blake2b(f"{int(base_seed)}\x00{loop}\x00{int(start_index)}".encode(), digest_size=8).digest()
    return int.from_bytes(digest, "little") >> 1


def required_roles(unit: LoopConfig | GroupConfig) -> tuple[str, ...]:
    """Signals that must be whole for a window to be assessed (a loop: ``y``; a group: all)."""
    return ("y",) if unit.kind == "loop" else tuple(unit.signals)


def default_assess(y, *, loop: LoopConfig, seed: int, start_s: float, end_s: float, difference: int,
                   stationary: bool | None):
    """Assess with :func:`cpa_stream.assess.assessment.assess_window` and the loop's settings."""
    return assess_window(y, delay_samples=loop.delay_samples, config=assessment_config(loop, int(difference)),
                         seed=seed, start_s=start_s, end_s=end_s, ts_s=loop.ts_s, stationary=stationary)


def assessment_config(loop: LoopConfig, difference: int) -> AssessmentConfig:
    """The loop's :class:`AssessmentConfig`, built (and validated) once per distinct setting, not per window."""
    return _assessment_config(loop.reps, loop.order, loop.max_order, loop.model, loop.level, tuple(loop.methods),
                              loop.threshold, int(difference))


@functools.lru_cache(maxsize=1024)
def _assessment_config(reps, order, max_order, model, level, methods, threshold, difference) -> AssessmentConfig:
    return AssessmentConfig(reps=reps, order=order, max_order=max_order, model=model, level=level, methods=methods,
                            threshold=threshold, difference=difference)


@dataclass(frozen=True)
class WindowJob:
    """One window waiting for the worker."""

    unit: LoopConfig | GroupConfig
    snapshot: WindowSnapshot
    seed: int

    @property
    def window(self) -> int:
        return self.snapshot.index


def _point(snap: WindowSnapshot, unit: LoopConfig) -> dict[str, Any] | None:
    fit = snap.ar_point
    if fit is None:
        return None
    try:
        xi = float(harris_index(fit.ar, delay_samples=unit.delay_samples))
    except (CpaError, ArithmeticError):
        xi = float("nan")
    return {"order": fit.order, "sigma2": fit.sigma2, "xi": xi, "eta": 1.0 / xi if xi > 0 else float("nan")}


def _xcorr(snap: WindowSnapshot, eps_roles, dither_roles, unit) -> tuple[Any, tuple[str, ...], list[str]]:
    """ε rows against dither rows, skipping (and flagging) roles with invalid rows."""
    flags = []
    bad = [r for r in (*eps_roles, *dither_roles) if snap.invalid.get(r)]
    if bad:
        return None, (), [f"xcorr skipped: {', '.join(bad)} incomplete"]
    if not eps_roles or not dither_roles:
        return None, (), flags
    from cpa_stream.mismatch.xcorr import dither_xcorr

    eps = np.stack([snap.values[r] for r in eps_roles])
    dith = np.stack([snap.values[r] for r in dither_roles])
    try:
        res = dither_xcorr(eps, dith, unit.xcorr_lags, level=unit.level, max_order=min(unit.max_order, 10))
    except CpaError as exc:
        return None, (), [f"xcorr failed: {exc}"]
    return res, tuple(dither_roles), flags


def _mode_gate(unit: LoopConfig, snap: WindowSnapshot) -> tuple[float | None, str | None]:
    """(service factor, refusal) of a loop with a ``mode`` signal: only controlling spans are assessed."""
    mode = snap.values.get("mode")
    if mode is None:
        return None, None
    controlling = np.isin(np.rint(mode), unit.auto_modes)
    share = float(controlling.mean())
    if controlling.all():
        return share, None
    unknown = int((~np.isfinite(mode)).sum())           # a gap or bad sample of the mode tag: not known to control
    other = int((~controlling).sum()) - unknown
    parts = ([f"loop not in automatic/cascade for {other}"] if other else []) + (
        [f"mode unknown (no valid mode sample) for {unknown}"] if unknown else [])
    return share, f"not assessed: {' and '.join(parts)} of {mode.size} samples (service factor {share:.0%})"


def _setpoint_moves(r: np.ndarray) -> int:
    """Set-point changes in a window: steps larger than 1e-9 of the set-point's scale."""
    scale = max(float(np.max(np.abs(r))), 1.0)
    return int(np.count_nonzero(np.abs(np.diff(r)) > 1e-9 * scale))


def _assessed_signal(unit: LoopConfig, snap: WindowSnapshot) -> tuple[np.ndarray | None, str, list[str]]:
    """The series the indices are computed on (None: refused, the flag says why), its name and the flags it raises
    (docs/methods.md#set-point-and-mode)."""
    y, r = snap.values["y"], snap.values.get("r")
    flags: list[str] = []
    if r is not None and not np.isfinite(r).all():       # the error r − y cannot be formed there
        missing = f"set-point r missing in {int((~np.isfinite(r)).sum())} of {r.size} samples"
        if unit.assess_on == "error":
            return None, "error", [f"not assessed: {missing} (assess_on = 'error')"]
        flags.append(f"{missing}: assessed on the PV")
        r = None
    if r is not None:
        moves = _setpoint_moves(r)
        if moves:
            flags.append(f"set-point moved {moves} time(s) in this window")
    if unit.assess_on == "error" and r is None:
        flags.append("assess_on = 'error' but the loop has no set-point 'r': assessed on the PV")
    if r is not None and unit.assess_on in ("auto", "error"):
        return r - y, "error", flags
    return y, "pv", flags


def _diagnosis(unit: LoopConfig, snap: WindowSnapshot, validity, assessment) -> dict[str, Any] | None:
    """The window's ordered findings (validity, oscillation, stiction, b sensitivity, tuning)."""
    if not unit.diagnostics:
        return None if validity.assessable else diagnose_loop(unit.name, validity=validity).to_dict()
    xi = tau_s = None
    if assessment is not None and hasattr(assessment, "harris"):
        xi = float(assessment.harris["xi"].value)
        tau = float(assessment.settling_time.value)
        tau_s = tau * unit.ts_s if np.isfinite(tau) else None
    sp = snap.values.get("r")
    sp = sp if sp is None or np.isfinite(sp).all() else None      # a gappy set-point: judged on the PV, as ξ is
    try:
        return diagnose_window(snap.values["y"], op=snap.values.get("u"), sp=sp, name=unit.name,
                               ts_s=unit.ts_s, delay_samples=unit.delay_samples, xi=xi, settling_time_s=tau_s,
                               settling_limit_s=SETTLING_REJECT_SAMPLES * unit.ts_s, op_limits=unit.op_limits,
                               validity=validity, judge_stiction=not {"ud", "rd"} & set(unit.signals),
                               integrating=unit.process == "integrating").to_dict()
    except CpaError as exc:
        return {"items": [], "primary": None, "error": f"{type(exc).__name__}: {exc}"}


def run_window(job: WindowJob, assess: Assess) -> WindowResult:
    """Everything computed for one window (runs on the worker thread)."""
    unit, snap = job.unit, job.snapshot
    base = dict(loop=unit.name, kind=unit.kind, window=snap.index, start_index=snap.start_index, n=snap.n,
                start_s=snap.start_s, end_s=snap.end_s, seed=job.seed, invalid=snap.invalid)
    missing = [r for r in required_roles(unit) if snap.invalid.get(r)]
    if missing:
        what = "; ".join(f"{r}: " + ", ".join(f"{n} {k}" for k, n in snap.invalid[r].items()) for r in missing)
        return WindowResult(**base, complete=False, flags=(f"incomplete window ({what}): not assessed",))
    if unit.kind == "group":
        eps_roles = [r for r in unit.signals if r.startswith("eps:")]
        ud_roles = [r for r in unit.signals if r.startswith("ud:")]
        xc, inputs, flags = _xcorr(snap, eps_roles, ud_roles, unit)
        return WindowResult(**base, complete=True, xcorr=xc, xcorr_inputs=inputs, flags=tuple(flags))
    service, refusal = _mode_gate(unit, snap)
    if refusal:
        return WindowResult(**base, complete=True, service_factor=service, flags=(refusal,))
    validity = check_validity(snap.values["y"], op=snap.values.get("u"), op_limits=unit.op_limits)
    if not validity.assessable:
        return WindowResult(**base, complete=True, service_factor=service, flags=(f"not assessed: {validity.reason}",),
                            diagnosis=_diagnosis(unit, snap, validity, None))
    y, assessed_on, flags = _assessed_signal(unit, snap)
    if y is None:
        return WindowResult(**base, complete=True, service_factor=service, flags=tuple(flags),
                            assessed_on=assessed_on, diagnosis=_diagnosis(unit, snap, validity, None))
    try:
        stat = check_stationarity(y) if unit.stationarity == "adf_kpss" else None
    except CpaError as exc:  # e.g. a noise-free sinusoid: the test's AR fits are singular, and so would the index's be
        return WindowResult(**base, complete=True, service_factor=service, flags=tuple(flags),
                            error=f"{type(exc).__name__}: {exc}", assessed_on=assessed_on,
                            diagnosis=_diagnosis(unit, snap, validity, None))
    if stat is not None and not stat.stationary:
        flags.append(f"non-stationary window (ADF p={stat.adf_pvalue:.3g}, KPSS p={stat.kpss_pvalue:.3g}: "
                     f"{stat.verdict})")
    d = 1 if unit.difference == "always" or (unit.difference == "auto" and stat is not None and stat.difference) else 0
    if d:
        flags.append("differenced once before assessment: the index then judges the changes of the signal, "
                     "not its drift")
    eps_roles = ["eps"] if "eps" in unit.signals else []
    xc, inputs, xflags = _xcorr(snap, eps_roles, [r for r in ("ud", "rd") if r in unit.signals], unit)
    flags += xflags
    error, assessment = None, None
    try:
        assessment = assess(y, loop=unit, seed=job.seed, start_s=snap.start_s, end_s=snap.end_s, difference=d,
                            stationary=None if stat is None else stat.stationary)
    except CpaError as exc:  # a window the method cannot handle is a marked result, not a crash
        error = f"{type(exc).__name__}: {exc}"
    return WindowResult(**base, complete=True, stationarity=stat, differenced=d, point=_point(snap, unit),
                        assessment=assessment, xcorr=xc, xcorr_inputs=inputs, flags=tuple(flags), error=error,
                        assessed_on=assessed_on, service_factor=service,
                        diagnosis=_diagnosis(unit, snap, validity, assessment))
