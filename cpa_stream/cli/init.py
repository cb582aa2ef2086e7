"""cpa-stream init: a loop configuration stub from the data itself (``cpa-stream init LOG.mcap > loops.toml``).

Signals are grouped into loops by name: MCAP topics ``<prefix>/<area>/<loop>/<signal>``
(signals ``y``, ``u``, ``r``, ``mode``, …), table columns ``<tag>.<PV|OP|SP|MODE>``
(also ``_`` or ``/`` before the suffix; a column without a suffix is a loop's PV).
The sample time comes from the time stamps; the Harris horizon is estimated from
OP→PV cross-correlation where the OP moves allow it (docs/methods.md#set-point-and-mode),
and is otherwise written as 1 with the reason, for you to set.

Examples::

    cpa-stream init plant.mcap > loops.toml
    cpa-stream init export.csv > loops.toml && cpa-stream assess export.csv --config loops.toml
"""
from __future__ import annotations

import argparse
import re
import sys

import numpy as np

from cpa_stream.cli.options import add_time_zone_arg

__all__ = ["add_parser", "run", "group_signals"]

#: table-column suffix -> signal name of docs/formats.md#loop-table
SUFFIXES = {"pv": "y", "meas": "y", "y": "y", "op": "u", "out": "u", "mv": "u", "u": "u",
            "sp": "r", "sv": "r", "r": "r", "mode": "mode", "md": "mode"}
_SPLIT = re.compile(r"^(?P<tag>.+?)[._/ ](?P<suffix>[A-Za-z]+)$")


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("init", help="write a loop configuration stub from a log or a data file",
                              description=__doc__.splitlines()[0])
    p.add_argument("file", metavar="LOG.mcap|FILE", help="MCAP log, or a CSV / whitespace / Parquet file")
    p.add_argument("--window", type=int, default=1000, help="samples per window (default 1000, less for short data)")
    add_time_zone_arg(p)
    return p


def group_signals(names, mcap: bool) -> dict[str, dict[str, str]]:
    """``{loop: {signal: topic-or-column}}`` from topic or column names (module docstring)."""
    from cpa_stream.config.names import name_problem
    from cpa_stream.errors import PayloadError
    from cpa_stream.payload import parse_topic

    loops: dict[str, dict[str, str]] = {}
    for name in names:
        if mcap:
            try:
                tp = parse_topic(name)
            except PayloadError:
                continue
            loop, signal = tp.loop, tp.signal
        else:
            m = _SPLIT.match(name)
            loop, signal = (m["tag"], SUFFIXES[m["suffix"].lower()]) if m and m["suffix"].lower() in SUFFIXES \
                else (name, "y")
        loop = re.sub(r"[^A-Za-z0-9_.:-]", "_", loop)
        if name_problem(loop) is None:
            loops.setdefault(loop, {}).setdefault(signal, name)
    return {k: v for k, v in loops.items() if "y" in v}


def _longest_finite_run(pv: np.ndarray, op: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The longest stretch where both PV and OP are finite (missing cells of an export break it)."""
    ok = np.r_[False, np.isfinite(pv) & np.isfinite(op), False]
    edges = np.flatnonzero(np.diff(ok.astype(np.int8)))
    if edges.size == 0:
        return pv[:0], op[:0]
    starts, ends = edges[::2], edges[1::2]
    k = int(np.argmax(ends - starts))
    return pv[starts[k]:ends[k]], op[starts[k]:ends[k]]


def _horizon(inv_by_name, sig: dict[str, str], ts_s: float) -> tuple[int, str]:
    from cpa_stream.diagnostics.deadtime import estimate_dead_time

    if "u" not in sig:
        return 1, "no OP signal to estimate the dead time from: set delay_samples (or dead_time_s)"
    pv, op = inv_by_name[sig["y"]].values, inv_by_name[sig["u"]].values
    n = min(pv.size, op.size)
    pv, op = _longest_finite_run(pv[:n], op[:n])     # the estimate needs an unbroken stretch of both
    try:
        est = estimate_dead_time(op, pv, ts_s=ts_s, seed=0)
    except Exception as exc:  # noqa: BLE001 - any failure only means: no estimate, say why
        return 1, f"dead time not estimable ({exc}): set delay_samples"
    if not est.estimable:
        return 1, f"dead time not estimable ({est.reason}): set delay_samples"
    lo, hi = est.interval
    return int(est.delay_samples), f"estimated from OP->PV cross-correlation, 95 % interval [{lo}, {hi}]"


def run(args: argparse.Namespace) -> int:
    from replay.inventory import inventory

    inv = inventory(args.file, time_zone=args.time_zone)
    by_name = {s.name: s for s in inv.signals}
    # a signal that never moves (an unused dither, a fixed set-point column) carries nothing: left out, said so
    still = {name for name, info in by_name.items() if info.values.size and np.ptp(info.values) == 0}
    loops = {loop: {k: v for k, v in sig.items() if k == "y" or v not in still}
             for loop, sig in group_signals(by_name, inv.format == "mcap").items()}
    for sig in loops.values():
        if "eps" in sig and not {"ud", "rd"} & set(sig):
            del sig["eps"]                  # a prediction error is correlated with a dither, and there is none
    if not loops:
        print(f"cpa-stream init: error: {args.file}: no loop found (no topic <prefix>/<area>/<loop>/y and no column); "
              f"signals: {', '.join(by_name) or 'none'}", file=sys.stderr)
        return 2
    n = min(by_name[sig["y"]].samples for sig in loops.values())
    window = max(42, min(args.window, n))
    out = [f"# loop configuration for {args.file} (cpa-stream init); keys: docs/formats.md#loop-configuration",
           "[defaults]", f"window = {window}", f"hop = {max(1, window // 4)}", "reps = 1000", ""]
    for loop, sig in sorted(loops.items()):
        ts = by_name[sig["y"]].ts_s or 1.0
        b, why = _horizon(by_name, sig, ts)
        out += ["[[loop]]", f'name = "{loop}"', f"ts_s = {ts:g}", f"delay_samples = {b}   # {why}"]
        t0 = by_name[sig["y"]].t_first
        if t0 is not None:
            out.append(f"t0_s = {t0!r}")
        out += [f'{k} = "{v}"' for k, v in sorted(sig.items())] + [""]
    print("\n".join(out))
    if still:
        print(f"cpa-stream init: left out {len(still)} constant signal(s): {', '.join(sorted(still))}", file=sys.stderr)
    print(f"cpa-stream init: {len(loops)} loop(s) from {len(by_name)} signal(s) of {args.file}", file=sys.stderr)
    return 0
