"""A large plant's window records, one entity per plant area (docs/formats.md#large-plants).

A recording that opens on the plant overview (more loops than
:data:`~recorders.blueprints.MAX_LOOP_TABS`, areas known) does not give each loop its ~16
entities (ξ, its interval edges and band, η, τ_s, order, …): the web viewer pays per chunk it
ingests, and a chunk holds one entity (docs/scaling.md#4-what-breaks-first). Instead every
window record goes to its area's ``areas/<area>/assessment`` (a ``TextDocument`` of the
record's JSON plus a ``loop`` column), sent one chunk per area (:class:`AreaRecords`); ξ is
kept per loop only for the loops the overview draws over time
(:data:`recorders.blueprints.TREND_LOOPS`).
``cpa-stream inspect`` reads the records from either layout (:func:`replay.rrd.windows_of`),
and ``cpa-stream area`` turns one area's records back into the per-loop entities and tabs
of a small plant (:mod:`replay.area_copy`).

Examples
--------
>>> area_records_path("north/unit1")
'areas/north/unit1/assessment'
"""
from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from typing import Any

import rerun as rr

from recorders.timelines import time_columns

__all__ = ["AREAS", "LOOP_COLUMN", "area_records_path", "AreaRecords", "area_of_loops"]

#: the root of the per-area entities
AREAS = "areas"
#: the component that names each record's loop (an ``AnyValues`` column)
LOOP_COLUMN = "loop"


def area_records_path(area: str) -> str:
    """The entity of an area's window records (the area's parts as path parts, like ``loops/<loop>``)."""
    return f"{AREAS}/{area}/assessment"


class AreaRecords:
    """The window records of a large plant, buffered per area and sent as one chunk per area (``send_columns``).

    Row by row, Rerun's batcher would cut a chunk per area every flush tick (200 ms). Here an area's rows go out
    together, ordered by window, at :meth:`flush` (the sink flushes before each summary and at close) or when
    ``max_rows`` are waiting.
    """

    def __init__(self, rec: rr.RecordingStream, *, max_rows: int = 4096):
        self.rec, self.max_rows = rec, int(max_rows)
        self._rows: dict[str, list[tuple]] = {}

    def add(self, area: str, loop: str, window: Mapping[str, Any], index: int, *, plant_time_s: float | None,
            wall_time_ns: int | None = None) -> None:
        """One window record of ``loop``: a row of ``area``'s records at its window index and plant time."""
        rows = self._rows.setdefault(area, [])
        rows.append((int(index), plant_time_s, wall_time_ns, loop, json.dumps(window, allow_nan=False)))
        if len(rows) >= self.max_rows:
            self.flush(area)

    def flush(self, area: str | None = None) -> None:
        """Send the waiting rows (of ``area``, or of every area)."""
        for a in [area] if area is not None else list(self._rows):
            rows = sorted(self._rows.pop(a, []), key=lambda r: (r[0], r[1] if r[1] is not None else -math.inf))
            by_timelines: dict[tuple[bool, bool], list[tuple]] = {}
            for r in rows:      # a time column has no gaps: rows without a plant or wall time go apart
                by_timelines.setdefault((r[1] is not None, r[2] is not None), []).append(r)
            for (plant, wall), part in by_timelines.items():
                self.rec.send_columns(
                    area_records_path(a),
                    indexes=time_columns(window=[r[0] for r in part],
                                         plant_time_s=[r[1] for r in part] if plant else None,
                                         wall_time_ns=[r[2] for r in part] if wall else None),
                    columns=[*rr.TextDocument.columns(text=[r[4] for r in part],
                                                      media_type=["application/json"] * len(part)),
                             *rr.AnyValues.columns(**{LOOP_COLUMN: [r[3] for r in part]})])


def area_of_loops(areas: Mapping[str, Sequence[str]]) -> dict[str, str]:
    """``{loop: area}`` of ``{area: loops}``."""
    return {lp: area for area, loops in areas.items() for lp in loops}
