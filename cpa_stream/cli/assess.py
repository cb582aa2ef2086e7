"""``cpa-stream assess FILE``: batch assessment of CSV / whitespace / Parquet / MCAP data.

The file's samples go through the same :class:`~cpa_stream.pipeline.engine.Pipeline`
as ``watch`` and ``replay`` (inline, no window ever skipped), so a batch run and a
live run on the same samples with the same seed give the same windows, indices
and intervals.

Without ``--config`` one loop is assessed: its output column (``--column NAME`` or
1-based ``--column N``), sample time from the ``t`` column or ``--ts``. With
``--config LOOPS.toml`` every configured loop is assessed, its tags looked up as
MCAP topics or as column names equal to the topic strings.
"""
from __future__ import annotations

import argparse
import logging
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..config import INTERVAL_METHODS, PipelineConfig, config_from_dict, load_config
from ..errors import ConfigError, DataFileError
from .common import add_json_arg, format_windows, write_json

log = logging.getLogger(__name__)


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("assess", help="batch assessment of a data file (CSV, whitespace, Parquet, MCAP)")
    p.add_argument("file", help="data file: .csv, .parquet, .mcap, or whitespace-separated text")
    src = p.add_argument_group("what to assess")
    src.add_argument("--config", help="DESIGN §2 loop configuration (TOML); otherwise one loop from --column/--topic")
    src.add_argument("--column", help="output (PV) column: a name, or a 1-based number for header-less files")
    src.add_argument("--columns", help="comma-separated names for a header-less whitespace file")
    src.add_argument("--topic", help="MCAP topic of the output y (default: the only .../y topic)")
    src.add_argument("--loop", help="loop name used in the output (default: the column/topic)")
    src.add_argument("--ts", type=float, default=None, help="sample time [s] when the file has no 't' column")
    src.add_argument("--rows", help="1-based inclusive row range A:B of a tabular file (e.g. 161:960)")
    m = p.add_argument_group("method (defaults as DESIGN §2)")
    m.add_argument("--delay", type=int, help="Harris horizon b in samples, dead time + 1 (SPEC §0); required without --config")
    m.add_argument("--window", type=int, help="samples per window (default: the whole series)")
    m.add_argument("--hop", type=int, help="samples between window starts (default: the window)")
    m.add_argument("--reps", type=int, help="bootstrap replicates (default 1000)")
    m.add_argument("--order", help="AR order, or 'aic' (default)")
    m.add_argument("--max-order", type=int, help="largest AIC order (default 20)")
    m.add_argument("--model", choices=["auto", "ar", "arma"],
                   help="time-series model class; auto chooses AR or ARMA per window by BIC (default auto)")
    m.add_argument("--methods", help=f"comma-separated interval methods from {', '.join(INTERVAL_METHODS)}")
    m.add_argument("--level", type=float, help="interval level (default 0.95)")
    m.add_argument("--seed", type=int, help="base seed (default 0)")
    m.add_argument("--threshold", type=float, help="settling threshold ε_s (default 0.3)")
    m.add_argument("--difference", choices=["never", "auto", "always"], help="differencing of non-stationary windows")
    m.add_argument("--stationarity", choices=["adf_kpss", "off"], help="per-window stationarity test")
    add_json_arg(p)
    p.add_argument("--save", metavar="OUT.rrd", help="also write a Rerun recording of the results (and the signals)")
    p.add_argument("--alarm-xi", type=float, default=2.0,
                   help="Harris-index alarm line and ranking threshold in the recording (default 2, i.e. η = 0.5)")
    p.add_argument("--quiet", action="store_true", help="no table on stdout")
    return p


def _overrides(args: argparse.Namespace) -> dict:
    out = {k: getattr(args, a) for k, a in (
        ("reps", "reps"), ("max_order", "max_order"), ("model", "model"), ("level", "level"), ("seed", "seed"),
        ("threshold", "threshold"), ("difference", "difference"), ("stationarity", "stationarity"),
    ) if getattr(args, a) is not None}
    if args.order is not None:
        out["order"] = "aic" if args.order == "aic" else _int(args.order, "--order")
    if args.methods:
        out["methods"] = tuple(m.strip() for m in args.methods.split(",") if m.strip())
        unknown = sorted(set(out["methods"]) - set(INTERVAL_METHODS))
        if unknown:
            raise ConfigError(f"--methods: unknown {', '.join(unknown)}; valid: {', '.join(INTERVAL_METHODS)}")
    return out


def _int(text: str, name: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise ConfigError(f"{name}: expected an integer or 'aic', got {text!r}") from None


def _read_series(args: argparse.Namespace) -> tuple[str, dict[str, tuple[np.ndarray, np.ndarray]]]:
    """``(default loop name, {topic: (t, v)})`` from the input file."""
    path = args.file
    if not Path(path).is_file():
        raise FileNotFoundError(f"no such data file: {path}")
    if path.lower().endswith(".mcap"):
        return _read_mcap(path, args)
    return _read_tabular(path, args)


def _read_mcap(path: str, args) -> tuple[str, dict]:
    from replay.mcap_log import load_signals

    signals, report = load_signals(path)
    if report.malformed or report.stopped_early:
        print(f"cpa-stream assess: warning: {report.summary()}", file=sys.stderr)
    if not signals:
        raise DataFileError(f"{path}: no readable samples ({report.summary()})")
    series = {topic: (np.asarray(s.t), np.where(np.asarray(s.q if s.q is not None else 0) == 0, s.v, np.nan))
              for topic, s in signals.items()}
    if args.config:
        return "", series
    topic = args.topic or _only_y_topic(series, path)
    if topic not in series:
        raise DataFileError(f"{path}: no topic {topic!r}; topics: {', '.join(sorted(series))}")
    name = topic.split("/")[-2] if topic.count("/") >= 1 else topic
    return args.loop or name, {topic: series[topic]}


def _only_y_topic(series: dict, path: str) -> str:
    ys = sorted(t for t in series if t.endswith("/y"))
    if len(ys) != 1:
        raise DataFileError(f"{path}: {len(ys)} '.../y' topics ({', '.join(ys) or 'none'}); choose one with --topic")
    return ys[0]


def _row_range(text: str | None, n: int) -> slice:
    if not text:
        return slice(0, n)
    try:
        a, b = (int(x) if x else None for x in text.split(":"))
    except ValueError:
        raise ConfigError(f"--rows: expected A:B (1-based, inclusive), got {text!r}") from None
    a = 1 if a is None else a
    b = n if b is None else b
    if not 1 <= a <= b <= n:
        raise ConfigError(f"--rows: {text!r} is outside 1..{n}")
    return slice(a - 1, b)


def _read_tabular(path: str, args) -> tuple[str, dict]:
    from ..adapters.tabular import read_table

    cols = [c.strip() for c in args.columns.split(",")] if args.columns else None
    table = read_table(path, columns=cols)
    rows = _row_range(args.rows, table.n_rows)
    if table.t is not None:
        t = table.t[rows]
    else:
        t = np.arange(table.n_rows, dtype=float)[rows] * (args.ts or 1.0)
    if args.config:
        return "", {name: (t, col[rows]) for name, col in table.columns.items()}
    if not args.column:
        raise ConfigError("--column: name the output (PV) column to assess, or give --config")
    name = f"col{args.column}" if args.column.isdigit() and f"col{args.column}" in table.columns else args.column
    return args.loop or name, {name: (t, table.column(name)[rows])}


def _single_loop_config(loop: str, topic: str, t: np.ndarray, args, n: int) -> PipelineConfig:
    if args.delay is None:
        raise ConfigError("--delay: the Harris horizon b (samples of dead time + 1, SPEC §0) is required")
    ts = args.ts if args.ts is not None else (float(np.median(np.diff(t))) if len(t) > 1 else 1.0)
    window = args.window or n
    doc = {"defaults": {"window": window, "hop": args.hop or window, "backlog": "keep_all", **_overrides(args)},
           "loop": [{"name": loop, "ts_s": ts, "delay_samples": args.delay, "y": topic, "t0_s": float(t[0])}]}
    return config_from_dict(doc)


def _file_config(args) -> PipelineConfig:
    cfg = load_config(args.config)
    over = _overrides(args)
    if args.window:
        over["window"] = args.window
        over["hop"] = args.hop or args.window
    elif args.hop:
        over["hop"] = args.hop
    if args.delay is not None:
        over["delay_samples"] = args.delay
    base = replace(cfg.defaults, backlog="keep_all")
    units = [replace(u, backlog="keep_all", **{k: v for k, v in over.items()}) for u in cfg.loops]
    groups = [replace(g, backlog="keep_all", **{k: v for k, v in over.items() if k != "delay_samples"})
              for g in cfg.groups]
    return PipelineConfig(defaults=base, loops=units, groups=groups)


def run(args: argparse.Namespace) -> int:
    from ..pipeline.engine import Pipeline
    from ..report import loop_report

    loop, series = _read_series(args)
    if args.config:
        cfg = _file_config(args)
    else:
        (topic, (t, v)), = series.items()
        cfg = _single_loop_config(loop, topic, t, args, len(v))
    results, events = [], []
    with Pipeline(cfg, on_result=results.append, on_event=events.append, mode="inline") as pipe:
        for topic, (t, v) in series.items():
            pipe.feed(topic, (t, v))
    by_loop = {u.name: [r for r in results if r.loop == u.name] for u in cfg.loops}
    reports = [loop_report(name, res) for name, res in by_loop.items()]
    for ev in events:
        if ev.kind not in ("unknown_topic",):
            print(f"cpa-stream assess: {ev.kind}: {ev.message}", file=sys.stderr)
    if not args.quiet and args.json != "-":
        for rep in reports:
            print(format_windows(rep["loop"], rep["windows"]))
    if args.save:
        _save(args.save, reports, cfg, series, args.alarm_xi)
    write_json(reports[0] if len(reports) == 1 else reports, args.json)
    return 0


def _save(path: str, reports: list[dict], cfg: PipelineConfig, series: dict, alarm_xi: float | None) -> None:
    """Recording of a batch run: window history, the loops' signals, flags as events, the plant ranking."""
    from recorders.rerun_sink import RerunSink, make_blueprint, open_recording

    ns = argparse.Namespace(save=path)
    loops = [r["loop"] for r in reports]
    rec = open_recording(ns, "cpa-stream-assess", blueprint=make_blueprint(loops, alarm_xi=alarm_xi))
    sink = RerunSink(rec, alarm_xi=alarm_xi)
    for unit in cfg.loops:
        for signal, topic in unit.signals.items():
            if topic in series:
                sink.log_signal(unit.name, signal, *series[topic])
    latest = {}
    for rep in reports:
        sink.log_windows(rep["loop"], rep["windows"])
        assessed = [w for w in rep["windows"] if w.get("harris")]
        latest[rep["loop"]] = assessed[-1] if assessed else None
        for k, w in enumerate(rep["windows"]):
            for flag in w.get("flags") or []:
                sink.log_event(f"{rep['loop']} window {k}: {flag}", level="warning", window=k, plant_time_s=w["end_s"])
    last = max((w["end_s"] for rep in reports for w in rep["windows"]), default=None)
    sink.log_summary(latest, plant_time_s=last)
    sink.close()
