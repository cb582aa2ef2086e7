"""cpa-stream info: what a log or a data file holds (topics, counts, time range, sample time), as ``mcap info`` does.

Examples::

    cpa-stream info plant.mcap
    cpa-stream info export.csv --json -
"""
from __future__ import annotations

import argparse
import sys

from cpa_stream.cli.common import add_json_arg, write_json
from cpa_stream.cli.contract import finish
from cpa_stream.cli.options import add_time_zone_arg

__all__ = ["add_parser", "run", "format_inventory"]


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("info", help="topics/columns, counts, time range and sample time of a log or file",
                              description=__doc__.splitlines()[0])
    p.add_argument("file", metavar="LOG.mcap|FILE", help="MCAP log, or a CSV / whitespace / Parquet file")
    add_time_zone_arg(p)
    add_json_arg(p)
    return p


def _num(x, spec: str) -> str:
    return "—" if x is None else format(x, spec)


def format_inventory(inv) -> str:
    """A table: one row per topic or column."""
    head = ["topic" if inv.format == "mcap" else "column", "messages", "samples", "first t [s]", "last t [s]",
            "sample time [s]"]
    rows = [[s.name, str(s.messages), str(s.samples), _num(s.t_first, ".6g"), _num(s.t_last, ".6g"),
             _num(s.ts_s, ".6g")] for s in inv.signals]
    widths = [max(len(r[i]) for r in [head, *rows]) for i in range(len(head))]
    line = lambda r: "  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(r, widths)))  # noqa: E731
    out = [f"{inv.path}: {inv.format}, {len(inv.signals)} {head[0]}(s)", line(head), *map(line, rows)]
    return "\n".join(out + [f"damaged: {d}" for d in inv.damage])


def run(args: argparse.Namespace) -> int:
    from replay.inventory import inventory

    inv = inventory(args.file, time_zone=args.time_zone)
    if not inv.signals:
        print(f"cpa-stream info: error: {args.file}: no readable topic or column", file=sys.stderr)
        return 2
    print(format_inventory(inv), file=sys.stderr if args.json == "-" else sys.stdout)
    write_json(inv.to_dict(), args.json)
    return finish("info", list(inv.damage))
