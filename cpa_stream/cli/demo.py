"""cpa-stream demo: a simulated plant → embedded loopback Zenoh → pipeline → ``demo.rrd``; no server needed.

Example::

    cpa-stream demo                       # writes demo.rrd, prints the summary table
    cpa-stream demo --duration 7200 --speed 600 --out plant.rrd --json demo.json

Three loops from :mod:`cpa_stream.sim` scenarios, each tag on its own key
``plant/demo/<loop>/<signal>`` (docs/formats.md#signals-and-topics):

``harris``
    the worked example (true ξ = 1.516; the AR route reads it low, docs/methods.md#worked-example);
``tuned``
    FOPDT ``2e^{-5s}/(10s+1)`` under IMC with λ = 5 s, model = plant: close to minimum variance;
``oscillating``
    the same loop detuned (λ = 0.5 s) on a plant whose gain is 1.4× the model's:
    it rings, ξ is large; its set-point dither ``rd`` and prediction error ``eps``
    are published too, so the ε–dither cross-correlation view has content.

The plant publishes on one Zenoh session (a peer listening on
``tcp/127.0.0.1:<free port>``, multicast scouting off); the assessment side is a
second session that connects to it over TCP and subscribes the configured keys,
so every sample the pipeline sees has crossed Zenoh (the summary prints both
message counts). Results also go on ``cpa/<loop>/<index>`` of that bus.
"""
from __future__ import annotations

import argparse
import socket
import sys
import threading
import time
from dataclasses import dataclass

import numpy as np

from cpa_stream.errors import InvalidParameterError
from cpa_stream.cli.common import add_json_arg

__all__ = ["add_parser", "run", "DEMO_LOOPS", "demo_signals", "demo_config"]


@dataclass(frozen=True)
class DemoLoop:
    name: str
    scenario: str
    params: tuple[tuple[str, object], ...]
    mismatch: str | None
    delay_samples: int
    signals: tuple[str, ...]


DEMO_LOOPS: tuple[DemoLoop, ...] = (
    DemoLoop("harris", "harris-example", (), None, 4, ("y", "u", "r")),
    DemoLoop("tuned", "fopdt-imc", (), None, 6, ("y", "u", "r")),
    DemoLoop("oscillating", "fopdt-imc", (("lambda_s", 0.5),), "G11:gain=1.4", 6, ("y", "u", "r", "rd", "eps")),
)


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("demo", help="simulated plant -> embedded Zenoh -> pipeline -> demo.rrd",
                              description=__doc__.splitlines()[0])
    p.add_argument("--out", default="demo.rrd", metavar="PATH.rrd", help="recording to write (default demo.rrd)")
    p.add_argument("--duration", type=float, default=3000.0, metavar="S", help="plant seconds to simulate (default 3000)")
    p.add_argument("--speed", type=float, default=0.0,
                   help="plant seconds per wall second (default 0: as fast as the pipeline takes it)")
    p.add_argument("--seed", type=int, default=1, help="simulation and bootstrap seed (default 1)")
    p.add_argument("--reps", type=int, default=200, help="bootstrap replicates per window (default 200)")
    add_json_arg(p)
    return p


def demo_signals(duration_s: float, seed: int) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """``{topic: (t, v)}`` of every demo loop, ``duration_s`` plant seconds each."""
    from cpa_stream.sim import get_scenario

    out = {}
    for k, lp in enumerate(DEMO_LOOPS):
        sc = get_scenario(lp.scenario, mismatch=lp.mismatch, **dict(lp.params))
        res = sc.simulate(duration_s=duration_s, seed=seed * 100 + k)
        for sig in lp.signals:
            out[f"plant/demo/{lp.name}/{sig}"] = (res.t_s, np.asarray(getattr(res, sig))[0])
    return out


def demo_config(*, reps: int = 200, seed: int = 1, window: int = 500, hop: int = 250):
    """The demo's loop configuration (every window assessed: ``backlog = "keep_all"``)."""
    from cpa_stream.config import load_config

    loops = "".join(
        f'[[loop]]\nname = "{lp.name}"\nts_s = 1.0\ndelay_samples = {lp.delay_samples}\n'
        + "".join(f'{s} = "plant/demo/{lp.name}/{s}"\n' for s in lp.signals)
        for lp in DEMO_LOOPS)
    return load_config(f"[defaults]\nwindow = {window}\nhop = {hop}\nreps = {reps}\nmax_order = 15\nseed = {seed}\n"
                       f'backlog = "keep_all"\n{loops}')


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _check(args) -> None:
    if not args.duration >= 600:
        raise InvalidParameterError(f"--duration: expected >= 600 plant seconds (one 500-sample window), got {args.duration}")
    if not args.speed >= 0:
        raise InvalidParameterError(f"--speed: expected >= 0 (0 or inf: as fast as possible), got {args.speed}")
    if args.reps < 10:
        raise InvalidParameterError(f"--reps: expected >= 10 bootstrap replicates, got {args.reps}")


def run(args: argparse.Namespace) -> int:
    from recorders.publisher import publish_signals

    from cpa_stream.bus.results_bus import ResultsBus
    from cpa_stream.cli.options import open_sink, print_report
    from cpa_stream.stream.runner import StreamRunner
    from cpa_stream.bus.zenoh_session import make_config, open_session
    from cpa_stream.bus.zenoh_source import ZenohSource, keys_for_config

    _check(args)
    start = time.monotonic()
    config = demo_config(reps=args.reps, seed=args.seed)
    signals = demo_signals(args.duration, args.seed)
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    sink_args = argparse.Namespace(save=args.out)
    with open_session(make_config("peer", listen=[endpoint], connect=[])) as plant, \
            open_session(make_config("peer", listen=["tcp/127.0.0.1:0"], connect=[endpoint])) as station:
        bus = ResultsBus(station)
        runner = StreamRunner(config, sink=open_sink(sink_args, "cpa-stream-demo", config, default_save=args.out),
                              bus=bus, tap_signals=True)
        source = ZenohSource(station, runner.feed, keys_for_config(config)).start()
        sent = {}
        pub = threading.Thread(target=lambda: sent.update(r=publish_signals(
            plant, signals, speed=args.speed, batch_size=10, wait_subscribers_s=10.0)), name="cpa-demo-plant")
        print(f"cpa-stream demo: plant publishing {len(signals)} tags on {endpoint} ...", file=sys.stderr, flush=True)
        pub.start()
        pub.join()
        published = sent["r"].messages
        if not source.wait_for(published, timeout_s=30.0):
            print(f"cpa-stream demo: only {source.stats.messages} of {published} messages arrived", file=sys.stderr)
        stats = source.stop()
        res = runner.close(extra={"zenoh": {"endpoint": endpoint, "published": published, "received": stats.messages},
                                  "results_bus": {"published": bus.published}})
        bus.close()
    res.extra["elapsed_s"] = time.monotonic() - start
    print(f"cpa-stream demo: {published} messages published on {endpoint}, {stats.messages} received over Zenoh; "
          f"recording {args.out} ({res.extra['elapsed_s']:.1f} s)", file=sys.stderr)
    print_report(res, args)
    return 0 if stats.messages == published else 1


if __name__ == "__main__":  # pragma: no cover
    from cpa_stream.cli.main import main

    sys.exit(main(["demo", *sys.argv[1:]]))
