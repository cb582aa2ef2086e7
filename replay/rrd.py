"""Read cpa-stream recordings back through Rerun's own reader (``rerun.chunk.RrdReader``).

The window records are the JSON documents the sink writes at
``loops/<loop>/assessment`` (docs/formats.md#rerun-recording), or, in a large plant's recording, at
``areas/<area>/assessment`` with a ``loop`` column (docs/formats.md#large-plants), ordered by the ``window`` timeline;
the plotted scalars (``harris/xi`` …) are read too so a caller can check that
what the viewer draws agrees with the records.
"""
from __future__ import annotations

import json
import math
from collections import defaultdict
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cpa_stream.errors import DataFileError

from recorders.area_records import AREAS, LOOP_COLUMN
from recorders.timelines import WALL_TIME

__all__ = ["read_recording", "read_scalars", "merge_recordings", "union_recordings", "MergeResult", "windows_of",
           "record_rows", "active_tabs"]


def _chunks(path: str):
    from rerun.chunk import RrdReader

    if not Path(path).is_file():
        raise FileNotFoundError(f"no such recording: {path}")
    try:
        return RrdReader(path).stream().to_chunks()
    except Exception as exc:  # rerun raises its own (non-exported) error types
        raise DataFileError(f"{path}: not a readable .rrd recording ({exc})") from None


def active_tabs(path: str | Path) -> list[str | None]:
    """Display names of the tabs the recording's blueprints make active, in the order sent: the last
    is the tab the viewer opens on (``None`` for a tab without a name)."""
    from rerun.chunk import RrdReader

    reader = RrdReader(str(path))
    names, active = {}, []
    for store in reader.blueprints():
        for chunk in reader.stream(store=store).to_chunks():
            batch, entity = chunk.to_record_batch(), str(chunk.entity_path).strip("/")
            if "ContainerBlueprint:display_name" in batch.schema.names:
                names[entity] = batch.column("ContainerBlueprint:display_name").to_pylist()[0]
            if "ContainerBlueprint:active_tab" in batch.schema.names:
                active += batch.column("ContainerBlueprint:active_tab").to_pylist()[0]
    return [(names.get(a.strip("/")) or [None])[0] for a in active]


def _column(batch, suffix: str):
    for name in batch.schema.names:
        if name.endswith(suffix):
            return batch.column(name).to_pylist()
    return None


def _iter_windows(path: str | Path) -> Iterator[tuple[str, int, dict]]:
    """Every stored window record as ``(loop, window index, record)``, in file order (the index is the ``window``
    timeline's); a window stored twice comes twice, for :func:`union_recordings` to judge."""
    return windows_of(_chunks(str(path)))


def _first(value):
    return value[0] if isinstance(value, list) else value


def record_rows(chunk) -> Iterator[tuple[str, int, dict, int | None]]:
    """``(loop, window index, record, wall_time_ns or None)`` of one chunk of window records: a loop's own
    ``loops/<loop>/assessment`` or a large plant's ``areas/<area>/assessment`` (its ``loop`` column names the
    loop, :mod:`recorders.area_records`); nothing for any other chunk."""
    parts = str(chunk.entity_path).strip("/").split("/")
    own = len(parts) == 3 and parts[0] == "loops" and parts[2] == "assessment"
    if not own and not (len(parts) >= 3 and parts[0] == AREAS and parts[-1] == "assessment"):
        return
    batch = chunk.to_record_batch()
    texts, windows = _column(batch, "TextDocument:text"), _column(batch, "window")
    loops = [parts[1]] * batch.num_rows if own else _named(batch, LOOP_COLUMN)
    if texts is None or windows is None or loops is None:
        return
    walls = (batch.column(WALL_TIME).cast("int64").to_pylist() if WALL_TIME in batch.schema.names
             else [None] * batch.num_rows)
    for loop, win, text, wall in zip(loops, windows, texts, walls):
        if win is not None and text is not None:
            yield str(_first(loop)), int(win), json.loads(_first(text)), wall


def _named(batch, name: str):
    """The column called exactly ``name`` (a timeline, an ``AnyValues`` component), or None."""
    return batch.column(name).to_pylist() if name in batch.schema.names else None


def windows_of(chunks: Iterable) -> Iterator[tuple[str, int, dict]]:
    """The window records among ``chunks`` (Rerun ``Chunk`` objects), as :func:`_iter_windows` yields them."""
    for chunk in chunks:
        for loop, win, doc, _ in record_rows(chunk):
            yield loop, win, doc


def read_recording(path: str | Path) -> dict[str, list[dict]]:
    """``{loop: [window record, …]}`` ordered by window index.

    Examples
    --------
    >>> read_recording("missing.rrd")  # doctest: +IGNORE_EXCEPTION_DETAIL
    Traceback (most recent call last):
    FileNotFoundError: no such recording: missing.rrd
    """
    return union_recordings([path]).loops   # a window stored twice in one file: the same rule as across files


def read_scalars(path: str | Path, entity: str) -> tuple[np.ndarray, np.ndarray]:
    """``(window index, value)`` of one scalar entity (e.g. ``loops/L1/harris/xi``)."""
    idx, vals = [], []
    for chunk in _chunks(str(path)):
        if str(chunk.entity_path).strip("/") != entity.strip("/"):
            continue
        batch = chunk.to_record_batch()
        windows, scalars = _column(batch, "window"), _column(batch, "Scalars:scalars")
        if windows is None or scalars is None:
            continue
        for w, s in zip(windows, scalars):
            if w is not None and s:
                idx.append(int(w))
                vals.append(float(s[0]))
    order = np.argsort(idx, kind="stable")
    return np.asarray(idx)[order], np.asarray(vals)[order]


#: Numbers of two copies of one window agree to this relative tolerance: a window recomputed after a restart has
#: the bootstrap part bit for bit, the incremental AR point estimate to rounding (its running sums restart).
SAME_REL_TOL = 1e-9


@dataclass(frozen=True)
class MergeResult:
    """Windows of several recordings united by (loop, window index).

    Attributes
    ----------
    loops : dict
        ``{loop: [window record, …]}`` sorted by loop, each list by window index.
    files : tuple of str
        The recordings, in the order read.
    duplicates : int
        Window copies dropped because an earlier file holds the same window (same index, same content).
    superseded : int
        Window copies dropped because another file holds the window better assessed: an incomplete placeholder
        (``complete: false``) or an unassessed window lost to an assessed one; between two unassessed copies
        that differ, the first file's is kept and the other counted here.
    """

    loops: dict[str, list[dict]]
    files: tuple[str, ...]
    duplicates: int = 0
    superseded: int = 0


def _rank(rec: dict[str, Any]) -> int:
    """2 assessed, 1 complete but not assessed (the assessment failed), 0 incomplete placeholder."""
    if rec.get("complete", True) is False:
        return 0
    return 2 if rec.get("harris") is not None else 1


def _same(a: Any, b: Any) -> bool:
    """JSON values equal, floats to :data:`SAME_REL_TOL` (or 1e-12 absolute near zero), the rest exactly."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, float) or isinstance(b, float):
        num = (int, float)
        if isinstance(a, bool) or isinstance(b, bool) or not (isinstance(a, num) and isinstance(b, num)):
            return False
        return math.isclose(a, b, rel_tol=SAME_REL_TOL, abs_tol=1e-12)
    return type(a) is type(b) and a == b


def union_recordings(paths: Iterable[str | Path]) -> MergeResult:
    """Unite several recordings (one per worker, or one per run of a restarted worker) by loop and window.

    A window held by one file is taken as is. A window held by several: identical copies are kept once; an
    assessed copy beats an incomplete placeholder (a restarted worker's recording can hold windows up to its
    resume point as ``complete: false`` placeholders); two *different* assessments of the same (loop, window)
    mean overlapping shards with different configurations and raise :class:`DataFileError`.

    Examples
    --------
    >>> union_recordings([])
    MergeResult(loops={}, files=(), duplicates=0, superseded=0)
    """
    kept: dict[str, dict[int, tuple[dict, str]]] = defaultdict(dict)
    files, duplicates, superseded = [], 0, 0
    for p in paths:
        files.append(str(p))
        for loop, w, rec in _iter_windows(p):
            have = kept[loop]
            if w not in have:
                have[w] = (rec, str(p))
                continue
            old, where = have[w]
            if _same(old, rec):
                duplicates += 1
            elif _rank(old) == _rank(rec) == 2:
                raise DataFileError(
                    f"loop {loop!r} window {w}: two different assessments, in {where} and {p}; expected one "
                    "assessment per (loop, window) or identical copies (overlapping shards with different "
                    "configurations?)")
            else:
                superseded += 1
                if _rank(rec) > _rank(old):
                    have[w] = (rec, str(p))
    loops = {loop: [have[w][0] for w in sorted(have)] for loop, have in sorted(kept.items())}
    return MergeResult(loops=loops, files=tuple(files), duplicates=duplicates, superseded=superseded)


def merge_recordings(paths: Iterable[str | Path]) -> dict[str, list[dict]]:
    """``{loop: [window record, …]}`` of several recordings united by window (see :func:`union_recordings`)."""
    return union_recordings(paths).loops
