"""What a run lost, in words: the one-line summary behind exit status 3 (see :mod:`.contract`).

:func:`pipeline_losses` reads the counters of :meth:`Pipeline.stats
<cpa_stream.stream.engine.Pipeline.stats>` (gaps, late, duplicate, bad samples,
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

from collections.abc import Iterable, Mapping
from typing import Any

from cpa_stream.errors import DataFileError

__all__ = ["pipeline_losses", "read_losses", "topic_losses"]

_ROW_COUNTERS = (("gaps", "gap rows"), ("late", "late samples dropped"), ("duplicates", "duplicate samples dropped"),
                 ("bad_quality", "bad-quality rows"), ("non_finite", "non-finite rows"))


def _per_role(counts: Mapping[str, int] | None) -> tuple[int, str]:
    counts = {r: int(n) for r, n in (counts or {}).items() if n}
    return sum(counts.values()), " ".join(f"{r} {n}" for r, n in sorted(counts.items()))


def _refusal(value) -> str:
    n, why = value if isinstance(value, tuple) else (value, None)
    return f"{n} window(s) refused" + (f" ({why})" if why else "")


def pipeline_losses(stats: Mapping[str, Any], *, refused: Mapping[str, Any] | None = None) -> list[str]:
    """Phrases for everything the pipeline counted as lost or unusable.

    ``refused``: per loop, the number of windows whose assessment was refused, or
    ``(number, first reason)``.
    """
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
            parts.append(_refusal(refused.pop(loop)))
        if parts:
            out.append(f"{loop}: " + ", ".join(parts))
    out += [f"{loop}: {_refusal(v)}" for loop, v in refused.items() if v]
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
        lost = getattr(report, "lost_messages", None)
        when = report.skipped_time_range()
        out.append(f"{len(skipped)} damaged chunk(s) skipped ({nbytes} bytes"
                   + (f", {lost} messages" if lost is not None else ", messages uncounted")
                   + (f", log time {when}" if when else "") + ")")
    if report.stopped_early:
        out.append(f"log read stopped early at byte {report.offset}: {report.error}")
    if getattr(report, "trailing_bytes", 0):
        out.append(f"{report.trailing_bytes} byte(s) after the footer ignored")
    if report.malformed:
        out.append(f"{report.malformed} malformed payload(s) skipped")
    return out


def topic_losses(config, found: Iterable[str], path: str) -> list[str]:
    """Phrases for configured topics the input lacks; :class:`DataFileError` (listing what it has) when no loop
    or group has its required data."""
    found = set(found)
    out, usable = [], 0
    for u in config.units:
        required = {"y"} if u.kind == "loop" else set(u.signals)
        absent = {r: tp for r, tp in u.signals.items() if tp not in found}
        if absent:
            what = ", ".join(f"{r} {tp!r}" for r, tp in absent.items())
            out.append(f"{u.name}: {'no data' if required & set(absent) else 'partly without data'} "
                       f"(not in the input: {what})")
        if not required & set(absent):
            usable += 1
    if not usable:
        wanted = sorted({tp for u in config.units for tp in u.signals.values()})
        raise DataFileError(f"{path}: none of the configured loops has its data in the input (wanted "
                            f"{', '.join(wanted)}); found {len(found)} topic(s)/column(s): "
                            f"{', '.join(sorted(found)) or 'none'}")
    return out
