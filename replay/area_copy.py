"""One plant area of a large recording as a recording of its own (``cpa-stream area REC.rrd AREA``).

A recording of more loops than :data:`~recorders.blueprints.MAX_LOOP_TABS` that knows its plant
areas opens on the plant overview (the ranking and the per-area table, no view per loop:
docs/formats.md#large-plants). To look at one area's loops, :func:`write_area` copies that
area's entities (``loops/<loop>/…`` of its loops, and ``events``) out of the recording store, turns the
area's window records (``areas/<area>/assessment``, :mod:`recorders.area_records`) back into each
loop's own entities,
ranks them again (``summary/…`` of the area alone) and gives the copy the area's layout as its
*default* blueprint: the loop tabs worst first, opening on the worst loop's. The copy has its
own application id (``<application id>-area-<area>``), so a blueprint the viewer kept for the whole
plant (the native viewer remembers the last one per application id) never lays it out.

Examples
--------
>>> area_application_id("cpa-stream-watch", "north/a1")
'cpa-stream-watch-area-north-a1'
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

from cpa_stream.errors import ConfigError, DataFileError

from recorders.area_records import AREAS, area_records_path
from recorders.areas import area_markdown
from recorders.blueprints import LAYOUT, log_summary, make_blueprint, rank_loops
from recorders.rerun_sink import RerunSink
from replay.rrd import read_recording, record_rows, windows_of
from replay.viewer_snapshot import RecordingLayout, recording_layout, tab_file_name

__all__ = ["AREA_TABS", "AreaRecording", "write_area", "area_overview", "area_application_id", "plant_areas_of"]


@dataclass(frozen=True)
class AreaRecording:
    """What :func:`write_area` wrote."""

    path: Path
    area: str
    loops: tuple[str, ...]      #: worst first: the order of the copy's loop tabs
    worst: str | None           #: the tab the copy opens on (None: no loop was assessed)
    chunks: int                 #: chunks copied
    seconds: float


def area_application_id(application_id: str, area: str) -> str:
    """The application id of an area's copy: the recording's, ``-area-`` and the area as a file-name stem (Rerun 0.41 wants ids of letters, digits, ``-``)."""
    return f"{application_id}-area-{tab_file_name(area)}"


def plant_areas_of(layout: RecordingLayout, path: str | Path) -> dict[str, tuple[str, ...]]:
    """The recording's ``{area: loops}``; ``DataFileError`` when its writer named none."""
    if not layout.areas:
        raise DataFileError(f"{path}: names no plant areas (a recording of loops written before areas were "
                            "recorded, or of a mismatch or validation run); open it as it is")
    return dict(layout.areas)


def _pick(areas: dict[str, tuple[str, ...]], area: str) -> tuple[str, ...]:
    if area not in areas:
        names = list(areas)
        shown = ", ".join(names[:20]) + (f" … ({len(names)} areas: `cpa-stream area REC.rrd` lists them)"
                                         if len(names) > 20 else "")
        raise ConfigError(f"area: expected one of {shown}; got {area!r}")
    return areas[area]


def _latest(windows) -> tuple[dict[str, dict], int | None, float | None]:
    """The latest window record of each loop, the highest window index and the latest window end."""
    latest: dict[str, tuple[int, dict]] = {}
    last_w, last_t = None, None
    for loop, w, doc in windows:
        if loop not in latest or w >= latest[loop][0]:
            latest[loop] = (w, doc)
        last_w = w if last_w is None else max(last_w, w)
        end = doc.get("end_s")
        if isinstance(end, int | float) and math.isfinite(end):
            last_t = float(end) if last_t is None else max(last_t, float(end))
    return {lp: doc for lp, (_, doc) in latest.items()}, last_w, last_t


#: loop tabs an area's copy has by default: its worst loops (each tab is ~10 views; the ranking lists every loop)
AREA_TABS = 10


def write_area(src: str | Path, area: str, dst: str | Path, *, layout: RecordingLayout | None = None,
               tabs: int = AREA_TABS) -> AreaRecording:
    """Write ``area``'s loops of the recording ``src`` to ``dst`` with the area's layout as its default blueprint:
    the area's summary and tabs for its ``tabs`` worst loops, opening on the worst."""
    import rerun as rr
    from rerun.chunk import RrdReader

    t0 = time.perf_counter()
    layout = recording_layout(src) if layout is None else layout
    loops = _pick(plant_areas_of(layout, src), area)
    reader = RrdReader(str(src))
    # the same (unescaped) loop names the sink logged under, so the filter parses them as the sink's paths were
    keep = [f"+ /loops/{lp}/**" for lp in loops] + ["+ /events", f"+ /{area_records_path(area)}"]
    chunks = reader.stream(store=reader.recordings()[0]).filter(content=keep).to_chunks()
    mine = set(loops)
    records = [r for c in chunks if str(c.entity_path).strip("/").startswith(f"{AREAS}/") for r in record_rows(c)
               if r[0] in mine]
    if records:      # a large plant's records (recorders.area_records): the area's loops get their own entities
        chunks = [c for c in chunks if not str(c.entity_path).strip("/").startswith(f"{AREAS}/")
                  and not str(c.entity_path).strip("/").endswith("/harris/xi")]
    latest, last_w, last_t = _latest(windows_of(chunks) if not records else (r[:3] for r in records))
    latest = {lp: latest.get(lp) for lp in loops}
    ranked = rank_loops(latest, alarm_xi=layout.alarm_xi)
    order = [r.loop for r in ranked]
    worst = next((r.loop for r in ranked if not math.isnan(r.xi)), None)
    signals = {lp: sorted(layout.signals[lp]) for lp in order if lp in layout.signals} if layout.signals else None
    sub = {"loops": order, "alarm_xi": layout.alarm_xi, "signals": signals, "max_loop_tabs": int(tabs)}
    blueprint = make_blueprint(**sub, active_tab=worst if worst in order[:tabs] else None)
    rec = rr.RecordingStream(area_application_id(layout.application_id, area),
                             recording_id=reader.recordings()[0].recording_id)
    rec.set_log_time_enabled(False)
    rec.save(str(dst), default_blueprint=blueprint)
    rec.log(LAYOUT, rr.TextDocument(json.dumps({**sub, "area": area}), media_type="application/json"), static=True)
    rec.send_chunks(chunks)
    _log_loop_entities(rec, records, layout.alarm_xi)
    log_summary(rec, latest, alarm_xi=layout.alarm_xi, window=last_w, plant_time_s=last_t)
    rec.flush()
    rec.disconnect()
    return AreaRecording(Path(dst), area, tuple(order), worst, len(chunks), time.perf_counter() - t0)


def _log_loop_entities(rec, records, alarm_xi: float | None) -> None:
    """A large plant's records of the area as a small plant's sink writes them: each loop's ``loops/<loop>/…``
    (one run of consecutive windows per ``log_windows``); their flags are in the copied ``events`` already."""
    sink = RerunSink(rec, alarm_xi=alarm_xi, log_window_flags=False)
    by_loop: dict[str, dict[int, tuple[dict, int | None]]] = {}
    for loop, w, doc, wall in records:
        by_loop.setdefault(loop, {})[w] = (doc, wall)      # a window stored twice: the later copy, as the viewer
    for loop, rows in by_loop.items():
        idx = sorted(rows)
        runs = [[idx[0]]]
        for w in idx[1:]:
            (runs[-1].append(w) if w == runs[-1][-1] + 1 else runs.append([w]))
        for run in runs:
            walls = [rows[w][1] for w in run]
            sink.log_windows(loop, [rows[w][0] for w in run], first_index=run[0],
                             wall_times_ns=walls if all(x is not None for x in walls) else None)


def area_overview(src: str | Path, *, layout: RecordingLayout | None = None) -> str:
    """The recording's per-area table (Markdown, worst area first), as its overview shows it."""
    layout = recording_layout(src) if layout is None else layout
    areas = plant_areas_of(layout, src)
    loops = read_recording(src)
    latest = {lp: (loops.get(lp) or [None])[-1] for lp in layout.loops}
    return area_markdown(rank_loops(latest, alarm_xi=layout.alarm_xi), areas, alarm_xi=layout.alarm_xi,
                         recording=Path(src).name)

