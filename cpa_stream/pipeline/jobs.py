"""The work done for one window, on the scheduler's worker: stationarity, assessment, ε–dither correlation.

The ``assess`` callable the pipeline is given has the signature::

    assess(y, *, loop: LoopConfig, seed: int, start_s: float, end_s: float,
           difference: int, stationary: bool | None) -> result

:func:`default_assess` maps it onto :func:`cpa_stream.assessment.assess_window`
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

import hashlib
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from ..config import GroupConfig, LoopConfig
from ..errors import CpaError
from ..indices import harris_index
from .dead_tag import frozen_reason
from .records import WindowResult
from .stationarity import check_stationarity
from .window import WindowSnapshot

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
    """Assess with :func:`cpa_stream.assessment.assess_window` and the loop's settings."""
    from ..assessment import AssessmentConfig, assess_window

    cfg = AssessmentConfig(reps=loop.reps, order=loop.order, max_order=loop.max_order, model=loop.model,
                           level=loop.level, methods=tuple(loop.methods), threshold=loop.threshold,
                           difference=int(difference))
    return assess_window(y, delay_samples=loop.delay_samples, config=cfg, seed=seed, start_s=start_s,
                         end_s=end_s, ts_s=loop.ts_s, stationary=stationary)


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
    from ..mismatch.xcorr import dither_xcorr

    eps = np.stack([snap.values[r] for r in eps_roles])
    dith = np.stack([snap.values[r] for r in dither_roles])
    try:
        res = dither_xcorr(eps, dith, unit.xcorr_lags, level=unit.level, max_order=min(unit.max_order, 10))
    except CpaError as exc:
        return None, (), [f"xcorr failed: {exc}"]
    return res, tuple(dither_roles), flags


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
    y = snap.values["y"]
    dead = frozen_reason(y)
    if dead:                         # before ADF/KPSS and the fit, which fail on it without saying why
        return WindowResult(**base, complete=True, point=_point(snap, unit), flags=(dead,), error=dead)
    flags: list[str] = []
    stat = check_stationarity(y) if unit.stationarity == "adf_kpss" else None
    if stat is not None and not stat.stationary:
        flags.append(f"non-stationary window (ADF p={stat.adf_pvalue:.3g}, KPSS p={stat.kpss_pvalue:.3g}: "
                     f"{stat.verdict})")
    d = 1 if unit.difference == "always" or (unit.difference == "auto" and stat is not None and stat.difference) else 0
    if d:
        flags.append("differenced once before assessment")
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
                        assessment=assessment, xcorr=xc, xcorr_inputs=inputs, flags=tuple(flags), error=error)
