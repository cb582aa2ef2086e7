"""cpa-stream replay: an MCAP log into the pipeline (as fast as possible) or onto Zenoh (format: docs/formats.md).

Examples::

    cpa-stream replay plant.mcap --config loops.toml --save replay.rrd --json -
    cpa-stream replay plant.mcap --publish --speed 10 -e tcp/127.0.0.1:7447

Into the pipeline (default): the payloads are fed in file order exactly as the
live source would feed them, every window is assessed (``backlog = "keep_all"``),
seeds depend only on (seed, loop, window start), so the recording and ``--json``
equal those of a live ``watch`` of the same samples. A truncated log is read up
to the cut and the report says so.

Several logs are one archive, oldest first (a rotating historian's files): they
are fed one after the other, so a window spanning two files is whole.
``--workers N`` / ``--scheduler tcp://host:8786`` split the loops into tasks on a
Dask cluster (:mod:`replay.archive`); the windows equal the single-process run's,
and the recording is written at the end (docs/scaling.md#batch-work-on-a-dask-cluster).

``--publish``: ``read → put`` of the same bytes onto Zenoh, paced by plant time ×
``--speed`` (0 or inf: as fast as possible); no assessment here (run ``watch``).
"""
from __future__ import annotations

import argparse
import math
import sys
import time

from cpa_stream.cli.common import add_json_arg, write_json
from cpa_stream.cli.contract import EXIT_BAD_INPUT, finish
from cpa_stream.cli.losses import pipeline_losses, read_losses, topic_losses
from cpa_stream.cli.options import add_batch_args, add_grace_arg, add_zenoh_args, open_from_args, task_map_from_args
from cpa_stream.errors import InvalidParameterError
from cpa_stream.stream.records import refusal

__all__ = ["add_parser", "run"]


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("replay", help="replay an MCAP log into the pipeline or onto Zenoh",
                              description=__doc__.splitlines()[0])
    p.add_argument("log", metavar="LOG.mcap", nargs="+",
                   help="MCAP log(s) (docs/formats.md); several: one archive, oldest first")
    add_zenoh_args(p)
    add_grace_arg(p)
    from cpa_stream.cli.options import add_loop_config_arg
    from cpa_stream.cli.options import add_encoding_arg, add_rerun_args

    add_loop_config_arg(p)
    p.add_argument("--topics", action="append", default=None, metavar="KEYEXPR",
                   help="only these topics / patterns (repeatable; default all)")
    p.add_argument("--publish", action="store_true", help="put the messages on Zenoh instead of assessing them")
    p.add_argument("--speed", type=float, default=1.0, help="with --publish: plant seconds per wall second (0/inf: fast)")
    p.add_argument("--wait-subscribers", type=float, default=0.0, metavar="S",
                   help="with --publish: wait up to S seconds for a subscriber on each topic")
    add_encoding_arg(p, None, " put on the bus with --publish (re-encodes each message)")
    p.add_argument("--signals", action="store_true", help="also log the raw signals to the recording")
    add_batch_args(p)
    p.add_argument("--shards", type=int, default=None, metavar="S",
                   help="with --workers/--scheduler: loop shards, one task each (default 4 per worker thread)")
    add_rerun_args(p, zenoh_connect=True)
    add_json_arg(p)
    return p


def _publish(args) -> int:
    from replay.to_zenoh import replay_to_zenoh

    if not args.speed >= 0:
        raise InvalidParameterError(f"--speed: expected >= 0 (0 or inf: as fast as possible), got {args.speed}")
    if len(args.log) != 1 or args.workers != 1 or args.scheduler:
        raise InvalidParameterError("--publish: one log, in this process (no --workers / --scheduler)")
    with open_from_args(args) as session:
        rep = replay_to_zenoh(args.log[0], session, speed=args.speed, topics=args.topics,
                              wait_subscribers_s=args.wait_subscribers, match_grace_s=args.match_grace,
                              encoding=args.encoding)
    print(f"cpa-stream replay: {rep.messages} messages ({rep.payload_bytes} bytes) published in {rep.elapsed_s:.2f} s; "
          f"{rep.read.summary()}", file=sys.stderr)
    if rep.unmatched:
        print(f"cpa-stream replay: warning: no subscriber matched {len(rep.unmatched)} topic(s) (e.g. "
              f"{rep.unmatched[0]}): their messages went nowhere", file=sys.stderr)
    write_json({"messages": rep.messages, "payload_bytes": rep.payload_bytes, "undecodable": rep.undecodable,
                "elapsed_s": rep.elapsed_s, "stopped_early": rep.read.stopped_early, "error": rep.read.error,
                "per_topic": rep.read.per_topic, "read": rep.read.to_dict(), "unmatched_topics": list(rep.unmatched)},
               args.json)
    if not rep.read.messages:
        print(f"cpa-stream replay: error: no readable message ({rep.read.summary()})", file=sys.stderr)
        return EXIT_BAD_INPUT
    return finish("replay", read_losses(rep.read))


def run(args: argparse.Namespace) -> int:
    if args.publish:
        return _publish(args)
    if args.loops_config is None:
        raise InvalidParameterError("--config: replay into the pipeline needs a loop configuration (or use --publish)")
    from replay.mcap_log import ACCEPTED_ENCODINGS

    from cpa_stream.cli.options import print_report
    from cpa_stream.config import load_config

    config = load_config(args.loops_config)
    start = time.monotonic()
    res, rep = (_batch if args.workers != 1 or args.scheduler else _serial)(args, config)
    wall = time.monotonic() - start
    res.extra["replay"] = rep.to_dict() | {"wall_s": wall}
    rate = res.stats["samples_in"] / wall if wall > 0 else math.inf
    print(f"cpa-stream replay: {rep.summary()}; {res.stats['samples_in']} samples assessed in {wall:.2f} s "
          f"({rate:.3g} samples/s)", file=sys.stderr)
    print_report(res, args)
    if not rep.messages:
        print(f"cpa-stream replay: error: no readable message ({rep.summary()})", file=sys.stderr)
        return EXIT_BAD_INPUT
    topics = topic_losses(config, rep.per_topic, ", ".join(args.log))  # none there: an error naming what was found
    refused = {loop: sum(1 for w in recs if refusal(w)) for loop, recs in res.windows.items()}
    losses = [x for read in rep.reads for x in read_losses(read)] + topics + pipeline_losses(res.stats, refused=refused)
    if rep.refused_encoding:
        losses.append(f"{rep.refused_encoding} message(s) in an encoding other than "
                      f"{', '.join(sorted(ACCEPTED_ENCODINGS))} skipped")
    short = [u.name for u in config.units if not res.windows.get(u.name)
             and all(tp in rep.per_topic for r, tp in u.signals.items() if r == "y" or u.kind == "group")]
    if short:
        losses.append(f"no window for {', '.join(short)} (less data than one window)")
    return finish("replay", losses)


def _serial(args, config):
    """Today's replay: every log in turn into one pipeline in this process, the recording written as it goes."""
    from replay.archive import replay_logs
    from replay.to_pipeline import replay_config

    from cpa_stream.cli.options import open_sink
    from cpa_stream.stream.runner import StreamRunner

    config = replay_config(config)
    runner = StreamRunner(config, sink=open_sink(args, "cpa-stream-replay", config, default_save="replay.rrd"),
                          tap_signals=args.signals)
    tty = sys.stderr.isatty()

    def progress(n: int, nbytes: int) -> None:
        if tty and n % 10_000 == 0:
            done = sum(len(v) for v in runner.windows.values())
            sys.stderr.write(f"\rcpa-stream replay: {n} messages, {done} windows assessed")
            sys.stderr.flush()

    try:
        rep = replay_logs(args.log, runner.feed, topics=args.topics,
                          pending=lambda: runner.pipeline.totals()["queue_depth"], progress=progress)
    finally:
        res = runner.close()
    if tty:
        sys.stderr.write("\n")
    return res, rep


def _batch(args, config):
    """The loops split into shards, one task each, on the Dask cluster of ``--workers`` / ``--scheduler``;
    the recording is written here from the collected windows."""
    from replay.archive import replay_archive

    from cpa_stream.cli.common import progress
    from cpa_stream.cli.options import open_sink

    if args.signals:
        raise InvalidParameterError("--signals: not with --workers / --scheduler (the samples stay on the workers)")
    if args.shards is not None and args.shards < 1:
        raise InvalidParameterError(f"--shards: expected an integer >= 1, got {args.shards}")
    with task_map_from_args(args) as task_map:
        threads = task_map.threads() if hasattr(task_map, "threads") else 1
        shards = args.shards or max(1, min(len(config.units), 4 * threads))
        res, rep = replay_archive(args.log, config, shards=shards, topics=args.topics, task_map=task_map,
                             progress=lambda items, total, label: progress(items, total, label,
                                                                           enabled=sys.stderr.isatty()))
    sink = open_sink(args, "cpa-stream-replay", config, default_save="replay.rrd")
    latest = {}
    for u in config.loops:
        sink.log_windows(u.name, res.windows.get(u.name, []))
        assessed = [w for w in res.windows.get(u.name, []) if w.get("harris")]
        latest[u.name] = assessed[-1] if assessed else None
    last = max((w["end_s"] for ws in res.windows.values() for w in ws if w.get("end_s") is not None), default=None)
    sink.log_summary(latest, plant_time_s=last, reopen=True)
    sink.close()
    if getattr(sink, "destination", None):
        res.extra["recording"] = sink.destination
    return res, rep


if __name__ == "__main__":  # pragma: no cover
    from cpa_stream.cli.main import main

    sys.exit(main(["replay", *sys.argv[1:]]))
