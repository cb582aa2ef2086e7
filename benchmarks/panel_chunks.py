"""The chunked, resumable cell loop the panel Monte Carlo scripts share (``grid_study.py``, ``fdb_study.py``).

A cell is ``loop:N``; its ``mc`` windows are the panel's (:func:`cpa_stream.validation.panel.panel_windows`,
seeded by the run seed, the loop and N) and are computed ``chunk`` at a time. A chunk whose JSON file
exists is skipped, so a killed run resumes where it stopped; a chunk's file appears whole or not at all.
"""
from __future__ import annotations

import json
import zlib
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np

from cpa_stream.validation.panel import get_loop, panel_windows


def loop_key(loop: str) -> int:
    """The loop's part of every seed of a study (its name's CRC-32)."""
    return zlib.crc32(loop.encode("utf-8"))


def pending_chunks(chunk_dir: str | Path, cells: str, mc: int, seed: int, chunk: int,
                   name: Callable[[str, int, int, int], str]) -> Iterator[tuple[str, int, np.ndarray, int, int, Path]]:
    """``(loop, n, windows, lo, hi, path)`` of each chunk not yet written; ``name(loop, n, lo, hi)`` is its file name."""
    root = Path(chunk_dir)
    root.mkdir(parents=True, exist_ok=True)
    for cell in cells.split(","):
        loop, n = cell.split(":")
        n = int(n)
        y = panel_windows(get_loop(loop), n, mc, np.random.SeedSequence([seed, loop_key(loop), n, 0]))
        for lo in range(0, mc, chunk):
            hi = min(mc, lo + chunk)
            path = root / name(loop, n, lo, hi)
            if not path.exists():
                yield loop, n, y, lo, hi, path


def write_chunk(path: Path, records: list[dict]) -> None:
    """The chunk's window records, written whole (a temporary file renamed) and said."""
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(records), encoding="utf-8")
    tmp.replace(path)
    print(f"{path.name} done", flush=True)
