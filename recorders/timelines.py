"""The timelines of a cpa-stream recording, in one place for every writer.

* ``plant_time`` — a **duration** timeline: seconds of plant time (the window end, a
  sample's time), shown as ``+10m`` rather than as a 1970 date;
* ``wall_time`` — a timestamp timeline of real wall-clock time, written only where the
  source has it (an MCAP message's log time, a historian's stamp), in integer
  nanoseconds since the Unix epoch (``*_ns`` at the I/O edge);
* ``window`` — the window sequence number.

Every row is written with explicit time columns (``send_columns``) or after
:func:`set_times`, so a row never inherits a stale time from an earlier call.

Examples
--------
>>> [c.timeline_name() for c in time_columns(window=[0, 1], plant_time_s=[599.0, 899.0])]
['window', 'plant_time']
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import rerun as rr

__all__ = ["PLANT_TIME", "WALL_TIME", "WINDOW", "time_columns", "set_times"]

PLANT_TIME, WALL_TIME, WINDOW = "plant_time", "wall_time", "window"


def _wall(ns: Sequence[int] | np.ndarray) -> np.ndarray:
    return np.asarray(ns, dtype=np.int64).astype("datetime64[ns]")


def time_columns(*, window: Sequence[int] | None = None, plant_time_s: Sequence[float] | None = None,
                 wall_time_ns: Sequence[int] | None = None) -> list[rr.TimeColumn]:
    """``TimeColumn``s for ``send_columns``: only the timelines given (``None`` leaves one out)."""
    cols = []
    if window is not None:
        cols.append(rr.TimeColumn(WINDOW, sequence=np.asarray(window, dtype=np.int64)))
    if plant_time_s is not None:
        cols.append(rr.TimeColumn(PLANT_TIME, duration=np.asarray(plant_time_s, dtype=float)))
    if wall_time_ns is not None:
        cols.append(rr.TimeColumn(WALL_TIME, timestamp=_wall(wall_time_ns)))
    return cols


def set_times(rec: rr.RecordingStream, *, window: int | None = None, plant_time_s: float | None = None,
              wall_time_ns: int | None = None) -> None:
    """Set the given timelines for the next ``rec.log`` calls (the others are reset, not inherited)."""
    rec.reset_time()
    if window is not None:
        rec.set_time(WINDOW, sequence=int(window))
    if plant_time_s is not None:
        rec.set_time(PLANT_TIME, duration=float(plant_time_s))
    if wall_time_ns is not None:
        rec.set_time(WALL_TIME, timestamp=np.datetime64(int(wall_time_ns), "ns"))
