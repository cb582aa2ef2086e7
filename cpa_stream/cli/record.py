"""cpa-stream record: historian recorder, Zenoh key expression -> MCAP (format: docs/formats.md).

Example::

    cpa-stream record --key 'plant/**' --out plant.mcap --rotate-mb 64

With no endpoint it listens on ``tcp/127.0.0.1:7447``, where ``simulate --publish``
and ``replay --publish`` connect by default (if the port is taken, it joins the
session there). It warns when no message arrived after ``--match-grace`` seconds.

SIGINT / SIGTERM stop it cleanly: queued samples are written and the file is
finished with its index. On exit it prints the counts to stderr and, with
``--json PATH`` (``-`` for stdout), as JSON (``RecordResult.to_json``).
Once subscribed it prints ``cpa-stream record: recording <key> -> <out>`` on
stderr (scripts and tests can wait for that line).
"""
from __future__ import annotations

import argparse
import json
import signal
import sys
import threading

from cpa_stream.cli.options import add_grace_arg
from cpa_stream.cli.options import add_zenoh_args, open_from_args
from cpa_stream.errors import InvalidParameterError

__all__ = ["add_parser", "run", "READY_LINE"]

READY_LINE = "cpa-stream record: recording"


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("record", help="historian recorder: Zenoh key expression -> MCAP",
                              description=__doc__.splitlines()[0])
    p.add_argument("-k", "--key", default="plant/**", help="Zenoh key expression to record (default: plant/**)")
    p.add_argument("-o", "--out", required=True, help="output MCAP file (LOG-0001.mcap, ... when rotating)")
    p.add_argument("--rotate-mb", type=float, default=None, metavar="N", help="start a new file past N MB")
    p.add_argument("--rotate-s", type=float, default=None, metavar="S", help="start a new file every S seconds")
    p.add_argument("--max-messages", type=int, default=None, metavar="N", help="stop after N messages")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S seconds")
    p.add_argument("--chunk-kb", type=int, default=1024, metavar="KB", help="MCAP chunk size (default 1024 kB)")
    p.add_argument("--json", default=None, metavar="PATH", help="write the counts as JSON ('-' for stdout)")
    p.add_argument("--quiet", action="store_true", help="no live progress line (count and rate every 2 s)")
    add_zenoh_args(p, "station")
    add_grace_arg(p)
    return p


def _progress_line():
    """A live ``N messages, R msg/s, B bytes`` line on stderr (rewritten in place on a terminal)."""
    state = {"n": 0, "t": 0.0}

    def show(messages: int, payload_bytes: int, elapsed_s: float) -> None:
        rate = (messages - state["n"]) / max(elapsed_s - state["t"], 1e-9)
        state.update(n=messages, t=elapsed_s)
        line = (f"cpa-stream record: {messages} messages ({rate:.0f} msg/s now), {payload_bytes / 1e6:.2f} MB, "
                f"{elapsed_s:.0f} s")
        if sys.stderr.isatty():
            sys.stderr.write("\r" + line)
        else:
            sys.stderr.write(line + "\n")
        sys.stderr.flush()

    return show


def run(args: argparse.Namespace) -> int:
    from recorders.historian import record  # adapter import only when the command runs

    if args.max_messages is not None and args.max_messages < 1:
        raise InvalidParameterError(f"--max-messages: expected a positive count, got {args.max_messages}")
    if args.chunk_kb < 1:
        raise InvalidParameterError(f"--chunk-kb: expected a positive size, got {args.chunk_kb}")
    stop = threading.Event()
    previous = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        with open_from_args(args, "station") as session:
            result = record(
                session, args.key, args.out,
                rotate_bytes=None if args.rotate_mb is None else args.rotate_mb * 1e6,
                rotate_s=args.rotate_s, stop_event=stop, max_messages=args.max_messages,
                duration_s=args.duration, chunk_size=args.chunk_kb * 1024, match_grace_s=args.match_grace,
                on_ready=lambda: print(f"{READY_LINE} {args.key} -> {args.out}", file=sys.stderr, flush=True),
                on_progress=None if args.quiet else _progress_line(),
            )
        if not args.quiet and sys.stderr.isatty():
            sys.stderr.write("\n")
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
    print(f"cpa-stream record: {result.messages} messages, {result.payload_bytes} payload bytes, "
          f"{result.malformed} malformed, {result.deletes} deletes ignored, {len(result.files)} file(s): {', '.join(result.files)}",
          file=sys.stderr)
    for reason in result.reasons:
        print(f"cpa-stream record: malformed: {reason}", file=sys.stderr)
    if args.json:
        text = json.dumps(result.to_json(), indent=1)
        if args.json == "-":
            print(text)
        else:
            with open(args.json, "w") as f:
                f.write(text + "\n")
    return 0
