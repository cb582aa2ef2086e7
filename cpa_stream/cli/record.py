"""cpa-stream record: historian recorder, Zenoh key expression -> MCAP (format: docs/formats.md).

Example::

    cpa-stream record --key 'plant/**' --out plant.mcap --rotate-mb 64 -l tcp/127.0.0.1:7447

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

from cpa_stream.bus.zenoh_session import open_session
from cpa_stream.cli.options import add_zenoh_args, zenoh_config_from_args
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
    add_zenoh_args(p)
    return p


def run(args: argparse.Namespace) -> int:
    from recorders.historian import record  # adapter import only when the command runs

    if args.max_messages is not None and args.max_messages < 1:
        raise InvalidParameterError(f"--max-messages: expected a positive count, got {args.max_messages}")
    if args.chunk_kb < 1:
        raise InvalidParameterError(f"--chunk-kb: expected a positive size, got {args.chunk_kb}")
    stop = threading.Event()
    previous = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        with open_session(zenoh_config_from_args(args)) as session:
            result = record(
                session, args.key, args.out,
                rotate_bytes=None if args.rotate_mb is None else args.rotate_mb * 1e6,
                rotate_s=args.rotate_s, stop_event=stop, max_messages=args.max_messages,
                duration_s=args.duration, chunk_size=args.chunk_kb * 1024,
                on_ready=lambda: print(f"{READY_LINE} {args.key} -> {args.out}", file=sys.stderr, flush=True),
            )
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
