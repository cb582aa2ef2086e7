"""A large plant's window records, one entity per plant area (docs/formats.md#large-plants).

A recording that opens on the plant overview (more loops than
:data:`~recorders.blueprints.MAX_LOOP_TABS`, areas known) does not give each loop its ~16
entities (ξ, its interval edges and band, η, τ_s, order, …): the web viewer pays per chunk it
ingests, and a chunk holds one entity, so a 10 000-loop file of ~170 000 chunks never drew
(docs/scaling.md#4-what-breaks-first). Instead every window record goes to its area's
``areas/<area>/assessment`` (a ``TextDocument`` of the record's JSON plus a ``loop`` column),
logged row by row so Rerun's chunk batcher packs an area's rows into a few chunks; ξ is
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
from collections.abc import Mapping, Sequence
from typing import Any

import rerun as rr

from recorders.timelines import set_times

__all__ = ["AREAS", "LOOP_COLUMN", "area_records_path", "log_area_window", "area_of_loops"]

#: the root of the per-area entities
AREAS = "areas"
#: the component that names each record's loop (an ``AnyValues`` column)
LOOP_COLUMN = "loop"


def area_records_path(area: str) -> str:
    """The entity of an area's window records (the area's parts as path parts, like ``loops/<loop>``)."""
    return f"{AREAS}/{area}/assessment"


def log_area_window(rec: rr.RecordingStream, area: str, loop: str, window: Mapping[str, Any], index: int, *,
                    plant_time_s: float | None, wall_time_ns: int | None = None) -> None:
    """One window record of ``loop`` as a row of its area's records, on the recording's timelines."""
    set_times(rec, window=index, plant_time_s=plant_time_s, wall_time_ns=wall_time_ns)
    rec.log(area_records_path(area), rr.TextDocument(json.dumps(window, allow_nan=False), media_type="application/json"),
            rr.AnyValues(**{LOOP_COLUMN: loop}))


def area_of_loops(areas: Mapping[str, Sequence[str]]) -> dict[str, str]:
    """``{loop: area}`` of ``{area: loops}``."""
    return {lp: area for area, loops in areas.items() for lp in loops}
