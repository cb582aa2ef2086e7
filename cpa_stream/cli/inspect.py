"""``cpa-stream inspect FILE.rrd [FILE.rrd …]``: read recordings back and print indices with intervals.

Several files (one per worker, or the recordings of a worker before and after a restart) are united by loop and
window index (:func:`~replay.rrd.union_recordings`): a window held twice is shown once, an
assessed copy replaces an incomplete placeholder, and two different assessments of one window are an error
(exit 2). How many copies were dropped is said on stderr.

``--compare`` keeps the files apart instead, for before/after studies of the same
loops (two runs, two configurations, a retune): one row per loop and window,
ξ with its interval and the verdict from each file side by side, and the change in ξ.

Examples::

    cpa-stream inspect before.rrd after.rrd --compare
"""
from __future__ import annotations

import argparse
import sys

from cpa_stream.cli.common import add_json_arg, format_windows, write_json


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("inspect", help="read .rrd recordings back and print windows × indices with intervals")
    p.add_argument("files", nargs="+", metavar="FILE.rrd",
                   help="one or more recordings (united by loop and window)")
    p.add_argument("--loop", action="append", default=None, help="only these loops (repeatable)")
    p.add_argument("--compare", action="store_true",
                   help="keep the files apart: each file's ξ, interval and verdict side by side per loop and window")
    add_json_arg(p)
    return p


def compare_table(runs: dict[str, dict[str, list[dict]]], loops: list[str]) -> tuple[str, list[dict]]:
    """Side-by-side rows of several recordings of the same loops: (text table, JSON rows)."""
    from cpa_stream.assess.verdict import band, verdict

    names = list(runs)
    head = ["loop", "window"] + [f"{n}: ξ [interval] verdict" for n in names] + ([f"Δξ ({names[-1]} − {names[0]})"]
                                                                              if len(names) > 1 else [])
    rows, out = [], []
    for loop in loops:
        by_file = {n: {w.get("window", k): w for k, w in enumerate(runs[n].get(loop, []))} for n in names}
        for window in sorted(set().union(*(set(v) for v in by_file.values()))):
            cells, doc = [loop, str(window)], {"loop": loop, "window": window, "files": {}}
            xis = []
            for n in names:
                w = by_file[n].get(window)
                h = (w or {}).get("harris") or {}
                lo, hi = band(h)
                xi = h.get("xi")
                xis.append(xi)
                doc["files"][n] = None if w is None else {"xi": xi, "ci": [lo, hi], "method": h.get("method"),
                                                          "verdict": verdict(w)}
                cells.append("—" if w is None else
                             f"{'—' if xi is None else format(xi, '.3f')} "
                             f"[{'—' if lo is None else format(lo, '.3f')}, {'—' if hi is None else format(hi, '.3f')}] "
                             f"{verdict(w)}")
            if len(names) > 1:
                d = None if None in (xis[0], xis[-1]) else xis[-1] - xis[0]
                doc["delta_xi"] = d
                cells.append("—" if d is None else f"{d:+.3f}")
            rows.append(cells)
            out.append(doc)
    widths = [max(len(r[i]) for r in [head, *rows]) for i in range(len(head))]
    text = "\n".join("  ".join(c.ljust(wd) for c, wd in zip(r, widths)).rstrip() for r in [head, *rows])
    return text, out


def _compare(args: argparse.Namespace) -> int:
    from pathlib import Path

    from cpa_stream.errors import DataFileError
    from replay.rrd import read_recording

    if len(args.files) < 2:
        raise DataFileError("--compare: give two or more recordings (e.g. before.rrd after.rrd)")
    runs = {Path(f).name if Path(f).name not in {Path(g).name for g in args.files if g != f} else f: read_recording(f)
            for f in args.files}
    loops = sorted(set().union(*(set(r) for r in runs.values())))
    if args.loop:
        loops = [lp for lp in loops if lp in args.loop]
    if not loops:
        raise DataFileError(f"--compare: no loop in common with --loop {args.loop}")
    text, rows = compare_table(runs, loops)
    if args.json != "-":
        print(text)
    write_json({"compare": list(runs), "rows": rows}, args.json)
    return 0


def run(args: argparse.Namespace) -> int:
    from replay.rrd import union_recordings

    if args.compare:
        return _compare(args)
    merged = union_recordings(args.files)
    loops = merged.loops
    if merged.duplicates or merged.superseded:
        print(f"cpa-stream inspect: {len(merged.files)} recordings united by window: {merged.duplicates} "
              f"identical window copies shown once, {merged.superseded} unassessed copies dropped for another "
              "file's better-assessed one", file=sys.stderr)
    if args.loop:
        missing = sorted(set(args.loop) - set(loops))
        if missing:
            from cpa_stream.errors import DataFileError

            raise DataFileError(f"loop(s) {', '.join(missing)} not in the recording(s); present: {', '.join(loops)}")
        loops = {k: v for k, v in loops.items() if k in args.loop}
    if args.json != "-":
        for loop, windows in loops.items():
            print(format_windows(loop, windows))
            print()
    payload = [{"loop": loop, "windows": windows} for loop, windows in loops.items()]
    write_json({"loops": payload}, args.json)
    return 0
