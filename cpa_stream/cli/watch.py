"""cpa-stream watch: attach to a live Zenoh bus and assess the loops as their samples arrive.

Examples::

    cpa-stream watch --config loops.toml --save plant.rrd
    cpa-stream watch --key 'plant/**' --ts 1 --delay 4 --discover 10 --json -

With ``--config`` the configured topics are subscribed (plus ``--key``, if given,
so that foreign topics under it are counted as unknown). Without it ``--key`` is
subscribed, the topics seen in the first ``--discover`` seconds define the loops
(:func:`cpa_stream.config.config_from_prefix`, with ``--ts`` / ``--delay``), and
the samples received meanwhile are fed once the loops are known (none is lost).

Each window result is logged to the recording (``--save``, default ``watch.rrd``,
or ``--rerun-connect`` / ``--serve``) and published on ``cpa/<loop>/<index>``
with a ``get``-able queryable on ``cpa/**`` (``--no-results`` to switch off).
Windows sit on the grid ``t0_s + k·ts_s``; without ``t0_s`` in the configuration
the first sample received anchors it, so to get the same windows as a replay of
a log that started earlier, set ``t0_s``. Use ``backlog = "keep_all"`` for a
watch that must assess every window (the default coalesces when behind, and
says so). SIGINT / SIGTERM (or ``--duration``) stop it: pending rows are assessed, the
recording is closed validly, and the summary table plus the counts (gaps, bad
samples, late, duplicates, unknown topics, malformed messages, skipped windows)
go to stdout, with ``--json`` (``-`` for stdout) the same as JSON. Once
subscribed it prints ``cpa-stream watch: watching <keys>`` on stderr. With no
endpoint it listens on ``tcp/127.0.0.1:7447`` (where publishers connect by
default; if the port is taken it joins the session there) and warns when no
message arrived after ``--match-grace`` seconds.

Many workers on one bus (docs/scaling.md): ``--shard K/N`` keeps the loops whose
name hashes to shard K (:mod:`cpa_stream.stream.sharding`), so N workers started with
``1/N`` … ``N/N`` and the same ``--config`` split the plant without talking to
each other. Each worker announces itself on ``cpa/@workers/<--worker-id>``
(liveliness token + a queryable with its loops and their last window; read by
``cpa-stream status``) and, with ``--state FILE``, resumes after a restart
without a duplicated or lost window (:mod:`cpa_stream.bus.worker`).
With ``--fleet`` instead, workers share the loops by who is alive
(rendezvous hashing of the liveliness tokens) and take a dead worker's loops
over from the last published window and the historian (docs/scaling.md#fleet;
:mod:`cpa_stream.bus.fleet`). ``--workers P`` assesses P windows at a time on worker processes. A fresh
worker resumes only from its own ``--state`` log; ``--resume-from-bus`` also
takes the last window that live results buses answer (a handover), but never
one that ends after the latest sample it has received itself; what it skipped
goes to stderr and ``--json`` (``worker``: ``ignored_claims``,
``suppressed_windows``, ``lost_windows``).
"""
from __future__ import annotations

import argparse
import signal
import sys
import threading
import time

from cpa_stream.cli.options import add_grace_arg
from cpa_stream.cli.options import add_zenoh_args, open_from_args
from cpa_stream.errors import ConfigError, InvalidParameterError
from cpa_stream.config.names import name_problem
from cpa_stream.cli.common import add_json_arg

__all__ = ["add_parser", "run", "READY_LINE"]

READY_LINE = "cpa-stream watch: watching"


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("watch", help="attach to a live Zenoh bus and assess the loops",
                              description=__doc__.splitlines()[0])
    add_zenoh_args(p, "station")
    add_grace_arg(p)
    from cpa_stream.cli.options import add_loop_config_arg
    from cpa_stream.cli.options import add_rerun_args

    add_loop_config_arg(p)
    p.add_argument("-k", "--key", default=None, help="key expression to subscribe (required without --config)")
    p.add_argument("--ts", type=float, default=None, metavar="S", help="sample time of discovered loops (no --config)")
    p.add_argument("--delay", type=int, default=None, metavar="B", help="Harris horizon b of discovered loops")
    p.add_argument("--discover", type=float, default=5.0, metavar="S", help="seconds to collect topics (default 5)")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S seconds")
    p.add_argument("--no-results", action="store_true", help="do not publish results on cpa/**")
    p.add_argument("--results-prefix", default="cpa", help="first key level of the results (default cpa)")
    p.add_argument("--signals", action="store_true", help="also log the raw signals to the recording at the end")
    w = p.add_argument_group("workers", "sharing a plant among workers (docs/scaling.md)")
    w.add_argument("--shard", default="1/1", metavar="K/N", help="assess only the loops of shard K of N (default 1/1)")
    w.add_argument("--fleet", action="store_true",
                   help="share the configured loops with the other --fleet workers on the bus and take over for "
                        "them when they stop (ownership by rendezvous hashing of the live members; needs t0_s)")
    w.add_argument("--fleet-settle", type=float, default=3.0, metavar="S",
                   help="--fleet: seconds to gather the other members before taking loops (default 3)")
    w.add_argument("--worker-id", default=None, metavar="ID",
                   help="name on cpa/@workers/<ID> (default <host>-shard<K>of<N>, with --fleet <host>-<pid>)")
    w.add_argument("--workers", type=int, default=1, metavar="P",
                   help="assessments in parallel on worker processes (default 1: one thread)")
    w.add_argument("--state", default=None, metavar="FILE",
                   help="resume log: after a restart, continue after the last window published")
    w.add_argument("--resume-from-bus", action="store_true",
                   help="also resume after the last window live results buses answer on cpa/*/window (a handover), "
                        "once the received data shows that window has ended; default: only the --state log")
    w.add_argument("--max-subscriptions", type=int, default=256, metavar="K",
                   help="past K configured tags, subscribe each area's <area>/** and filter (default 256)")
    w.add_argument("--history-timeout", type=float, default=10.0, metavar="S",
                   help="seconds to wait for the historian's samples when resuming (default 10)")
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
    if args.workers < 1:
        raise InvalidParameterError(f"--workers: expected an integer >= 1, got {args.workers}")
    if args.fleet and args.loops_config is None:
        raise InvalidParameterError("--fleet: needs --config (every member must know every loop)")
    if args.fleet and args.shard.strip() != "1/1":
        raise InvalidParameterError(f"--fleet / --shard: choose one; a fleet shares loops by its live members, "
                                    f"--shard {args.shard} splits them statically")
    if args.fleet and args.resume_from_bus:
        raise InvalidParameterError("--fleet / --resume-from-bus: a fleet worker always resumes from the windows "
                                    "the fleet published; --resume-from-bus is for --shard workers")
    if not args.fleet_settle >= 0:
        raise InvalidParameterError(f"--fleet-settle: expected seconds >= 0, got {args.fleet_settle}")
    if args.worker_id is not None and (problem := name_problem(args.worker_id)) is not None:
        raise InvalidParameterError(f"--worker-id: expected one key chunk, {args.worker_id!r}: {problem}")


def _discover(session, args, stop: threading.Event):
    """Subscribe ``--key``, buffer for ``--discover`` s, build the loops; returns (config, source, backlog)."""
    from cpa_stream.bus.zenoh_source import ZenohSource
    from cpa_stream.config import config_from_prefix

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
    from cpa_stream.cli.options import print_report
    from cpa_stream.config import load_config
    from cpa_stream.stream.sharding import parse_shard

    _check(args)
    shard = parse_shard(args.shard)
    config = load_config(args.loops_config) if args.loops_config else None
    if args.fleet:
        from cpa_stream.bus.fleet import check_fleet_config

        check_fleet_config(config)          # before any session opens
    stop = threading.Event()
    previous = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    start = time.monotonic()
    try:
        with open_from_args(args, "station") as session:
            if args.fleet:
                res = _watch_fleet(session, args, config, stop, start)
            else:
                res = _watch(session, args, config, shard, stop, start)
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
    print_report(res, args)
    return 0


def _watch(session, args, config, shard, stop: threading.Event, start: float):
    from cpa_stream.bus.results_bus import ResultsBus
    from cpa_stream.cli.options import open_sink
    from cpa_stream.stream.runner import StreamRunner
    from cpa_stream.bus.worker import ShardWorker, covering_keys, default_worker_id
    from cpa_stream.bus.matching import recorder_alone_message
    from cpa_stream.bus.zenoh_source import ZenohSource, keys_for_config
    from cpa_stream.stream.sharding import select_config

    source, backlog = None, []
    if config is None:
        config, source, backlog = _discover(session, args, stop)
    config = select_config(config, shard)
    if not config.units:
        print(f"cpa-stream watch: shard {shard} owns none of the configured loops", file=sys.stderr)
    worker = ShardWorker(session, config, shard=shard, worker_id=args.worker_id or default_worker_id(shard),
                         prefix=args.results_prefix, state_path=args.state, history_timeout_s=args.history_timeout,
                         resume_from_bus=args.resume_from_bus)
    bus = None if args.no_results else ResultsBus(session, args.results_prefix)
    runner = StreamRunner(config, sink=open_sink(args, "cpa-stream-watch", config, default_save="watch.rrd"),
                          bus=worker.guard(bus), tap_signals=args.signals, workers=args.workers,
                          on_record=worker.on_record)
    # discovered loops of other shards: not ours, not "unknown" either
    accept = frozenset(keys_for_config(config)) if source is not None and shard.count > 1 else None
    if source is None:
        keys, accept = covering_keys(keys_for_config(config), args.max_subscriptions)
        if accept is not None and args.key:
            accept = None                    # --key: foreign topics under it are the pipeline's (counted unknown)
        keys += [args.key] if args.key else []
        source = ZenohSource(session, lambda *m: backlog.append(m), keys or [f"{args.results_prefix}/@none"])
        source.start()
        print(f"{READY_LINE} {' '.join(keys)} (shard {shard}, {len(config.units)} loops, worker "
              f"{worker.presence.worker_id})", file=sys.stderr, flush=True)
    worker.catch_up(runner, source, backlog, accept)
    _wait(stop, source, runner, args.duration, start, alone=lambda: recorder_alone_message(
        session, " ".join(source.keys), args.match_grace), grace_s=args.match_grace)
    stats = source.stop()
    res = runner.close(extra={"source": stats.to_dict(), "elapsed_s": time.monotonic() - start,
                              "worker": {"id": worker.presence.worker_id, "shard": str(shard),
                                         "resumed": worker.presence.resumed,
                                         "lost_windows": worker.presence.lost_windows,
                                         "history_samples": worker.history_samples,
                                         "foreign_messages": worker.filter.foreign,
                                         "bus_claims": {k: v for k, v in worker.done.items()
                                                        if k in worker.bus_claims and k not in worker.ignored_claims},
                                         "ignored_claims": worker.ignored_claims}})
    res.extra["worker"]["suppressed_windows"] = worker.suppressed  # after close: the flushed windows count too
    if worker.presence.resumed or worker.ignored_claims:
        print(f"cpa-stream watch: resumed after {worker.presence.resumed or 'nothing'}; "
              f"{worker.suppressed} window(s) at or before the resume point not republished; lost "
              f"{worker.presence.lost_windows or 'none'}; ignored bus claims {sorted(worker.ignored_claims) or 'none'}",
              file=sys.stderr)
    worker.close()
    if bus is not None:
        res.extra["results_bus"] = {"published": bus.published, "queries": bus.queries}
        bus.close()
    return res


def _watch_fleet(session, args, config, stop: threading.Event, start: float):
    """``--fleet``: hold the loops the live members give this worker, follow membership (cpa_stream.bus.fleet)."""
    from cpa_stream.bus.fleet import FleetWorker, default_fleet_id
    from cpa_stream.bus.matching import recorder_alone_message
    from cpa_stream.bus.results_bus import ResultsBus
    from cpa_stream.bus.worker import covering_keys
    from cpa_stream.bus.zenoh_source import ZenohSource, keys_for_config
    from cpa_stream.cli.options import open_sink
    from cpa_stream.stream.runner import StreamRunner

    fleet = FleetWorker(session, config, worker_id=args.worker_id or default_fleet_id(), prefix=args.results_prefix,
                        history_timeout_s=args.history_timeout, settle_s=args.fleet_settle, state_path=args.state)
    bus = None if args.no_results else ResultsBus(session, args.results_prefix)
    runner = StreamRunner(config, sink=open_sink(args, "cpa-stream-watch", config, default_save="watch.rrd"),
                          bus=fleet.guard(bus), tap_signals=args.signals, workers=args.workers,
                          on_record=fleet.on_record, active=())
    keys, _ = covering_keys(keys_for_config(config), args.max_subscriptions)
    source = ZenohSource(session, fleet.attach(runner), keys).start()
    print(f"{READY_LINE} {' '.join(keys)} (fleet, {len(config.units)} loops configured, worker {fleet.worker_id})",
          file=sys.stderr, flush=True)
    fleet.start()
    _wait(stop, source, runner, args.duration, start, alone=lambda: recorder_alone_message(
        session, " ".join(source.keys), args.match_grace), grace_s=args.match_grace)
    fleet.stop()                     # nothing moves while the last rows are assessed
    stats = source.stop()
    res = runner.close(extra={"source": stats.to_dict(), "elapsed_s": time.monotonic() - start})
    res.extra["worker"] = fleet.report()           # after close: the flushed windows' fence counts too
    moves = fleet.moves
    print(f"cpa-stream watch: fleet worker {fleet.worker_id}: {len(moves)} membership change(s), took "
          f"{sum(m['gained'] for m in moves)} loop(s), gave away {sum(m['lost'] for m in moves)}; lost windows "
          f"{fleet.lost_windows or 'none'}", file=sys.stderr)
    fleet.close()
    if bus is not None:
        res.extra["results_bus"] = {"published": bus.published, "queries": bus.queries}
        bus.close()
    return res


def _wait(stop: threading.Event, source, runner, duration: float | None, start: float, *,
          alone=None, grace_s: float = 0.0) -> None:
    """Until stopped (signal or ``--duration``); a status line on stderr every 10 s; ``alone()`` warned once when
    no message arrived within ``grace_s``."""
    last = start
    warned = alone is None or not grace_s > 0
    while not stop.is_set():
        now = time.monotonic()
        if not warned and now - start >= grace_s and source.stats.messages == 0:
            warned = True
            print(f"cpa-stream watch: warning: {alone()}", file=sys.stderr, flush=True)
        left = None if duration is None else start + duration - now
        if left is not None and left <= 0:
            return
        stop.wait(min(0.2, left) if left is not None else 0.2)
        if time.monotonic() - last >= 10:
            last = time.monotonic()
            n = sum(len(v) for v in runner.windows.values())
            print(f"cpa-stream watch: {source.stats.messages} messages, {n} windows", file=sys.stderr, flush=True)


if __name__ == "__main__":  # pragma: no cover
    from cpa_stream.cli.main import main

    sys.exit(main(["watch", *sys.argv[1:]]))
