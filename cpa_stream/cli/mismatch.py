"""cpa-stream mismatch: find where model and measurement disagree, name the effect, correct the model, show the gap shrink.

Example::

    cpa-stream mismatch --model examples/siso_imc_model.toml --data run.mcap --json - --report out.md --out-model fixed.toml

Data (docs/formats.md#mcap-logs, docs/formats.md#tabular-inputs): an MCAP log (topics ``…/<tag>/<signal>``: ``<output>/y``,
``<output>/rd``, ``<output>/eps``, ``<input>/u``, ``<input>/ud``; a SISO log with a
single tag carrying every signal, as ``simulate`` writes it, is accepted too) or a table (CSV / whitespace / Parquet)
with columns ``<output>``, ``<input>``, ``ud:<input>``, ``rd:<output>``,
``eps:<output>`` and optionally ``t``. ``u`` is the total manipulated variable,
dither included; ``eps`` is recomputed as ``y − Ĝu`` when absent.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from cpa_stream.errors import DataFileError, InvalidParameterError
from cpa_stream.config.model_file import ProcessModel, load_model, write_model
from cpa_stream.mismatch.workflow import WorkflowData, prediction_error, run_workflow
from cpa_stream.cli.common import add_json_arg, write_json

__all__ = ["add_parser", "run", "load_data"]


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("mismatch", help="find / name / add / shrink model-plant mismatch (docs/methods.md)",
                              description=__doc__.splitlines()[0])
    p.add_argument("--model", required=True, metavar="MODEL.toml", help="process model file (TOML, docs/formats.md)")
    p.add_argument("--data", required=True, metavar="LOG.mcap|FILE", help="measured closed-loop data with dither")
    p.add_argument("--holdout", type=float, default=0.3, metavar="FRACTION", help="fraction kept for the before/after check (default 0.3)")
    p.add_argument("--report", metavar="OUT.md", default=None, help="write a markdown report with PNG plots (needs matplotlib)")
    p.add_argument("--out-model", metavar="CORRECTED.toml", default=None, help="write the corrected model file")
    p.add_argument("--max-iter", type=int, default=3, metavar="K", help="rounds of find → name → add (default 3)")
    p.add_argument("--seed", type=int, default=0,
                   help="bootstrap seed (default 0: the same data give the same intervals on every run; printed)")
    p.add_argument("--reps", type=int, default=200, help="bootstrap replicates (default 200)")
    p.add_argument("--level", type=float, default=0.95, help="family-wise level / interval level (default 0.95)")
    p.add_argument("--n-coef", type=int, default=None, help="coefficients of θ̂ (default: from the model's settling time)")
    p.add_argument("--prefix", default=None, help="only MCAP topics under this key prefix")
    p.add_argument("--save", metavar="OUT.rrd", default=None, help="write a Rerun recording (mismatch/... entities, docs/formats.md)")
    add_json_arg(p)
    return p


def _mcap_columns(path: str, pm: ProcessModel, prefix: str | None) -> tuple[dict, np.ndarray]:
    from replay.mcap_log import load_signals

    sig, report = load_signals(path, f"{prefix}/**" if prefix else None)
    if report.damaged:             # a skipped chunk is a hole the identification cannot see
        raise DataFileError(f"{path}: {report.summary()}; the workflow needs a complete log")
    siso = pm.shape == (1, 1)

    def find(tag: str, signal: str, required: bool):
        hits = [t for t in sig if t.endswith(f"/{tag}/{signal}")]
        if not hits and siso:      # one tag for the whole loop (``simulate``: ``…/<loop>/y``, ``…/<loop>/u``)
            hits = [t for t in sig if t.rpartition("/")[2] == signal]
        if len(hits) > 1:
            raise DataFileError(f"{path}: several topics for {tag}/{signal}: {hits}; narrow them with --prefix")
        if not hits:
            if required:
                raise DataFileError(f"{path}: no topic …/{tag}/{signal}; topics: {sorted(sig)[:12]}")
            return None
        s = sig[hits[0]]
        if not s.good.all():
            raise DataFileError(f"{hits[0]}: {int((~s.good).sum())} bad-quality sample(s); the workflow needs gap-free data")
        return s

    cols, times = {}, None
    for names, signals in ((pm.outputs, (("y", True), ("rd", False), ("eps", False))), (pm.inputs, (("u", True), ("ud", False)))):
        for tag in names:
            for signal, req in signals:
                s = find(tag, signal, req)
                if s is None:
                    continue
                if times is None:
                    times = np.asarray(s.t, float)
                elif len(s) != times.size or np.max(np.abs(np.asarray(s.t) - times)) > pm.ts_s / 2:
                    raise DataFileError(f"{path}: {tag}/{signal} is not on the same time grid as the other signals")
                cols[(signal, tag)] = np.asarray(s.v, float)
    return cols, times


def _table_columns(path: str, pm: ProcessModel) -> tuple[dict, np.ndarray | None]:
    from replay.tabular import read_table

    tab = read_table(path)
    cols = {}
    for o in pm.outputs:
        cols[("y", o)] = tab.column(o)
        for sig in ("rd", "eps"):
            if f"{sig}:{o}" in tab.columns:
                cols[(sig, o)] = tab.columns[f"{sig}:{o}"]
    for inp in pm.inputs:
        cols[("u", inp)] = tab.column(inp)
        if f"ud:{inp}" in tab.columns:
            cols[("ud", inp)] = tab.columns[f"ud:{inp}"]
    return cols, tab.t


def load_data(path: str, pm: ProcessModel, *, prefix: str | None = None) -> WorkflowData:
    """Read ``path`` (MCAP or table) into :class:`WorkflowData` with the model file's tag names."""
    if not Path(path).is_file():
        raise FileNotFoundError(f"no such data file: {path}")
    cols, t = _mcap_columns(path, pm, prefix) if path.lower().endswith(".mcap") else _table_columns(path, pm)
    if t is not None and t.size > 1:
        ts = float(np.median(np.diff(t)))
        if abs(ts - pm.ts_s) > 1e-6 * pm.ts_s + 1e-9:
            raise DataFileError(f"{path}: samples are {ts:g} s apart, but the model's ts_s is {pm.ts_s:g} s")

    def stack(sig, names):
        if not any((sig, n) in cols for n in names):
            return None
        missing = [n for n in names if (sig, n) not in cols]
        if missing and sig in ("eps",):
            return None  # eps is recomputed unless every output has it
        return np.stack([cols.get((sig, n), np.zeros_like(cols[("y", pm.outputs[0])])) for n in names])

    return WorkflowData.from_arrays(stack("y", pm.outputs), stack("u", pm.inputs), ud=stack("ud", pm.inputs),
                                    rd=stack("rd", pm.outputs), eps=stack("eps", pm.outputs), ts_s=pm.ts_s,
                                    t0_s=float(t[0]) if t is not None and t.size else 0.0)


def _check(args) -> None:
    if not 0 <= args.holdout < 0.9:
        raise InvalidParameterError(f"--holdout: expected a fraction in [0, 0.9), got {args.holdout}")
    if args.max_iter < 1:
        raise InvalidParameterError(f"--max-iter: expected an integer >= 1, got {args.max_iter}")
    if args.reps < 20:
        raise InvalidParameterError(f"--reps: expected at least 20 bootstrap replicates, got {args.reps}")


def _print_summary(result) -> None:
    for f in result.findings:
        if f.status == "none":
            continue
        texts = [e.text for e in f.effects] or [f.note]
        print(f"{result.original_model.label(f.i, f.j)} [{f.status}]: " + "; ".join(texts), file=sys.stderr)
    if result.gap is not None:
        red = ", ".join(f"{o} {v:.1%}" for o, v in zip(result.original_model.outputs, result.gap.variance_reduction))
        print(f"held-out eps variance reduction: {red}; dither test after correction "
              + ("passes" if result.gap.closed else "still rejects"), file=sys.stderr)
    for why in result.refused:
        print(f"refused: {why}", file=sys.stderr)
    print(f"stopped: {result.stopped} after {len(result.iterations)} round(s)", file=sys.stderr)


def run(args: argparse.Namespace) -> int:
    _check(args)
    pm = load_model(args.model)
    data = load_data(args.data, pm, prefix=args.prefix)
    say = lambda m: print(f"cpa-stream mismatch: {m}", file=sys.stderr)  # noqa: E731
    say(f"bootstrap seed {args.seed} (--seed to change it)")
    result = run_workflow(pm, data, holdout=args.holdout, max_iter=args.max_iter, n_coef=args.n_coef, n_boot=args.reps,
                          level=args.level, seed=args.seed, progress=say)
    _print_summary(result)
    eps_b = eps_a = t_h = None
    if result.gap is not None:
        split = data.n - result.gap.n_samples
        e0 = data.eps - data.eps.mean(axis=1, keepdims=True) if data.eps is not None else prediction_error(pm.tf_matrix(), data.y, data.u)
        eps_b, eps_a = e0[:, split:], prediction_error(result.corrected_model.tf_matrix(), data.y, data.u)[:, split:]
        t_h = data.t0_s + data.ts_s * np.arange(split, data.n)
    if args.out_model:
        write_model(result.corrected_model, args.out_model, header=f"corrected by cpa-stream mismatch from {args.model}")
    if args.report:
        from recorders.report import write_report

        write_report(result, args.report, eps_before=eps_b, eps_after=eps_a, t_s=t_h)
    if args.save:
        from recorders.mismatch_sink import MismatchSink
        from recorders.rerun_sink import RecordingTarget, make_blueprint, open_recording

        pairs = [(pm.outputs[i], pm.inputs[j]) for i in range(len(pm.outputs)) for j in range(len(pm.inputs))]
        rec = open_recording(RecordingTarget(save=args.save), "cpa-stream-mismatch",
                             blueprint=make_blueprint([], mismatch_pairs=pairs))
        sink = MismatchSink(rec)
        sink.log_workflow(result, eps_before=eps_b, eps_after=eps_a, t_s=t_h)
        sink.close()
    write_json(result.to_json(), args.json)
    return 0


if __name__ == "__main__":  # pragma: no cover
    from cpa_stream.cli.main import main

    sys.exit(main(["mismatch", *sys.argv[1:]]))
