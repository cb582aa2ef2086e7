"""``cpa-stream assess FILE``: batch assessment of CSV / whitespace / Parquet / MCAP data.

The file's samples go through the same :class:`~cpa_stream.stream.engine.Pipeline`
as ``watch`` and ``replay`` (inline, no window ever skipped), so a batch run and a
live run on the same samples with the same seed give the same windows, indices
and intervals.

Without ``--config`` one loop is assessed: its output column (``--column NAME`` or
1-based ``--column N``), sample time from the time column (``t``, ``Timestamp``, …
docs/formats.md#tabular-inputs) or ``--ts``. With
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

from cpa_stream.cli.common import add_json_arg, format_windows, write_json
from cpa_stream.cli.contract import EXIT_BAD_INPUT, finish
from cpa_stream.cli.losses import pipeline_losses, read_losses, topic_losses
from cpa_stream.cli.options import add_time_zone_arg
from cpa_stream.config import INTERVAL_METHODS, PipelineConfig, config_from_dict, load_config
from cpa_stream.config.limits import check_bounds
from cpa_stream.errors import ConfigError, DataFileError

log = logging.getLogger(__name__)


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("assess", help="batch assessment of a data file (CSV, whitespace, Parquet, MCAP)")
    p.add_argument("file", help="data file: .csv, .parquet, .mcap, or whitespace-separated text")
    src = p.add_argument_group("what to assess")
    src.add_argument("--config", help="loop configuration (TOML, keys in docs/formats.md); otherwise one loop from --column/--topic")
    src.add_argument("--column", help="output (PV) column: a name, or a 1-based number for header-less files")
    src.add_argument("--columns", help="comma-separated names for a header-less whitespace file")
    src.add_argument("--op-column", metavar="NAME", help="controller output (OP) column: validity and stiction checks")
    src.add_argument("--sp-column", metavar="NAME",
                     help="set-point (SP) column: the control error is assessed (docs/methods.md#set-point-and-mode)")
    src.add_argument("--mode-column", metavar="NAME",
                     help="mode column (0 manual, 1 automatic, 2 cascade, or words such as MAN, AUTO, CAS): "
                          "only controlling spans are assessed")
    src.add_argument("--topic", help="MCAP topic of the output y (default: the only .../y topic)")
    src.add_argument("--loop", help="loop name used in the output (default: the column/topic)")
    src.add_argument("--ts", type=float, default=None,
                     help="sample time [s] when the file has no time column ('t', 'Timestamp', … "
                          "docs/formats.md#tabular-inputs; a time column wins, a different --ts is an error)")
    src.add_argument("--rows", help="1-based inclusive row range A:B of a tabular file (e.g. 161:960)")
    add_time_zone_arg(src)
    m = p.add_argument_group("method (defaults as in a loop configuration's [defaults], docs/formats.md)")
    m.add_argument("--delay", type=int, help="Harris horizon b in samples, dead time + 1 (docs/methods.md); required without --config")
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


def _read_series(args: argparse.Namespace, losses: list[str]) -> tuple[str, dict, dict[str, str]]:
    """``(default loop name, {topic: (t, v)}, {signal: topic})`` from the input file (the roles only for a single
    loop from the command line); what the reading lost goes to ``losses``."""
    path = args.file
    if not Path(path).is_file():
        raise FileNotFoundError(f"no such data file: {path}")
    if path.lower().endswith(".mcap"):
        return _read_mcap(path, args, losses)
    return _read_tabular(path, args, losses)


def _read_mcap(path: str, args, losses: list[str]) -> tuple[str, dict, dict[str, str]]:
    from replay.mcap_log import load_signals
    from replay.topic_filter import resolve_topic

    if args.ts is not None:
        raise ConfigError("--ts: an MCAP log carries its own time stamps; give the sample time in --config (ts_s)")
    signals, report = load_signals(path)
    if report.damaged:
        print(f"cpa-stream assess: warning: {report.summary()}", file=sys.stderr)
    if not signals:
        raise DataFileError(f"{path}: no readable samples ({report.summary()})")
    losses += read_losses(report)
    series = {topic: (np.asarray(s.t), np.where(np.asarray(s.q if s.q is not None else 0) == 0, s.v, np.nan))
              for topic, s in signals.items()}
    if args.config:
        return "", series, {}
    topic = resolve_topic(args.topic, series, path) if args.topic else _only_y_topic(series, path)
    name = topic.split("/")[-2] if topic.count("/") >= 1 else topic
    roles = {"y": topic}
    if topic.endswith("/y"):                 # the loop's OP, SP and mode beside its PV, when the log has them
        roles.update({sig: topic[:-1] + sig for sig in ("u", "r", "mode") if topic[:-1] + sig in series})
    return args.loop or name, {key: series[key] for key in roles.values()}, roles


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


def _read_tabular(path: str, args, losses: list[str]) -> tuple[str, dict, dict[str, str]]:
    from replay.tabular import read_table

    cols = [c.strip() for c in args.columns.split(",")] if args.columns else None
    table = read_table(path, columns=cols, time_zone=args.time_zone)
    rows = _row_range(args.rows, table.n_rows)
    file_cfg = load_config(args.config) if args.config else None
    if table.t is not None:
        t = table.t[rows]
        _check_ts_against_t(args.ts, t, path, table.time_column)
        for note in table.notes():
            print(f"cpa-stream assess: warning: {note}", file=sys.stderr)
    else:
        t = np.arange(table.n_rows, dtype=float)[rows] * (args.ts or _rows_ts(file_cfg, args.config, path))
    if file_cfg is not None:
        cfg_topics = {tp for u in file_cfg.units for tp in u.signals.values()}
        for topic in sorted(cfg_topics & set(table.text_columns)):
            table.column(topic)                          # a configured column of text: the reason, exit 2
        _report_read(table, cfg_topics, losses)
        return "", {name: (t, col[rows]) for name, col in table.columns.items()}, {}
    if not args.column:
        raise ConfigError("--column: name the output (PV) column to assess, or give --config")
    name = f"col{args.column}" if args.column.isdigit() and f"col{args.column}" in table.columns else args.column
    series, roles = {name: (t, table.column(name)[rows])}, {"y": name}
    for signal, column in _extra_columns(args).items():
        key = f"col{column}" if column.isdigit() and f"col{column}" in table.columns else column
        series[key], roles[signal] = (t, table.column(key)[rows]), key
    _report_read(table, set(roles.values()), losses)
    return args.loop or name, series, roles


def _rows_ts(cfg: PipelineConfig | None, cfg_path: str | None, path: str) -> float:
    """The time between rows of a file without a time column: the loops' one ``ts_s`` (1 s without a config)."""
    if cfg is None:
        return 1.0
    steps = sorted({u.ts_s for u in cfg.units})
    if len(steps) > 1:
        raise ConfigError(f"{path} has no time column and the loops of {cfg_path} have different ts_s "
                          f"({', '.join(f'{x:g}' for x in steps)} s): give the row spacing with --ts")
    return steps[0] if steps else 1.0


def _report_read(table, used: set[str], losses: list[str]) -> None:
    """What reading lost in the columns the run uses: a warning each, and the phrases of the exit-3 line."""
    lost = table.losses(sorted(used))
    for phrase in lost:
        print(f"cpa-stream assess: warning: {phrase}", file=sys.stderr)
    losses += lost


def _extra_columns(args) -> dict[str, str]:
    """``{signal: column}`` of the OP, SP and mode columns named on the command line."""
    given = {"u": args.op_column, "r": args.sp_column, "mode": args.mode_column}
    return {k: str(v) for k, v in given.items() if v}


def _spacing(t: np.ndarray) -> float:
    return float(np.median(np.diff(t))) if len(t) > 1 else 1.0


def _check_ts_against_t(ts: float | None, t: np.ndarray, path: str, column: str | None = "t") -> None:
    """A time column is the time base; a ``--ts`` that disagrees with its spacing would turn samples into gaps."""
    if ts is None or len(t) < 2:
        return
    spacing = _spacing(t)
    if not np.isclose(ts, spacing, rtol=1e-6, atol=0.0):
        raise ConfigError(f"--ts {ts:g} s conflicts with the {column!r} column of {path} (spacing {spacing:g} s): "
                          f"the {column!r} column is the time base; drop --ts")


def _check_config_ts(cfg: PipelineConfig, series: dict, path: str) -> None:
    """A loop whose ``ts_s`` is not its PV's sample spacing would see gaps between every sample (or collisions)."""
    for unit in cfg.loops:
        t = series.get(unit.signals.get("y"), (None,))[0]
        if t is None or len(t) < 3:
            continue
        spacing = _spacing(np.asarray(t, float))
        if spacing > 0 and not np.isclose(spacing, unit.ts_s, rtol=0.01, atol=0.0):
            raise ConfigError(f"loop {unit.name!r}: ts_s = {unit.ts_s:g} s, but its PV {unit.signals['y']!r} in "
                              f"{path} is sampled every {spacing:g} s (median spacing): set ts_s = {spacing:g}")


def _single_loop_config(loop: str, roles: dict[str, str], t: np.ndarray, args, n: int) -> PipelineConfig:
    if args.delay is None:
        raise ConfigError("--delay: the Harris horizon b (samples of dead time + 1, docs/methods.md#harris-index) "
                          "is required")
    ts = _spacing(t) if args.ts is None else args.ts
    max_order = args.max_order or 20
    need = 2 * max_order + 2
    if n < need:
        raise DataFileError(f"{args.file}: {n} sample(s) of {loop!r}; one window needs at least {need} "
                            f"(2·max_order + 2 with max_order {max_order}): nothing assessed")
    if args.window and args.window > n:
        raise DataFileError(f"{args.file}: --window {args.window} is longer than the data ({n} samples of {loop!r}): "
                            f"no window fits; use --window {n} or less")
    window = args.window or n
    doc = {"defaults": {"window": window, "hop": args.hop or window, "backlog": "keep_all", **_overrides(args)},
           "loop": [{"name": loop, "ts_s": ts, "delay_samples": args.delay, "t0_s": float(t[0]), **roles}]}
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
    for u in [*units, *groups]:       # the command-line overrides pass the same bounds as the file
        check_bounds({"window": u.window, "reps": u.reps, "level": u.level,
                      "delay_samples": getattr(u, "delay_samples", None)}, f"{u.kind} {u.name!r} (with overrides)")
    return PipelineConfig(defaults=base, loops=units, groups=groups)


def _windowless(cfg: PipelineConfig, series: dict, results: list, losses: list[str]) -> int:
    """Loops that got no window although their data is there (shorter than the window); how many loops got one."""
    with_windows = 0
    for u in cfg.units:
        if any(r.loop == u.name for r in results):
            with_windows += 1
            continue
        key = u.signals.get("y") if u.kind == "loop" else next(iter(u.signals.values()))
        if key in series:
            n = len(series[key][0])
            losses.append(f"{u.name}: no window: the window ({u.window} samples) is longer than the data ({n} samples)"
                          if n < u.window else f"{u.name}: no window result (the events above say why)")
    return with_windows


def _refused(results: list) -> dict[str, tuple[int, str]]:
    out: dict[str, tuple[int, str]] = {}
    for r in results:
        why = r.refusal
        if why:
            n, first = out.get(r.loop, (0, why))
            out[r.loop] = (n + 1, first)
    return out


def run(args: argparse.Namespace) -> int:
    from cpa_stream.stream.engine import Pipeline
    from cpa_stream.stream.records import loop_record

    losses: list[str] = []
    loop, series, roles = _read_series(args, losses)
    if args.config:
        cfg = _file_config(args)
        _check_config_ts(cfg, series, args.file)
        losses += topic_losses(cfg, series, args.file)
    else:
        t, v = series[roles["y"]]
        cfg = _single_loop_config(loop, roles, t, args, len(v))
    results, events = [], []
    with Pipeline(cfg, on_result=results.append, on_event=events.append, mode="inline") as pipe:
        for topic, (t, v) in series.items():
            pipe.feed(topic, (t, v))
    by_loop = {u.name: [r for r in results if r.loop == u.name] for u in cfg.loops}
    reports = [loop_record(name, res) for name, res in by_loop.items()]
    for ev in events:
        if ev.kind not in ("unknown_topic",):
            print(f"cpa-stream assess: {ev.kind}: {ev.message}", file=sys.stderr)
    if not _windowless(cfg, series, results, losses):
        print(f"cpa-stream assess: error: no window assessed: {'; '.join(losses)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    losses += pipeline_losses(pipe.stats(), refused=_refused(results))
    if not args.quiet and args.json != "-":
        for rep in reports:
            print(format_windows(rep["loop"], rep["windows"]))
    if args.save:
        _save(args.save, reports, cfg, series, args.alarm_xi)
    write_json({"loops": reports}, args.json)
    return finish("assess", losses)


def _save(path: str, reports: list[dict], cfg: PipelineConfig, series: dict, alarm_xi: float | None) -> None:
    """Recording of a batch run: window history, the loops' signals, flags as events, the plant ranking."""
    from recorders.rerun_sink import RecordingTarget, open_loop_sink

    sink = open_loop_sink(RecordingTarget(save=path), "cpa-stream-assess", [r["loop"] for r in reports],
                          alarm_xi=alarm_xi, signals={u.name: set(u.signals) for u in cfg.loops})
    for unit in cfg.loops:
        for signal, topic in unit.signals.items():
            if topic in series:
                sink.log_signal(unit.name, signal, *series[topic])
    latest = {}
    for rep in reports:
        sink.log_windows(rep["loop"], rep["windows"])   # flags become events at each window's end
        assessed = [w for w in rep["windows"] if w.get("harris")]
        latest[rep["loop"]] = assessed[-1] if assessed else None
    last = max((w["end_s"] for rep in reports for w in rep["windows"]), default=None)
    sink.log_summary(latest, plant_time_s=last, reopen=True)
    sink.close()
