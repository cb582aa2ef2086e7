"""What a run lost, in words: the one-line summary behind exit status 3 (see :mod:`.contract`).

:func:`pipeline_losses` reads the counters of :meth:`Pipeline.stats
<cpa_stream.pipeline.engine.Pipeline.stats>` (gaps, late, duplicate, bad samples,
resyncs, dropped and incomplete windows, malformed messages, failed assessments)
and the windows whose assessment was refused; :func:`read_losses` reads an MCAP
:class:`~replay.mcap_log.ReadReport`. Each returns short phrases, empty when
nothing was lost.

Examples
--------
>>> pipeline_losses({"loops": {"L1": {"gaps": {"y": 12}, "windows_incomplete": 1}}, "bad_messages": 0,
...                  "windows": {"failed": 0}}, refused={"L1": 2})
['L1: 12 gap rows (y 12), 1 incomplete window(s) not assessed, 2 window(s) refused']
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

__all__ = ["pipeline_losses", "read_losses"]

_ROW_COUNTERS = (("gaps", "gap rows"), ("late", "late samples dropped"), ("duplicates", "duplicate samples dropped"),
                 ("bad_quality", "bad-quality rows"), ("non_finite", "non-finite rows"))


def _per_role(counts: Mapping[str, int] | None) -> tuple[int, str]:
    counts = {r: int(n) for r, n in (counts or {}).items() if n}
    return sum(counts.values()), " ".join(f"{r} {n}" for r, n in sorted(counts.items()))


def pipeline_losses(stats: Mapping[str, Any], *, refused: Mapping[str, int] | None = None) -> list[str]:
    """Phrases for everything the pipeline counted as lost or unusable."""
    out = []
    refused = dict(refused or {})
    for loop, st in (stats.get("loops") or {}).items():
        parts = []
        for key, words in _ROW_COUNTERS:
            n, detail = _per_role(st.get(key))
            if n:
                parts.append(f"{n} {words} ({detail})")
        if st.get("resyncs"):
            parts.append(f"{st['resyncs']} clock jump(s) (grid restarted)")
        if st.get("windows_dropped"):
            parts.append(f"{st['windows_dropped']} window(s) dropped at a grid restart")
        if st.get("windows_incomplete"):
            parts.append(f"{st['windows_incomplete']} incomplete window(s) not assessed")
        if refused.get(loop):
            parts.append(f"{refused.pop(loop)} window(s) refused")
        if parts:
            out.append(f"{loop}: " + ", ".join(parts))
    out += [f"{loop}: {n} window(s) refused" for loop, n in refused.items() if n]
    if stats.get("bad_messages"):
        out.append(f"{stats['bad_messages']} malformed message(s) skipped")
    failed = (stats.get("windows") or {}).get("failed")
    if failed:
        out.append(f"{failed} assessment(s) failed")
    return out


def read_losses(report) -> list[str]:
    """Phrases for what an MCAP read skipped (damaged chunks, a cut end, malformed payloads)."""
    out = []
    skipped = getattr(report, "skipped", ())
    if skipped:
        nbytes = sum(s.bytes for s in skipped)
        msgs = sum(s.messages or 0 for s in skipped)
        out.append(f"{len(skipped)} damaged chunk(s) skipped ({nbytes} bytes, {msgs} messages"
                   + (f", log time {report.skipped_time_range()}" if report.skipped_time_range() else "") + ")")
    if report.stopped_early:
        out.append(f"log read stopped early at byte {report.offset}: {report.error}")
    if getattr(report, "trailing_bytes", 0):
        out.append(f"{report.trailing_bytes} byte(s) after the footer ignored")
    if report.malformed:
        out.append(f"{report.malformed} malformed payload(s) skipped")
    return out
