"""Read cpa-stream recordings back through Rerun's own reader (``rerun.chunk.RrdReader``).

The window records are the JSON documents the sink writes at
``loops/<loop>/assessment`` (DESIGN §4/§5), ordered by the ``window`` timeline;
the plotted scalars (``harris/xi`` …) are read too so a caller can check that
what the viewer draws agrees with the records.
"""
from __future__ import annotations

import json
from collections import defaultdict
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from ..errors import DataFileError

__all__ = ["read_recording", "read_scalars", "merge_recordings"]


def _chunks(path: str):
    from rerun.chunk import RrdReader

    if not Path(path).is_file():
        raise FileNotFoundError(f"no such recording: {path}")
    try:
        return RrdReader(path).stream().to_chunks()
    except Exception as exc:  # rerun raises its own (non-exported) error types
        raise DataFileError(f"{path}: not a readable .rrd recording ({exc})") from None


def _column(batch, suffix: str):
    for name in batch.schema.names:
        if name.endswith(suffix):
            return batch.column(name).to_pylist()
    return None


def read_recording(path: str | Path) -> dict[str, list[dict]]:
    """``{loop: [window record, …]}`` ordered by window index.

    Examples
    --------
    >>> read_recording("missing.rrd")  # doctest: +IGNORE_EXCEPTION_DETAIL
    Traceback (most recent call last):
    FileNotFoundError: no such recording: missing.rrd
    """
    found: dict[str, dict[int, dict]] = defaultdict(dict)
    for chunk in _chunks(str(path)):
        ent = str(chunk.entity_path).strip("/")
        parts = ent.split("/")
        if len(parts) != 3 or parts[0] != "loops" or parts[2] != "assessment":
            continue
        batch = chunk.to_record_batch()
        texts, windows = _column(batch, "TextDocument:text"), _column(batch, "window")
        if texts is None or windows is None:
            continue
        for win, text in zip(windows, texts):
            doc = text[0] if isinstance(text, list) else text
            found[parts[1]][int(win)] = json.loads(doc)
    return {loop: [recs[k] for k in sorted(recs)] for loop, recs in sorted(found.items())}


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


def merge_recordings(paths: Iterable[str | Path]) -> dict[str, list[dict]]:
    """Merge several recordings (e.g. one per worker) by loop; a loop in two files is an error."""
    merged: dict[str, list[dict]] = {}
    owner: dict[str, str] = {}
    for p in paths:
        for loop, wins in read_recording(p).items():
            if loop in merged:
                raise DataFileError(f"loop {loop!r} appears in both {owner[loop]} and {p}")
            merged[loop], owner[loop] = wins, str(p)
    return dict(sorted(merged.items()))
