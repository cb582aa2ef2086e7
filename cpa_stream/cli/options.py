"""Command-line options shared by the verbs, and their translation into the typed calls below the CLI.

argparse lives in :mod:`cpa_stream.cli` and nowhere else: the layers below take typed
values (:func:`~cpa_stream.bus.zenoh_session.make_config`,
:class:`~recorders.rerun_sink.RecordingTarget`, :class:`~cpa_stream.config.PipelineConfig`).
"""
from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING

from cpa_stream.bus.endpoints import DEFAULT_GRACE_S, DEFAULT_ROUTER_ENDPOINT, MODES, Role
from cpa_stream.cli.common import write_json
from cpa_stream.errors import InvalidParameterError

if TYPE_CHECKING:  # the run-time imports below stay inside the functions: parsing and --help load no numerical stack
    import zenoh

    from cpa_stream.config import PipelineConfig
    from cpa_stream.stream.runner import RunResult
    from recorders.rerun_sink import RecordingTarget

__all__ = ["add_zenoh_args", "zenoh_config_from_args", "open_from_args", "add_grace_arg", "add_rerun_args", "recording_target", "add_loop_config_arg",
           "open_sink", "print_report", "add_batch_args", "task_map_from_args"]


def add_zenoh_args(parser: argparse.ArgumentParser, role: Role = "dialer") -> argparse.ArgumentParser:
    """Add ``--mode``, ``--connect``, ``--listen``, ``--config`` (Zenoh tools' spelling).

    ``role`` only changes the help text: the defaults it describes are
    :func:`~cpa_stream.bus.zenoh_session.make_config`'s (a station listens where dialers connect).

    Examples
    --------
    >>> p = add_zenoh_args(argparse.ArgumentParser())
    >>> p.parse_args(["-e", "tcp/127.0.0.1:7448"]).connect
    ['tcp/127.0.0.1:7448']
    """
    g = parser.add_argument_group("zenoh", "session options (loopback-only, multicast scouting off by default)")
    g.add_argument("-m", "--mode", choices=MODES, default=None,
                   help="session mode (default: the --zenoh-config file's, else peer)")
    if role == "station":
        connect_help = "endpoint to connect to, repeatable (default: none; listen on 7447, or join it when taken)"
        listen_help = f"endpoint to listen on, repeatable (default: {DEFAULT_ROUTER_ENDPOINT}, where publishers connect)"
    else:
        connect_help = f"endpoint to connect to, repeatable (default: {DEFAULT_ROUTER_ENDPOINT}, where record/watch listen)"
        listen_help = "endpoint to listen on, repeatable (default: tcp/127.0.0.1:0 peer, :7447 router)"
    g.add_argument("-e", "--connect", action="append", default=[], metavar="ENDPOINT", help=connect_help)
    g.add_argument("-l", "--listen", action="append", default=[], metavar="ENDPOINT", help=listen_help)
    g.add_argument("-c", "--zenoh-config", dest="zenoh_config", default=None, metavar="FILE",
                   help="Zenoh JSON5 configuration file; command-line options override it "
                        "(--config is always a loop configuration)")
    return parser


def zenoh_config_from_args(args: argparse.Namespace, role: Role = "dialer") -> zenoh.Config:
    """The :func:`~cpa_stream.bus.zenoh_session.make_config` of parsed :func:`add_zenoh_args` options."""
    from cpa_stream.bus.zenoh_session import make_config

    return make_config(args.mode, connect=args.connect, listen=args.listen, config_file=args.zenoh_config, role=role)


def open_from_args(args: argparse.Namespace, role: Role = "dialer") -> zenoh.Session:
    """Open the session of a command's :func:`add_zenoh_args` options (a station whose port is taken joins it)."""
    from cpa_stream.bus.zenoh_session import open_station

    return open_station(args.mode, args.connect, args.listen, args.zenoh_config, role)


def add_encoding_arg(parser: argparse.ArgumentParser, default: str | None = "json", what: str = "") -> None:
    """``--encoding {json,binary}``: the sample payload encoding written (docs/formats.md#binary-payload)."""
    parser.add_argument("--encoding", choices=("json", "binary"), default=default,
                        help=f"sample payload encoding{what} (docs/formats.md#sample-payload, #binary-payload; "
                             f"default {default or 'as recorded'})")


def add_grace_arg(parser: argparse.ArgumentParser) -> None:
    """``--match-grace S``: seconds before a publisher / recorder warns that nothing is matched."""
    parser.add_argument("--match-grace", type=float, default=DEFAULT_GRACE_S, metavar="S",
                        help=f"warn when no peer/subscriber is matched after S seconds (default {DEFAULT_GRACE_S:g})")


def add_rerun_args(parser: argparse.ArgumentParser, *, zenoh_connect: bool = False) -> None:
    """Rerun output options after ``rr.script_add_args``: ``--save``, ``--connect``, ``--serve``, ``--headless``.

    Commands that also talk to Zenoh keep ``--connect`` for the Zenoh endpoint (like
    Zenoh's own tools); their viewer connection is ``--rerun-connect``.
    """
    group = parser.add_argument_group("Rerun output")
    group.add_argument("--save", metavar="PATH.rrd", default=None, help="write the recording to this .rrd file")
    flag = "--rerun-connect" if zenoh_connect else "--connect"
    group.add_argument(flag, dest="rerun_connect", action="store_true", help="stream to a running Rerun viewer")
    group.add_argument("--url", dest="rerun_url", default=None, help="viewer gRPC URL (default: Rerun's local one)")
    group.add_argument(
        "--serve", dest="rerun_serve", action="store_true",
        help="host a gRPC server for viewers, bound to 127.0.0.1",
    )
    group.add_argument("--headless", action="store_true", help="never spawn a viewer window")


def recording_target(args: argparse.Namespace) -> RecordingTarget:
    """The :class:`RecordingTarget` of parsed :func:`add_rerun_args` options (a verb may define only ``--save``)."""
    from recorders.rerun_sink import RecordingTarget

    return RecordingTarget(save=getattr(args, "save", None), connect=bool(getattr(args, "rerun_connect", False)),
                           url=getattr(args, "rerun_url", None), serve=bool(getattr(args, "rerun_serve", False)))


def add_loop_config_arg(parser: argparse.ArgumentParser, *, required: bool = False) -> None:
    """``--config LOOPS.toml`` (docs/formats.md#loop-configuration): on every verb ``--config`` is the loop
    configuration, and Zenoh's JSON5 file is ``-c`` / ``--zenoh-config``."""
    parser.add_argument("--config", dest="loops_config", metavar="LOOPS.toml", required=required,
                        help="loop configuration (TOML, docs/formats.md)")


def add_time_zone_arg(parser: argparse.ArgumentParser) -> None:
    """``--time-zone ZONE``: the wall clock of a tabular file's stamps that carry no offset (docs/formats.md#tabular-inputs)."""
    parser.add_argument("--time-zone", default=None, metavar="ZONE",
                        help="IANA zone of a tabular file's local time stamps without offset, e.g. Europe/Berlin "
                             "(default: read as UTC); the repeated hour of a daylight-saving change is told apart "
                             "by the order of the rows")


def add_batch_args(parser: argparse.ArgumentParser) -> None:
    """``--workers N`` / ``--scheduler ADDRESS``: where a batch verb's tasks run (docs/scaling.md#batch-work-on-a-dask-cluster).

    ``--workers`` keeps ``watch``'s meaning: how many processes of this machine work (1, the default: this
    one alone); more start a Dask ``LocalCluster`` of that many.
    """
    g = parser.add_argument_group("batch", "where the tasks run (docs/scaling.md#batch-work-on-a-dask-cluster)")
    g.add_argument("--workers", type=int, default=1, metavar="N",
                   help="worker processes on this machine: 1 (default) runs here, more start a Dask LocalCluster")
    g.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run the tasks on a running Dask cluster, e.g. tcp://host:8786 (results equal a local run)")


def task_map_from_args(args: argparse.Namespace):
    """The context manager of :func:`~cpa_stream.stream.dask_runner.open_task_map` for :func:`add_batch_args` options."""
    import logging

    try:
        from cpa_stream.stream.dask_runner import open_task_map
    except ImportError:  # pragma: no cover - the optional dependency
        if args.scheduler or args.workers != 1:
            raise InvalidParameterError("--scheduler / --workers: need Dask (pip install 'cpa-stream[batch]')") from None
        from contextlib import nullcontext

        from cpa_stream.tasks import serial_map
        return nullcontext(serial_map)
    # distributed logs every connection at INFO on its own handler; the CLI's -v decides, as for our own loggers
    logging.getLogger("distributed").setLevel(logging.INFO if getattr(args, "verbose", 0) else logging.WARNING)
    return open_task_map(scheduler=args.scheduler, workers=args.workers)


def open_sink(args: argparse.Namespace, application_id: str, config: PipelineConfig, *, default_save: str | None,
              recording_id: str | None = None):
    """A :class:`recorders.rerun_sink.RerunSink` on the recording the user's Rerun options ask for."""
    from cpa_stream.assess.verdict import XI_ALARM
    from recorders.areas import plant_areas
    from recorders.rerun_sink import open_loop_sink

    return open_loop_sink(recording_target(args), application_id, [u.name for u in config.loops], alarm_xi=XI_ALARM,
                          signals={u.name: set(u.signals) for u in config.loops}, recording_id=recording_id,
                          default_save=default_save,
                          areas=plant_areas({u.name: u.signals.get("y") for u in config.loops}))


def print_report(res: RunResult, args: argparse.Namespace, *, file=None) -> None:
    """The summary table and the counts (stdout, or stderr when ``--json -`` owns stdout); then ``--json``."""
    from cpa_stream.stream.runner import summary_table

    out = file or (sys.stderr if getattr(args, "json", None) == "-" else sys.stdout)
    print(summary_table(res.summary), file=out)
    s = res.stats
    counts = {k: sum(sum(v[k].values()) for v in s["loops"].values())
              for k in ("gaps", "bad_quality", "non_finite", "late", "duplicates")}
    w = s["windows"]
    unknown = s["unknown_topics"]
    print(f"samples {s['samples_in']}, gaps {counts['gaps']}, bad quality {counts['bad_quality']}, "
          f"non-finite {counts['non_finite']}, late {counts['late']}, duplicates {counts['duplicates']}, "
          f"unknown topics {len(unknown)} ({sum(unknown.values())} messages), malformed messages {s['bad_messages']}; "
          f"windows {w['submitted']} ({w['assessed']} assessed, {w['incomplete']} incomplete, "
          f"{w['skipped']} skipped, {w['failed']} failed)", file=out)
    if res.events:
        print("events: " + ", ".join(f"{k} {n}" for k, n in sorted(res.events.items())), file=out)
    if res.extra.get("recording"):
        print(f"recording written to {res.extra['recording']} (open it with: rerun {res.extra['recording']})"
              if str(res.extra["recording"]).endswith(".rrd") else f"recording sent to {res.extra['recording']}",
              file=out)
    write_json(res.to_json(), getattr(args, "json", None))
