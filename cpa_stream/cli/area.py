"""cpa-stream area: one plant area of a large recording as a small recording that opens on its worst loop.

Examples::

    cpa-stream area plant.rrd                        # the areas, worst loop first
    cpa-stream area plant.rrd north/unit1            # -> plant-north-unit1.rrd; open it with: rerun plant-north-unit1.rrd
    cpa-stream area plant.rrd north/unit1 --out n1.rrd --tabs 25

A recording of more than 50 loops opens on the plant overview (the ranking and a table
per area, no view per loop: docs/formats.md#large-plants). This writes the named area's
loops (their data and window records, the event log) to a recording of their own whose
layout is the area's summary and a tab for each of its --tabs worst loops, opening on
the worst one. Areas are the <area...> levels of the loops' y topics.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cpa_stream.cli.contract import EXIT_OK, check_output_path
from cpa_stream.errors import InvalidParameterError

__all__ = ["add_parser", "run"]


def add_parser(subparsers) -> argparse.ArgumentParser:
    from replay.area_copy import AREA_TABS

    p = subparsers.add_parser("area", help="one plant area of a large recording as a recording of its own",
                              description=__doc__.splitlines()[0],
                              epilog="\n".join(__doc__.splitlines()[2:7]).strip(),
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("recording", metavar="REC.rrd", help="a recording written by demo, watch, replay or assess")
    p.add_argument("area", nargs="?", default=None, metavar="AREA",
                   help="the area to write (without it: list the areas, worst loop first)")
    p.add_argument("--out", default=None, metavar="PATH.rrd",
                   help="where the area's recording goes (default <recording stem>-<area>.rrd here)")
    p.add_argument("--tabs", type=int, default=AREA_TABS, metavar="N",
                   help=f"loop tabs: the area's N worst loops (default {AREA_TABS}; the ranking lists all)")
    return p


def run(args: argparse.Namespace) -> int:
    from replay.area_copy import area_overview, plant_areas_of, write_area
    from replay.viewer_snapshot import recording_layout, tab_file_name

    if not 1 <= args.tabs <= 200:
        raise InvalidParameterError(f"--tabs: expected 1..200 loop tabs, got {args.tabs}")
    rec = Path(args.recording)
    layout = recording_layout(rec)
    if args.area is None:
        if args.out:
            raise InvalidParameterError("--out: name the AREA to write")
        print(area_overview(rec, layout=layout))
        return EXIT_OK
    plant_areas_of(layout, rec)
    out = args.out or f"{rec.stem}-{tab_file_name(args.area)}.rrd"
    check_output_path(out, "--out")
    if Path(out).resolve() == rec.resolve():
        raise InvalidParameterError(f"--out: {out!r} is the recording itself; expected another file")
    res = write_area(rec, args.area, out, layout=layout, tabs=args.tabs)
    print(f"cpa-stream area: {args.area}: {len(res.loops)} loops -> {res.path} in {res.seconds:.1f} s, opens on "
          f"{res.worst or 'the area summary'} (open it with: rerun {res.path})", file=sys.stderr)
    return EXIT_OK


if __name__ == "__main__":  # pragma: no cover
    from cpa_stream.cli.main import main

    sys.exit(main(["area", *sys.argv[1:]]))
