"""Plant areas of a loop recording: which loops belong together, and the per-area summary table.

A loop's area is the ``<area...>`` part of its ``y`` topic (``<prefix>/<area...>/<loop>/y``,
docs/formats.md#signals-and-topics); a loop whose topic has no area, or whose ``y`` is not a
topic (a column of a table), is in :data:`NO_AREA`. A recording that knows its areas and has
more loops than loop tabs opens on the plant overview (:func:`recorders.blueprints.make_blueprint`),
whose area table (:func:`area_markdown`, written at ``summary/areas``) says which area to open
with ``cpa-stream area REC.rrd AREA`` (docs/formats.md#large-plants).

Examples
--------
>>> plant_areas({"FIC1": "plant/north/FIC1/y", "TIC2": "plant/south/u3/TIC2/y", "X": "col7"})
{'north': ['FIC1'], 'south/u3': ['TIC2'], 'other': ['X']}
"""
from __future__ import annotations

import math
import statistics
from collections.abc import Mapping, Sequence
from typing import Any

from cpa_stream.errors import PayloadError
from cpa_stream.payload import parse_topic

__all__ = ["NO_AREA", "plant_areas", "area_markdown"]

#: the area of a loop whose ``y`` names no area
NO_AREA = "other"


def plant_areas(y_topics: Mapping[str, str | None]) -> dict[str, list[str]]:
    """``{area: [loop, …]}`` from each loop's ``y`` topic, areas and loops in first-seen order."""
    out: dict[str, list[str]] = {}
    for loop, topic in y_topics.items():
        try:
            area = parse_topic(topic or "").area or NO_AREA
        except PayloadError:        # not a topic (a table column): the loop still has a home
            area = NO_AREA
        out.setdefault(area, []).append(loop)
    return out


def _fmt(x: float) -> str:
    return "–" if x is None or math.isnan(x) else f"{x:.3g}"


def area_markdown(ranked: Sequence[Any], areas: Mapping[str, Sequence[str]], *, alarm_xi: float | None = None,
                  recording: str = "REC.rrd", max_rows: int = 1000) -> str:
    """The per-area table of the overview, worst area (highest ξ of its worst loop) first.

    ``ranked`` are :class:`recorders.blueprints.LoopRankResult` rows (``loop``, ``xi``, ``status``).
    """
    by_loop = {r.loop: r for r in ranked}
    rows = []
    for area, loops in areas.items():
        xis = [by_loop[lp].xi for lp in loops if lp in by_loop and not math.isnan(by_loop[lp].xi)]
        worst = max((by_loop[lp] for lp in loops if lp in by_loop and not math.isnan(by_loop[lp].xi)),
                    key=lambda r: r.xi, default=None)
        poor = sum(1 for lp in loops if lp in by_loop and by_loop[lp].status == "poor")
        above = sum(1 for x in xis if alarm_xi is not None and x > alarm_xi)
        rows.append((area, len(loops), len(xis), above, poor, worst, statistics.median(xis) if xis else math.nan))
    rows.sort(key=lambda r: (r[5] is None, -(r[5].xi if r[5] else 0.0), r[0]))
    alarm = f"ξ > {alarm_xi:g}" if alarm_xi is not None else "above alarm"
    head = [f"**{len(rows)} areas**, worst loop first. Open one area's loop tabs with "
            f"`cpa-stream area {recording} AREA` (docs/formats.md#large-plants).", "",
            f"| area | loops | assessed | {alarm} | poor | worst loop | its ξ | median ξ |",
            "|:---|---:|---:|---:|---:|:---|---:|---:|"]
    body = [f"| {a} | {n} | {k} | {above} | {poor} | {w.loop if w else '–'} | {_fmt(w.xi) if w else '–'} | {_fmt(med)} |"
            for a, n, k, above, poor, w, med in rows[:max_rows]]
    tail = ["", f"… and {len(rows) - max_rows} more areas (`cpa-stream area {recording}` lists them)."] \
        if len(rows) > max_rows else []
    return "\n".join(head + body + tail)
