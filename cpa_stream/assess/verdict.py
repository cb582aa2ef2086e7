"""The verdict on a window: one vocabulary for the CLI tables, the results bus and the viewer.

What a control engineer expects from a traffic light, judged on the *interval* of ξ
(``docs/methods.md#verdict``), not on the point estimate alone:

* ``"poor"`` — the whole interval lies above the alarm level ``xi_alarm``;
* ``"marginal"`` — the interval straddles it;
* ``"ok"`` — the whole interval lies below it;
* ``"slow"`` — ``"ok"`` on ξ, but the settling time exceeds :data:`SETTLING_LIMIT_SAMPLES`
  (a rejected settling time, null in the record, flags the window and counts as slow);
* ``"not assessed"`` — the window has no ξ (gaps, refused data: the reason is in its flags);
* ``"error"`` — the assessment failed;
* ``"no data"`` — the loop has no window at all.

The interval used is the window's recommended one (``harris.method``), else :data:`BAND_METHOD`.
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Literal

from cpa_stream.assess.indices import SETTLING_REJECT_SAMPLES, SETTLING_REJECTED

__all__ = ["Verdict", "VERDICTS", "XI_ALARM", "BAND_METHOD", "SETTLING_LIMIT_SAMPLES", "verdict", "band"]

Verdict = Literal["poor", "marginal", "ok", "slow", "not assessed", "error", "no data"]
#: every verdict, worst first (the order tables and rankings sort by)
VERDICTS: tuple[str, ...] = ("poor", "marginal", "slow", "ok", "not assessed", "error", "no data")
#: default alarm level on ξ: twice the minimum variance
XI_ALARM = 2.0
#: the interval drawn and judged when a record does not name its recommended one
BAND_METHOD = "bc_percentile"
#: a settling time beyond this many samples makes an otherwise good loop "slow"
SETTLING_LIMIT_SAMPLES = SETTLING_REJECT_SAMPLES


def band(estimate: Mapping[str, Any] | None, method: str | None = None) -> tuple[float | None, float | None]:
    """``(low, high)`` of an index estimate's interval ``method`` (default: its own ``method``, else BAND_METHOD)."""
    est = estimate or {}
    ci = est.get("ci") or {}
    lo_hi = ci.get(method or est.get("method") or BAND_METHOD) or next(iter(ci.values()), None)
    return (None, None) if not lo_hi else (lo_hi[0], lo_hi[1])


def verdict(rec: Mapping[str, Any] | None, *, xi_alarm: float = XI_ALARM, band_method: str | None = None) -> str:
    """Verdict of one window record (module docstring).

    Examples
    --------
    >>> verdict({"harris": {"xi": 3.1, "ci": {"bc_percentile": [2.4, 4.0]}}})
    'poor'
    >>> verdict({"harris": {"xi": 1.4, "ci": {"bc_percentile": [1.2, 1.7]}}, "settling_time": {"value": 420}})
    'slow'
    >>> verdict({"harris": {"xi": 1.4, "ci": {}}, "settling_time": {"value": None}, "flags": [SETTLING_REJECTED]})
    'slow'
    >>> verdict({"harris": None, "flags": ["constant signal (dead tag?)"]}), verdict(None)
    ('not assessed', 'no data')
    """
    if rec is None:
        return "no data"
    if rec.get("error"):
        return "error"
    harris = rec.get("harris")
    if not rec.get("complete", True) or not harris or harris.get("xi") is None:
        return "not assessed"
    xi = harris["xi"]
    lo, hi = band(harris, band_method)
    lo = xi if lo is None else lo
    hi = xi if hi is None else hi
    if lo > xi_alarm:
        return "poor"
    if hi < xi_alarm:
        tau = (rec.get("settling_time") or {}).get("value")
        rejected = any(str(f).startswith(SETTLING_REJECTED.split(":")[0]) for f in rec.get("flags") or ())
        return "slow" if rejected or (tau is not None and tau > SETTLING_LIMIT_SAMPLES) else "ok"
    return "marginal"
