"""Is a window fit to assess? Data-validity checks, each with a one-line reason.

Checks (each a :class:`Finding` with a stable ``code``):

* ``nonfinite`` — NaN/inf samples (error above ``max_nonfinite_share``).
* ``dead_value`` — every value below the smallest normal float32 (a dead tag
  written as a denormal, e.g. 3.5e-44) — error.
* ``frozen`` — the window is constant to ``frozen_rtol`` of its level, or a held value
  with rare steps (``frozen_hold_share`` of consecutive samples unchanged) — error
  ("constant signal (dead tag?)": ADF, KPSS and the AR fit fail on it without saying why).
* ``frozen_span`` — the longest run of one repeated value covers more than
  ``frozen_share`` of the window — warning.
* ``compressed`` — the share of samples equal to their predecessor exceeds
  ``repeat_share`` (historian exception/compression reporting, sample-and-hold) — warning.
* ``interpolated`` — the share of zero second differences exceeds
  ``repeat_share`` (linear interpolation between compressed points) — warning.
* ``quantised`` — fewer than ``min_levels`` distinct values, or a quantisation
  step above ``quant_step_share`` of the standard deviation — warning.
* ``op_saturated`` — the OP sits at a limit (given, or its own min/max when
  it stays there) for more than ``saturation_share`` — error above 50 %, else warning.
* ``spikes`` — Hampel outliers: ``|y − running median| > spike_z · 1.4826 MAD`` — warning.
* ``duplicate_stamps``, ``unordered_stamps``, ``missing_stamps`` — from the time
  stamps ``t`` (duplicates, steps backwards, gaps beyond 1.5 sample times).

Examples
--------
>>> import numpy as np
>>> res = check_validity(np.full(500, 3.5e-44))
>>> res.assessable, res.reason
(False, 'dead tag: every value below 1.2e-38 (max |y| = 3.5e-44)')
>>> check_validity(np.random.default_rng(0).standard_normal(500)).findings
()
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy import ndimage

from cpa_stream.errors import InvalidParameterError

__all__ = ["Severity", "Finding", "ValidityResult", "check_validity", "frozen_reason", "FLOAT32_TINY"]

Severity = Literal["info", "warning", "error"]
#: Smallest normal float32; a PV entirely below it is a dead tag, not a measurement.
FLOAT32_TINY = float(np.finfo(np.float32).tiny)


@dataclass(frozen=True)
class Finding:
    """One validity (or diagnosis) finding.

    Attributes
    ----------
    code : str
        Stable identifier (``"frozen"``, ``"op_saturated"``, …).
    severity : {"info", "warning", "error"}
        ``"error"``: the window cannot be assessed.
    message : str
        One line for people.
    value : float
        The number behind it (a share, a count, a value); NaN when none.
    """

    code: str
    severity: Severity
    message: str
    value: float = float("nan")

    def to_dict(self) -> dict:
        v = self.value
        return {"code": self.code, "severity": self.severity, "message": self.message,
                "value": None if not math.isfinite(v) else float(v)}


@dataclass(frozen=True)
class ValidityResult:
    """All findings on one window.

    Attributes
    ----------
    findings : tuple of Finding
        In check order; empty when the window is clean.
    n_samples : int
    """

    findings: tuple[Finding, ...]
    n_samples: int

    @property
    def assessable(self) -> bool:
        """No finding of severity "error"."""
        return not any(f.severity == "error" for f in self.findings)

    @property
    def reason(self) -> str:
        """The first error's message ("" when assessable)."""
        return next((f.message for f in self.findings if f.severity == "error"), "")

    def codes(self) -> tuple[str, ...]:
        return tuple(f.code for f in self.findings)

    def to_dict(self) -> dict:
        return {"assessable": self.assessable, "reason": self.reason, "n_samples": self.n_samples,
                "findings": [f.to_dict() for f in self.findings]}


def _longest_run(x: np.ndarray) -> int:
    if x.size == 0:
        return 0
    change = np.flatnonzero(np.diff(x) != 0)
    edges = np.r_[-1, change, x.size - 1]
    return int(np.max(np.diff(edges)))


def _signal_checks(y: np.ndarray, name: str, p: dict) -> list[Finding]:
    out: list[Finding] = []
    n = y.size
    ay = np.abs(y)
    if np.max(ay) < FLOAT32_TINY:
        return [Finding("dead_value", "error",
                        f"dead tag: every value below {FLOAT32_TINY:.2g} (max |{name}| = {np.max(ay):.2g})", float(np.max(ay)))]
    spread = float(np.ptp(y))
    if spread <= p["frozen_rtol"] * float(np.median(ay)):
        same = (f"all {n} samples equal {y[0]:.6g}" if spread == 0 else
                f"all {n} samples within {spread:.2g} of {y[0]:.6g}, a relative spread below {p['frozen_rtol']:g}")
        return [Finding("frozen", "error", f"constant signal (dead tag?): {same}"
                        + ("" if name == "y" else f" ({name})"), float(y[0]))]
    held = float(np.mean(np.diff(y) == 0))
    if held >= p["frozen_hold_share"]:
        return [Finding("frozen", "error", f"constant signal (dead tag?): frozen, {held:.1%} of consecutive "
                        f"samples unchanged (limit {p['frozen_hold_share']:.0%})" + ("" if name == "y" else f" ({name})"),
                        held)]
    run = _longest_run(y)
    if run > p["frozen_share"] * n:
        out.append(Finding("frozen_span", "warning", f"{name} frozen for {run} of {n} samples", run / n))
    d1 = np.diff(y)
    repeat = float(np.mean(d1 == 0))
    if repeat > p["repeat_share"]:
        out.append(Finding("compressed", "warning",
                           f"{name}: {100 * repeat:.0f} % of samples repeat the previous value (historian compression?)", repeat))
    d2 = np.diff(d1)
    lin = float(np.mean(np.abs(d2) <= 1e-9 * max(spread, 1e-300))) if d2.size else 0.0
    if lin > p["repeat_share"] and lin - repeat > 0.1:
        out.append(Finding("interpolated", "warning",
                           f"{name}: {100 * lin:.0f} % of samples lie on straight lines (interpolated between compressed points)", lin))
    levels = np.unique(y)
    sd = float(np.std(y))
    step = float(np.min(np.diff(levels))) if levels.size > 1 else 0.0
    if levels.size < p["min_levels"] or (sd > 0 and step > p["quant_step_share"] * sd):
        out.append(Finding("quantised", "warning",
                           f"{name} quantised: {levels.size} distinct levels, step {step:.3g} = {step / sd:.2f} standard deviations",
                           float(levels.size)))
    med = ndimage.median_filter(y, size=p["spike_window"], mode="nearest")
    resid = y - med
    mad = 1.4826 * float(np.median(np.abs(resid - np.median(resid))))
    if mad > 0:
        k = int(np.sum(np.abs(resid) > p["spike_z"] * mad))
        if k:
            out.append(Finding("spikes", "warning", f"{name}: {k} spike(s) beyond {p['spike_z']:g} robust sigma", float(k)))
    return out


def _saturation(op: np.ndarray, limits, share_max: float) -> list[Finding]:
    if limits is None and op.size and np.ptp(op) == 0:     # one value: no side to name, and no control either way
        return [Finding("op_saturated", "error", f"not controlling: OP constant at {float(op[0]):.4g} for the whole "
                        "window (at a limit, or held)", 1.0)]
    lo, hi = (np.min(op), np.max(op)) if limits is None else limits
    span = float(np.ptp(op)) or 1.0
    tol = 1e-6 * max(span, abs(float(hi) - float(lo)), 1e-12)
    out = []
    for side, lim in (("low", lo), ("high", hi)):
        at = float(np.mean(np.abs(op - lim) <= tol))
        if limits is None and at < 0.05:
            continue                                           # an own extreme touched briefly is no limit
        if at > share_max:
            sev: Severity = "error" if at > 0.5 else "warning"
            msg = (f"not controlling: OP at its {side} limit {float(lim):.4g} for {100 * at:.0f} % of the window"
                   if sev == "error" else f"OP at its {side} limit {float(lim):.4g} for {100 * at:.0f} % of the window")
            out.append(Finding("op_saturated", sev, msg, at))
    return out


def _stamps(t: np.ndarray, ts_s: float | None) -> list[Finding]:
    out = []
    dt = np.diff(t)
    if dt.size == 0:
        return out
    dup = int(np.sum(dt == 0))
    if dup:
        out.append(Finding("duplicate_stamps", "warning", f"{dup} duplicated time stamp(s)", float(dup)))
    back = int(np.sum(dt < 0))
    if back:
        out.append(Finding("unordered_stamps", "error", f"time stamps step backwards {back} time(s)", float(back)))
    pos = dt[dt > 0]
    step = float(ts_s) if ts_s else (float(np.median(pos)) if pos.size else 0.0)
    if step > 0:
        gaps = pos[pos > 1.5 * step]
        missing = int(np.sum(np.round(gaps / step) - 1))
        if missing:
            out.append(Finding("missing_stamps", "warning",
                               f"{missing} missing sample(s) in {gaps.size} gap(s) (sample time {step:g})", float(missing)))
    return out


DEFAULTS = {"max_nonfinite_share": 0.0, "frozen_rtol": 1e-9, "frozen_hold_share": 0.95, "frozen_share": 0.5,
            "repeat_share": 0.3,
            "min_levels": 10, "quant_step_share": 0.5, "saturation_share": 0.05, "spike_z": 8.0, "spike_window": 7}


def check_validity(y, *, op=None, t=None, ts_s: float | None = None, op_limits: tuple[float, float] | None = None,
                   **thresholds) -> ValidityResult:
    """Data-validity checks on one window (see the module docstring for each code).

    Parameters
    ----------
    y : array_like, shape (N,)
        The PV (or the signal to be assessed).
    op : array_like, shape (N,), optional
        Controller output, for the saturation check (and the same signal checks).
    t : array_like, shape (N,), optional
        Time stamps (any unit consistent with ``ts_s``).
    ts_s : float, optional
        Nominal sample time; default the median positive step of ``t``.
    op_limits : (lo, hi), optional
        OP limits; default: the OP's own min and max when it rests there.
    **thresholds
        Override entries of :data:`DEFAULTS`.

    Returns
    -------
    ValidityResult
    """
    unknown = sorted(set(thresholds) - set(DEFAULTS))
    if unknown:
        raise InvalidParameterError(f"thresholds: unknown {unknown}; expected some of {sorted(DEFAULTS)}")
    p = {**DEFAULTS, **thresholds}
    y = np.asarray(y, dtype=float)
    if y.ndim != 1 or y.size < 2:
        raise InvalidParameterError(f"y: expected a 1-D window of >= 2 samples, got shape {y.shape}")
    findings: list[Finding] = []
    if t is not None:
        t = np.asarray(t, dtype=float)
        if t.shape != y.shape:
            raise InvalidParameterError(f"t: expected shape {y.shape} like y, got {t.shape}")
        findings += _stamps(t, ts_s)
    for name, x in (("y", y),) + ((("op", np.asarray(op, dtype=float)),) if op is not None else ()):
        if x.shape != y.shape:
            raise InvalidParameterError(f"{name}: expected shape {y.shape} like y, got {x.shape}")
        ok = np.isfinite(x)
        bad = 1.0 - float(np.mean(ok))
        if bad > 0:
            sev: Severity = "error" if bad > p["max_nonfinite_share"] else "warning"
            findings.append(Finding("nonfinite", sev, f"{name}: {100 * bad:.1f} % of samples are NaN or inf", bad))
        if ok.sum() < 2:
            continue
        checks = _signal_checks(x[ok], name, p)
        if name == "op":
            saturated = _saturation(x[ok], op_limits, p["saturation_share"])
            if saturated:   # an OP resting at its limit is saturated, not a frozen sensor
                checks = [f for f in checks if f.code not in ("frozen", "frozen_span", "compressed", "quantised")]
            checks += saturated
        findings += checks
    return ValidityResult(tuple(findings), int(y.size))


def frozen_reason(y) -> str | None:
    """Why ``y`` is no live signal (a dead or frozen tag: the ``dead_value`` / ``frozen`` errors), or None.

    >>> frozen_reason(np.full(500, 3.2))
    'constant signal (dead tag?): all 500 samples equal 3.2'
    >>> frozen_reason(np.random.default_rng(0).standard_normal(500)) is None
    True
    """
    x = np.asarray(y, dtype=float)
    x = x[np.isfinite(x)]
    if x.size < 2:
        return None
    return next((f.message for f in _signal_checks(x, "y", DEFAULTS) if f.code in ("dead_value", "frozen")), None)
