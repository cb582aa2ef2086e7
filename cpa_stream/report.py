"""Pipeline results as the window records every output shares (JSON, tables, recordings; docs/formats.md#window-record).

One function turns a :class:`~cpa_stream.pipeline.records.WindowResult` into the
window record of ``assess`` / ``inspect`` JSON, so that ``assess``, ``watch``,
``replay`` and the Rerun recording cannot drift apart. Windows that were not
assessed (gaps, bad samples, a failed fit) keep their place with ``harris`` and
``settling_time`` null and the reason in ``flags``: marked, never faked.
"""
from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

__all__ = ["window_record", "loop_report"]


def window_record(result: Any) -> dict[str, Any]:
    """Window record of one pipeline window result (docs/formats.md#pipeline-additions).

    Examples
    --------
    >>> from cpa_stream.pipeline.records import WindowResult
    >>> r = WindowResult(loop="L", kind="loop", window=0, start_index=0, n=10, start_s=0.0, end_s=9.0,
    ...                  seed=1, complete=False, flags=("incomplete window (y: 2 gap): not assessed",))
    >>> rec = window_record(r)
    >>> rec["harris"] is None, rec["flags"]
    (True, ['incomplete window (y: 2 gap): not assessed'])
    """
    assessed = result.assessment.to_dict() if hasattr(result.assessment, "to_dict") else None
    rec: dict[str, Any] = {
        "start_s": result.start_s, "end_s": result.end_s, "n": result.n,
        "stationary": result.stationary, "order": None, "harris": None, "settling_time": None,
    }
    if assessed is not None:
        rec.update(assessed)
        rec["start_s"], rec["end_s"], rec["n"] = result.start_s, result.end_s, result.n
        if result.stationary is not None:
            rec["stationary"] = result.stationary
    flags = list(result.flags) + [f for f in (assessed or {}).get("flags", []) if f not in result.flags]
    if result.error:
        flags.append(f"not assessed: {result.error}")
    rec["flags"] = flags
    rec["window"] = result.window
    rec["seed"] = result.seed
    if result.point is not None:
        rec["point"] = {k: (int(v) if k == "order" and v is not None else _finite(v)) for k, v in result.point.items()}
    return rec


def _finite(v: Any) -> float | None:
    """JSON has no inf/NaN: a non-finite number (e.g. ξ of an unstable point fit) becomes null."""
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def loop_report(loop: str, results: Iterable[Any]) -> dict[str, Any]:
    """``{"loop": loop, "windows": [...]}`` ordered by window index."""
    return {"loop": loop, "windows": [window_record(r) for r in sorted(results, key=lambda r: r.window)]}
