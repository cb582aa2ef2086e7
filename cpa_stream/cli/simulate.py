"""cpa-stream simulate: run a closed-loop scenario to MCAP and/or Zenoh.

Example::

    cpa-stream simulate shell-dmc --duration 20000 --seed 1 --mismatch shell-example-1 --mcap shell.mcap
    cpa-stream simulate harris-example --duration 600 --publish -e tcp/127.0.0.1:7447 --speed 10
    cpa-stream simulate --model examples/siso_imc_model.toml --plant examples/siso_imc_plant.toml --duration 3000 --mcap run.mcap

With ``--model FILE`` (docs/formats.md#process-model-file) instead of a scenario, the controller and its
model ``Ĝ`` come from the model file and the true plant from ``--plant FILE``
(default: the model itself); the disturbance is ``1/(τ_d s + 1)`` on white noise
(``--noise-variance``, ``--disturbance-tau``) and the dithers are white
(``--input-dither``, ``--setpoint-dither`` variances). The area defaults to the
model file's stem.

Topics follow docs/formats.md#signals-and-topics, ``<prefix>/<area>/<loop>/<signal>`` with ``area`` the
scenario name (``--area`` to change it). A SISO scenario is one loop, named by
``--loop`` (default: the scenario name, or the model file's stem), carrying every
signal (``r rd y yhat eps u ud``); the log and the bus carry the same topics, so
``init``, ``replay`` and ``watch`` show that name. In a MIMO scenario
each output and each input is its own tag: ``<prefix>/<area>/<output>/{r,rd,y,yhat,eps}``
and ``<prefix>/<area>/<input>/{u,ud}``. Times are plant seconds from the end
of burn-in (``--t0`` shifts them, e.g. to a Unix epoch).
"""
from __future__ import annotations

import argparse
import sys

import numpy as np

from cpa_stream.cli.options import add_encoding_arg, add_grace_arg
from cpa_stream.cli.options import add_zenoh_args, open_from_args
from cpa_stream.errors import InvalidParameterError
from cpa_stream.sim.scenarios import get_scenario, list_scenarios
from cpa_stream.cli.common import add_json_arg, write_json

__all__ = ["add_parser", "run", "topics_for", "parse_params"]

OUTPUT_SIGNALS = ("r", "rd", "y", "yhat", "eps")
INPUT_SIGNALS = ("u", "ud")


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("simulate", help="run a closed-loop scenario to MCAP and/or Zenoh",
                              description=__doc__.splitlines()[0], epilog="scenarios: " + ", ".join(list_scenarios()))
    p.add_argument("scenario", metavar="SCENARIO", nargs="?", default=None,
                   help="one of: " + ", ".join(list_scenarios()) + " (or give --model)")
    p.add_argument("--model", default=None, metavar="FILE", help="process model file (TOML, docs/formats.md) instead of a scenario")
    p.add_argument("--plant", default=None, metavar="FILE", help="with --model: the true plant's model file (default: the model)")
    p.add_argument("--noise-variance", type=float, default=0.1, help="with --model: white-noise variance per output (default 0.1)")
    p.add_argument("--disturbance-tau", type=float, default=5.0, metavar="SECONDS",
                   help="with --model: disturbance time constant (default 5 s)")
    p.add_argument("--input-dither", type=float, default=1.0, metavar="VAR", help="with --model: input dither variance (default 1)")
    p.add_argument("--setpoint-dither", type=float, default=0.0, metavar="VAR",
                   help="with --model: set-point dither variance (default 0)")
    p.add_argument("--duration", type=float, required=True, metavar="SECONDS", help="plant seconds to simulate (after burn-in)")
    p.add_argument("--seed", type=int, default=None, help="random seed (default: fresh entropy)")
    p.add_argument("--mismatch", default=None, metavar="SPEC",
                   help="preset (shell-example-1, shell-example-2, ...) or 'G21:gain=1.2,dead_time_s=3;y1/u2:tau=1.5'")
    p.add_argument("--param", action="append", default=[], metavar="KEY=VALUE", help="scenario parameter, repeatable")
    p.add_argument("--hold", action="append", default=[], metavar="INPUT", help="hold this input at its operating point (a partial-control experiment, docs/methods.md)")
    p.add_argument("--mcap", default=None, metavar="OUT", help="write the signals to this MCAP log")
    p.add_argument("--publish", action="store_true", help="publish the signals on Zenoh at plant pace x --speed")
    p.add_argument("--speed", type=float, default=1.0, help="plant seconds per wall second when publishing (0/inf: as fast as possible)")
    p.add_argument("--wait-subscribers", type=float, default=0.0, metavar="SECONDS",
                   help="before publishing, wait up to this long for a subscriber on every key (default 0)")
    p.add_argument("--batch", type=int, default=10, metavar="N", help="samples per message (default 10)")
    p.add_argument("--prefix", default="plant", help="topic prefix (default: plant)")
    p.add_argument("--area", default=None, help="topic area (default: the scenario name)")
    p.add_argument("--loop", default=None, metavar="TAG",
                   help="tag of a SISO loop in its topics (default: the scenario name, or the model file's stem)")
    p.add_argument("--t0", type=float, default=0.0, metavar="SECONDS", help="time of the first sample (default 0)")
    add_json_arg(p)
    add_zenoh_args(p)
    add_grace_arg(p)
    add_encoding_arg(p, what=" of --mcap and --publish")
    return p


def parse_params(items: list[str]) -> dict:
    """``["lambda_s=3", "dither_kind=prbs"]`` → typed values (numbers where they parse)."""
    out = {}
    for item in items:
        key, eq, val = item.partition("=")
        if not eq or not key:
            raise InvalidParameterError(f"--param: expected KEY=VALUE, got {item!r}")
        try:
            out[key] = int(val) if val.lstrip("-").isdigit() else float(val)
        except ValueError:
            out[key] = val
    return out


def topics_for(res, prefix: str, area: str, loop: str | None = None) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """``{topic: (t, v)}`` for every signal of a single-run :class:`SimulationResult`.

    A SISO run is one tag, ``loop`` (default ``area``); a MIMO run has a tag per output and input."""
    t = res.t_s
    siso = len(res.output_names) == 1 and len(res.input_names) == 1
    tag = loop or area
    out = {}
    for sig in OUTPUT_SIGNALS:
        for i, name in enumerate(res.output_names):
            out[f"{prefix}/{area}/{tag if siso else name}/{sig}"] = (t, getattr(res, sig)[i])
    for sig in INPUT_SIGNALS:
        for j, name in enumerate(res.input_names):
            out[f"{prefix}/{area}/{tag if siso else name}/{sig}"] = (t, getattr(res, sig)[j])
    return out


def _check(args) -> None:
    if (args.scenario is None) == (args.model is None):
        raise InvalidParameterError("SCENARIO / --model: give exactly one of a scenario name and --model FILE")
    if args.plant and not args.model:
        raise InvalidParameterError("--plant: only meaningful with --model FILE")
    if args.model and (args.mismatch or args.param):
        raise InvalidParameterError("--mismatch / --param: scenario options; with --model give the plant as --plant FILE")
    if not (args.mcap or args.publish or args.json):
        raise InvalidParameterError("--mcap / --publish / --json: give at least one destination for the signals")
    if not args.duration > 0:
        raise InvalidParameterError(f"--duration: expected plant seconds > 0, got {args.duration}")
    if args.batch < 1:
        raise InvalidParameterError(f"--batch: expected a positive number of samples, got {args.batch}")
    if not args.speed >= 0:
        raise InvalidParameterError(f"--speed: expected >= 0 (0 or inf: as fast as possible), got {args.speed}")
    for part in [args.prefix] + [x for x in (args.area, args.loop) if x is not None]:
        if not part or any(c in part for c in "*?$#") or part.startswith("/") or part.endswith("/"):
            raise InvalidParameterError(f"--prefix/--area/--loop: expected a plain key expression chunk, got {part!r}")
    if args.loop is not None and "/" in args.loop:
        raise InvalidParameterError(f"--loop: expected one tag without '/', got {args.loop!r}")


def _model_scenario(args):
    """A :class:`~cpa_stream.sim.scenarios.Scenario` from ``--model`` / ``--plant`` files."""
    from pathlib import Path

    from cpa_stream.config.model_file import load_model
    from cpa_stream.sim.scenarios import Scenario
    from cpa_stream.mismatch.workflow.loop import build_loop

    model = load_model(args.model)
    plant = load_model(args.plant) if args.plant else model
    loop = build_loop(model, plant, noise_variance=args.noise_variance, disturbance_tau_s=args.disturbance_tau,
                      input_dither_variance=args.input_dither, setpoint_dither_variance=args.setpoint_dither)
    params = (("disturbance_tau_s", args.disturbance_tau), ("input_dither_variance", args.input_dither),
              ("model", args.model), ("noise_variance", args.noise_variance), ("plant", args.plant or args.model),
              ("setpoint_dither_variance", args.setpoint_dither))
    name = Path(args.model).stem
    return Scenario(name, f"model file {args.model}, plant {args.plant or args.model}", loop, (), params)


#: Samples one simulation may produce per signal (800 MB of float64): a larger --duration / ts_s is a unit slip.
MAX_SIM_SAMPLES = 100_000_000


def run(args: argparse.Namespace) -> int:
    _check(args)
    sc = _model_scenario(args) if args.model else get_scenario(args.scenario, mismatch=args.mismatch, **parse_params(args.param))
    if args.duration / sc.ts_s > MAX_SIM_SAMPLES:
        raise InvalidParameterError(f"--duration {args.duration:g} s at ts_s = {sc.ts_s:g} s is "
                                    f"{args.duration / sc.ts_s:.3g} samples per signal; at most "
                                    f"{MAX_SIM_SAMPLES:_}")
    res = sc.simulate(duration_s=args.duration, seed=args.seed, hold=args.hold)
    res_t = res.t_s + args.t0
    tagged = topics_for(res, args.prefix, args.area or sc.name, args.loop or sc.name)
    signals = {k: (res_t, v) for k, (_, v) in tagged.items()}
    summary = {
        "scenario": sc.name, "description": sc.description, "ts_s": res.ts_s, "n_samples": res.n_samples,
        "burn_in_samples": res.burn_in_samples, "seed": args.seed, "mismatch": args.mismatch, "held_inputs": list(res.held_inputs),
        "params": {k: v for k, v in sc.params}, "topics": sorted(signals),
        "variance": {k: float(np.var(v)) for k, (_, v) in signals.items()},
    }
    if args.mcap:
        from recorders.mcap_log import write_signals  # adapter import only when the command runs

        summary["mcap"] = {"path": args.mcap, "messages": write_signals(args.mcap, signals, batch_size=args.batch,
                                                                         encoding=args.encoding)}
    if args.publish:
        from recorders.publisher import publish_signals

        with open_from_args(args) as session:
            pub = publish_signals(session, signals, speed=args.speed, batch_size=args.batch,
                                  wait_subscribers_s=args.wait_subscribers, match_grace_s=args.match_grace,
                                  what="cpa-stream simulate", encoding=args.encoding)
        summary["published"] = {"messages": pub.messages, "samples": pub.samples, "elapsed_s": pub.elapsed_s,
                                "unmatched_topics": list(pub.unmatched)}
        if pub.unmatched:
            print(f"cpa-stream simulate: warning: no subscriber matched {len(pub.unmatched)} of {len(signals)} "
                  f"topic(s) (e.g. {pub.unmatched[0]}): their messages went nowhere", file=sys.stderr)
    print(f"cpa-stream simulate: {sc.name}, {res.n_samples} samples x {len(signals)} topics"
          + (f", {summary['mcap']['messages']} messages -> {args.mcap}" if args.mcap else "")
          + (f", {summary['published']['messages']} messages published" if args.publish else ""), file=sys.stderr)
    print("cpa-stream simulate: topics " + ", ".join(sorted(signals)), file=sys.stderr)
    write_json(summary, args.json)
    return 0


if __name__ == "__main__":  # pragma: no cover
    from cpa_stream.cli.main import main

    sys.exit(main(["simulate", *sys.argv[1:]]))
