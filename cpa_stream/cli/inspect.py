"""``cpa-stream inspect FILE.rrd [FILE.rrd …]``: read recordings back and print indices with intervals.

Several files (one per worker, or the recordings of a worker before and after a restart) are united by loop and
window index (:func:`~replay.rrd.union_recordings`): a window held twice is shown once, an
assessed copy replaces an incomplete placeholder, and two different assessments of one window are an error
(exit 2). How many copies were dropped is said on stderr.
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
    add_json_arg(p)
    return p


def run(args: argparse.Namespace) -> int:
    from replay.rrd import union_recordings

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
