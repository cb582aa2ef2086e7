"""cpa-stream watch: attach to a live Zenoh bus and assess the loops as their samples arrive.

Examples::

    cpa-stream watch --config loops.toml -e tcp/127.0.0.1:7447 --save plant.rrd
    cpa-stream watch --key 'plant/**' --ts 1 --delay 4 --discover 10 --json -

With ``--config`` the configured topics are subscribed (plus ``--key``, if given,
so that foreign topics under it are counted as unknown). Without it ``--key`` is
subscribed, the topics seen in the first ``--discover`` seconds define the loops
(:func:`cpa_stream.config.config_from_prefix`, with ``--ts`` / ``--delay``), and
the samples received meanwhile are fed once the loops are known (none is lost).

Each window result is logged to the recording (``--save``, default ``watch.rrd``,
or ``--rerun-connect`` / ``--serve``) and published on ``cpa/<loop>/<index>``
with a ``get``-able queryable on ``cpa/**`` (``--no-results`` to switch off).
SIGINT / SIGTERM (or ``--duration``) stop it: pending rows are assessed, the
recording is closed validly, and the summary table plus the counts (gaps, bad
samples, late, duplicates, unknown topics, malformed messages, skipped windows)
go to stdout, with ``--json`` (``-`` for stdout) the same as JSON. Once
subscribed it prints ``cpa-stream watch: watching <keys>`` on stderr.
"""
from __future__ import annotations

import argparse
import signal
import sys
import threading
import time

from ..adapters.zenoh_session import add_zenoh_args, config_from_args, open_session
from ..errors import ConfigError, InvalidParameterError
from .common import add_json_arg

__all__ = ["add_parser", "run", "READY_LINE"]

READY_LINE = "cpa-stream watch: watching"


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("watch", help="attach to a live Zenoh bus and assess the loops",
                              description=__doc__.splitlines()[0], conflict_handler="resolve")
    add_zenoh_args(p)
    from ..adapters.stream_runner import add_loop_config_arg
    from recorders.rerun_sink import add_rerun_args

    add_loop_config_arg(p)
    p.add_argument("-k", "--key", default=None, help="key expression to subscribe (required without --config)")
    p.add_argument("--ts", type=float, default=None, metavar="S", help="sample time of discovered loops (no --config)")
    p.add_argument("--delay", type=int, default=None, metavar="B", help="Harris horizon b of discovered loops")
    p.add_argument("--discover", type=float, default=5.0, metavar="S", help="seconds to collect topics (default 5)")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S seconds")
    p.add_argument("--no-results", action="store_true", help="do not publish results on cpa/**")
    p.add_argument("--results-prefix", default="cpa", help="first key level of the results (default cpa)")
    p.add_argument("--signals", action="store_true", help="also log the raw signals to the recording at the end")
    add_rerun_args(p, zenoh_connect=True)
    add_json_arg(p)
    return p


def _check(args) -> None:
    if args.loops_config is None and args.key is None:
        raise InvalidParameterError("--config / --key: give a loop configuration or a key expression to watch")
    if args.loops_config is None and (args.ts is None or args.delay is None):
        raise InvalidParameterError("--ts / --delay: without --config, the sample time and the Harris horizon b "
                                    "of the discovered loops are needed")
    if args.duration is not None and not args.duration > 0:
        raise InvalidParameterError(f"--duration: expected seconds > 0, got {args.duration}")
    if not args.discover > 0:
        raise InvalidParameterError(f"--discover: expected seconds > 0, got {args.discover}")


def _discover(session, args, stop: threading.Event):
    """Subscribe ``--key``, buffer for ``--discover`` s, build the loops; returns (config, source, backlog)."""
    from ..adapters.zenoh_source import ZenohSource
    from ..config import config_from_prefix

    backlog: list[tuple[str, bytes, int]] = []
    source = ZenohSource(session, lambda *m: backlog.append(m), [args.key]).start()
    print(f"{READY_LINE} {args.key} (discovering loops for {args.discover:g} s)", file=sys.stderr, flush=True)
    stop.wait(args.discover)
    prefix = args.key.split("/")[0] if "*" not in args.key.split("/")[0] else "plant"
    topics = set(source.stats.per_topic)
    try:
        config, ignored = config_from_prefix(topics, ts_s=args.ts, delay_samples=args.delay, prefix=prefix)
    except ConfigError:
        source.stop()
        raise
    if ignored:
        print(f"cpa-stream watch: {len(ignored)} topic(s) not part of a loop (fed, counted as unknown): "
              + ", ".join(ignored[:10]), file=sys.stderr)
    return config, source, backlog


def run(args: argparse.Namespace) -> int:
    from ..adapters.results_bus import ResultsBus
    from ..adapters.stream_runner import StreamRunner, open_sink, print_report
    from ..adapters.zenoh_source import ZenohSource, keys_for_config
    from ..config import load_config

    _check(args)
    config = load_config(args.loops_config) if args.loops_config else None
    stop = threading.Event()
    previous = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    start = time.monotonic()
    try:
        with open_session(config_from_args(args)) as session:
            source, backlog = None, []
            if config is None:
                config, source, backlog = _discover(session, args, stop)
            bus = None if args.no_results else ResultsBus(session, args.results_prefix)
            runner = StreamRunner(config, sink=open_sink(args, "cpa-stream-watch", config, default_save="watch.rrd"),
                                  bus=bus, tap_signals=args.signals)
            if source is None:
                keys = keys_for_config(config) + ([args.key] if args.key else [])
                source = ZenohSource(session, runner.feed, keys).start()
                print(f"{READY_LINE} {' '.join(keys)}", file=sys.stderr, flush=True)
            else:
                source.switch(runner.feed, backlog)
                backlog.clear()
            _wait(stop, source, runner, args.duration, start)
            stats = source.stop()
            res = runner.close(extra={"source": stats.to_dict(), "elapsed_s": time.monotonic() - start})
            if bus is not None:
                res.extra["results_bus"] = {"published": bus.published, "queries": bus.queries}
                bus.close()
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
    print_report(res, args)
    return 0


def _wait(stop: threading.Event, source, runner, duration: float | None, start: float) -> None:
    """Until stopped (signal or ``--duration``); a status line on stderr every 10 s."""
    last = start
    while not stop.is_set():
        now = time.monotonic()
        left = None if duration is None else start + duration - now
        if left is not None and left <= 0:
            return
        stop.wait(min(0.2, left) if left is not None else 0.2)
        if time.monotonic() - last >= 10:
            last = time.monotonic()
            n = sum(len(v) for v in runner.windows.values())
            print(f"cpa-stream watch: {source.stats.messages} messages, {n} windows", file=sys.stderr, flush=True)


if __name__ == "__main__":  # pragma: no cover
    from .main import main

    sys.exit(main(["watch", *sys.argv[1:]]))
