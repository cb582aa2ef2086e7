"""cpa-stream validate: Monte Carlo coverage and model-order studies (docs/methods.md, docs/formats.md).

Examples::

    cpa-stream validate coverage --scenario harris-example --n 50,100,200,500,1000 --mc 400 --reps 499 \\
        --order aic --seed 1 --json coverage.json --chunk-dir runs/cov-aic
    cpa-stream validate coverage --n 200 --mc 200 --reps 199 --model arma --methods normal,percentile,bc_percentile
    cpa-stream validate order --n 200,1000 --mc 400 --fixed 10,20 --arma 5,5 --json order.json
    cpa-stream validate panel --n 200,500,1000,2000 --mc 1000 --reps 499 --seed 1 --chunk-dir runs/panel --json panel.json

``validate panel`` runs every loop of the validation panel (``--loops`` picks some;
``validate coverage --scenario`` accepts every panel loop too) and prints one
table per loop; its JSON carries ``"recommended"``.

``--chunk-dir`` keeps every finished chunk of windows as JSON; rerunning the same
command continues where an interrupted run stopped (a different configuration in
the same directory is refused). ``--workers N`` runs the chunks on N local worker
processes, ``--scheduler tcp://host:8786`` on a Dask cluster; the document is the
same (docs/scaling.md#batch-work-on-a-dask-cluster). ``--save OUT.rrd`` writes coverage against ``N``
per method (timeline ``n``) to a Rerun recording; ``--plot DIR`` writes PNG
figures (needs matplotlib).
"""
from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from cpa_stream.assess.bootstrap import AssessmentConfig
from cpa_stream.errors import InvalidParameterError
from cpa_stream.assess.intervals import ALL_METHODS
from cpa_stream.validation import (
    ANALYTIC_METHODS,
    CoverageStudyConfig,
    WindowRecord,
    coverage_study,
    order_study,
)
from cpa_stream.cli.common import add_json_arg, progress, write_json
from cpa_stream.cli.options import add_batch_args, task_map_from_args

__all__ = ["add_parser", "run", "DirectoryStore", "PanelDirectoryStore", "parse_int_list", "format_coverage",
           "format_order", "format_panel", "format_model_choices"]

_DEFAULT_AR = "normal,bc_normal,percentile,bc_percentile,normal_method,delta"
_DEFAULT_ARMA = "normal,bc_normal,percentile,bc_percentile,normal_method"


def parse_int_list(text: str, name: str) -> tuple[int, ...]:
    """``"50,100"`` → ``(50, 100)``; anything else is a bad-input error naming ``name``."""
    try:
        vals = tuple(int(t) for t in str(text).split(",") if t.strip())
    except ValueError:
        vals = ()
    if not vals:
        raise InvalidParameterError(f"{name}: expected comma-separated integers, got {text!r}")
    return vals


def _order(text: str):
    return "aic" if text == "aic" else parse_int_list(text, "--order")[0]


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("validate", help="Monte Carlo coverage / model-order study (docs/methods.md)",
                              description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="study", required=True, metavar="STUDY")
    c = sub.add_parser("coverage", help="actual coverage of every interval method against the true ξ and τ_s")
    c.add_argument("--scenario", default="harris-example")
    c.add_argument("--n", default="50,100,200,500,1000", help="window lengths, comma-separated")
    c.add_argument("--mc", type=int, default=400, help="Monte Carlo windows per N (default 400)")
    c.add_argument("--reps", type=int, default=499, help="bootstrap replicates B (default 499)")
    c.add_argument("--order", default="aic", help="AR order: aic or an integer (default aic)")
    c.add_argument("--max-order", type=int, default=20)
    c.add_argument("--no-reselect", action="store_true", help="refit replicates at the window's AIC order")
    c.add_argument("--model", choices=("auto", "ar", "arma"), default="auto",
                   help="model class; auto chooses AR or ARMA per window by BIC (default auto)")
    c.add_argument("--arma-order", default="5,5", help="p,q of the ARMA route (default 5,5)")
    c.add_argument("--methods", default=None,
                   help=f"comma-separated: bootstrap {', '.join(ALL_METHODS)}; analytic {', '.join(ANALYTIC_METHODS)} "
                        f"(default {_DEFAULT_ARMA}; with --model ar: {_DEFAULT_AR})")
    c.add_argument("--profile-mc", type=int, default=50, help="windows per N for profile_likelihood (default 50)")
    c.add_argument("--nested-reps", type=int, default=25, help="inner draws for bootstrap_t (default 25)")
    c.add_argument("--b-grid", default=None, help="B' values for coverage vs B, e.g. 49,99,199,499 (each <= --reps)")
    c.add_argument("--level", type=float, default=0.95)
    c.add_argument("--draw", choices=("nonparametric", "parametric"), default="nonparametric")
    c.add_argument("--seed", type=int, default=0)
    c.add_argument("--chunk-dir", default=None, metavar="DIR", help="save/resume per-chunk JSON here")
    c.add_argument("--chunk-size", type=int, default=50, help="windows per chunk, one task each (default 50)")
    add_batch_args(c)
    _common(c)
    o = sub.add_parser("order", help="fixed vs AIC order: variance of ξ̂ and the order histogram")
    o.add_argument("--scenario", default="harris-example")
    o.add_argument("--n", default="50,100,200,500,1000")
    o.add_argument("--mc", type=int, default=400)
    o.add_argument("--fixed", default="10,20", help="fixed AR orders, comma-separated")
    o.add_argument("--max-order", type=int, default=20)
    o.add_argument("--arma", default=None, metavar="P,Q", help="also fit ARMA(P,Q)")
    o.add_argument("--arma-method", choices=("css", "ml"), default="css")
    o.add_argument("--seed", type=int, default=0)
    _common(o)
    _panel_parser(sub)
    return p


def _panel_parser(sub) -> None:
    from cpa_stream.validation.panel import PANEL_NAMES

    q = sub.add_parser("panel", help="every interval method on every panel loop and N (docs/validation.md)")
    q.add_argument("--loops", default=",".join(PANEL_NAMES), help="panel loops, comma-separated (default all)")
    q.add_argument("--n", default="200,500,1000,2000", help="window lengths, comma-separated")
    q.add_argument("--mc", type=int, default=200, help="Monte Carlo windows per loop and N (default 200)")
    q.add_argument("--reps", type=int, default=499, help="bootstrap replicates B (default 499)")
    q.add_argument("--methods", default="percentile,bc_percentile,basic,basic_log,bca",
                   help="same-replicate interval methods of the default route")
    q.add_argument("--kilian-methods", default=None,
                   help="interval methods from Kilian's bias-corrected bootstrap ('' for none; default "
                        "percentile,basic_log with --model ar, none otherwise: it is AR-only)")
    q.add_argument("--model", choices=("ar", "auto", "arma"), default="ar",
                   help="model class of every window (default ar, the route of the published panel tables; "
                        "auto chooses AR or ARMA per window by BIC, docs/methods-model-class.md)")
    q.add_argument("--choice-only", action="store_true",
                   help="only count the class model=auto chooses per window (no bootstrap); prints and writes "
                        "one row per loop and N")
    q.add_argument("--max-order", type=int, default=20)
    q.add_argument("--level", type=float, default=0.95)
    q.add_argument("--seed", type=int, default=0)
    q.add_argument("--chunk-dir", default=None, metavar="DIR", help="save/resume per-chunk JSON here (several "
                   "processes may share it, each with its own --loops)")
    q.add_argument("--chunk-size", type=int, default=50, help="windows per chunk, one task each (default 50)")
    add_batch_args(q)
    add_json_arg(q)
    q.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")


def _common(p: argparse.ArgumentParser) -> None:
    add_json_arg(p)
    p.add_argument("--save", metavar="OUT.rrd", default=None, help="write the results to a Rerun recording")
    p.add_argument("--plot", metavar="DIR", default=None, help="write PNG figures into DIR (matplotlib)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")


class DirectoryStore:
    """:class:`cpa_stream.validation.ChunkStore` on a directory: ``study.json`` + one JSON file per chunk."""

    def __init__(self, root: str | Path, study: dict):
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        head = self.root / "study.json"
        if head.exists():
            old = json.loads(head.read_text(encoding="utf-8"))
            if old != study:
                diff = sorted(k for k in set(old) | set(study) if old.get(k) != study.get(k))
                raise InvalidParameterError(
                    f"--chunk-dir: {self.root} holds a study with different settings ({', '.join(diff)}); "
                    "use another directory or the same settings to resume"
                )
        else:
            self._write(head, study)

    @staticmethod
    def _write(path: Path, obj) -> None:
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(obj, allow_nan=False), encoding="utf-8")
        os.replace(tmp, path)  # atomic: a killed run never leaves half a chunk

    def _path(self, n: int, start: int, stop: int) -> Path:
        return self.root / f"n{n}_{start:06d}-{stop:06d}.json"

    def load(self, n: int, start: int, stop: int):
        path = self._path(n, start, stop)
        if not path.exists():
            return None
        return [WindowRecord.from_dict(d) for d in json.loads(path.read_text(encoding="utf-8"))]

    def save(self, n: int, start: int, stop: int, records) -> None:
        self._write(self._path(n, start, stop), [r.to_dict() for r in records])


class PanelDirectoryStore(DirectoryStore):
    """:class:`cpa_stream.validation.panel_study.PanelStore` on a directory (plain-dict records)."""

    def _panel_path(self, loop: str, n: int, start: int, stop: int) -> Path:
        return self.root / f"{loop}_n{n}_{start:06d}-{stop:06d}.json"

    def load(self, loop: str, n: int, start: int, stop: int):  # type: ignore[override]
        path = self._panel_path(loop, n, start, stop)
        return json.loads(path.read_text(encoding="utf-8")) if path.exists() else None

    def save(self, loop: str, n: int, start: int, stop: int, records) -> None:  # type: ignore[override]
        self._write(self._panel_path(loop, n, start, stop), records)


def format_panel(doc: dict) -> str:
    """One table per loop and statistic: coverage ± MC, misses below/above, width, cost."""
    lines = []
    for loop, t in doc["truth"].items():
        lines.append(f"\n{loop}: true xi = {t['xi']:.6f}, tau_s = {t['settling_time']}, b = {t['delay_samples']}, "
                     f"innovations {t['innovations']}")
        for stat in ("xi", "settling_time"):
            lines.append(f"  {stat}: {'N':>5} {'method':<20}{'cover%':>7}{'±MC':>6}{'below%':>7}{'above%':>7}"
                         f"{'width':>10}{'ms/win':>8}{'failed':>7}")
            for c in doc["cells"]:
                if c["loop"] != loop or c["statistic"] != stat:
                    continue
                lines.append(f"  {'':{len(stat)}}  {c['N']:>5} {c['method']:<20}{_pct(c['coverage']):>7}{_pct(c['mc_se']):>6}"
                             f"{_pct(c['miss_below']):>7}{_pct(c['miss_above']):>7}{_num(c['mean_width'], '.4g'):>10}"
                             f"{c['cost_ms']:>8.1f}{c['n_failed']:>7}")
    if doc.get("model_class"):
        lines.append("\nmodel class (windows choosing ARMA of those assessed):")
        lines.extend(f"  {c['loop']:<24}N = {c['N']:>5}: {c['arma']:>5} / {c['windows'] - c['failed']}"
                     for c in doc["model_class"])
    rec = doc["recommended"]
    lines.append("\nrecommended: " + ", ".join(f"{s} {r['method']} ({r['cells_on_target']}/{r['cells']} cells on target)"
                                             for s, r in rec.items()))
    return "\n".join(lines)


def format_model_choices(doc: dict) -> str:
    """One line per loop and N of a ``validate panel --choice-only`` document."""
    lines = [f"{'loop':<24}{'N':>6}{'ARMA':>7}{'AR':>6}{'failed':>7}{'ARMA%':>7}{'AR p med':>9}{'dBIC med':>9}{'ms/choice':>10}"]
    for c in doc["model_class"]:
        ok = c["windows"] - c["failed"]
        lines.append(f"{c['loop']:<24}{c['N']:>6}{c['arma']:>7}{c['ar']:>6}{c['failed']:>7}"
                     f"{_pct(c['arma'] / ok if ok else None):>7}{_num(c['ar_order_median'], '.1f'):>9}"
                     f"{_num(c['bic_ar_minus_arma_median'], '.1f'):>9}{c['choice_cpu_ms_median']:>10.1f}")
    return "\n".join(lines)


def _run_panel(args) -> dict:
    from cpa_stream.validation.panel_study import PanelStudyConfig, panel_study

    names = lambda text: tuple(m.strip() for m in str(text).split(",") if m.strip())  # noqa: E731
    kilian = args.kilian_methods if args.kilian_methods is not None else ("percentile,basic_log" if args.model == "ar" else "")
    config = PanelStudyConfig(loops=names(args.loops), n_values=parse_int_list(args.n, "--n"), mc=args.mc,
                              reps=args.reps, methods=names(args.methods), kilian_methods=names(kilian),
                              max_order=args.max_order, level=args.level, seed=args.seed, model=args.model)
    if args.choice_only:
        from cpa_stream.validation.panel_model_class import panel_model_choices

        with task_map_from_args(args) as task_map:
            rows = panel_model_choices(config.loops, config.n_values, mc=config.mc, seed=config.seed,
                                       max_order=config.max_order, task_map=task_map)
        return {"config": {**config.to_dict(), "study": "panel-model-class"}, "model_class": rows}
    store = PanelDirectoryStore(args.chunk_dir, config.identity()) if args.chunk_dir else None
    with task_map_from_args(args) as task_map:
        return panel_study(config, chunk_size=args.chunk_size, store=store, progress=_progress(args),
                           task_map=task_map)


def _pct(x) -> str:
    return "—" if x is None or x != x else f"{100 * x:5.1f}"


def _num(x, spec: str = ".3f") -> str:
    return "—" if x is None else format(x, spec)


def format_coverage(doc: dict) -> str:
    """Human-readable tables of a ``validate coverage`` document (one block per N)."""
    lines = [f"scenario {doc['scenario']}: true xi = {doc['true']['xi']:.6f}, tau_s = {doc['true']['settling_time']}"]
    for n, d in doc["by_n"].items():
        t = d["truth"]
        q = t["quantiles"]
        lines.append(f"\nN = {n}: xi-hat mean {_num(t['mean'], '.4f')}  var {_num(t['var'], '.5f')}  sd {_num(t['se'], '.4f')}"
                     f"  quantiles {_num(q['0.025'])} / {_num(q['0.5'])} / {_num(q['0.975'])}  ({t['n']} windows, {t['n_invalid']} invalid, "
                     f"{d['elapsed_s']:.0f} s)")
        lines.append(f"  {'method':<20}{'cover%':>7}{'±MC':>6}{'pseudo%':>8}{'width':>8}{'bias est':>9}{'se est':>8}{'failed':>7}")
        for m, c in d["methods"].items():
            be = "—" if c["mean_bias_estimate"] is None else f"{c['mean_bias_estimate']:.4f}"
            se = "—" if c["mean_se_estimate"] is None else f"{c['mean_se_estimate']:.4f}"
            lines.append(f"  {m:<20}{_pct(c['coverage']):>7}{_pct(c['coverage_se']):>6}{_pct(c['coverage_pseudo_true']):>8}"
                         f"{_num(c['mean_width']):>8}{be:>9}{se:>8}{c['n_failed']:>7}")
        st = d["settling_time"]
        lines.append("  tau_s coverage %: " + ", ".join(f"{m} {_pct(c['coverage']).strip()}" for m, c in st["methods"].items()))
        for b, row in d["by_b"].items():
            lines.append(f"  B'={b:>5}: " + ", ".join(f"{m} {_pct(c['coverage']).strip()}" for m, c in row.items()))
    return "\n".join(lines)


def format_order(doc: dict) -> str:
    lines = [f"scenario {doc['scenario']}: true xi = {doc['true']['xi']:.6f}"]
    for n, d in doc["by_n"].items():
        lines.append(f"\nN = {n}  ({d['elapsed_s']:.1f} s)")
        lines.append(f"  {'model':<12}{'mean':>8}{'var':>10}{'2.5%':>8}{'50%':>8}{'97.5%':>8}{'pseudo':>8}{'invalid':>8}")
        for m, s in d["models"].items():
            q = s["quantiles"]
            ps = "—" if s["pseudo_true"] is None else f"{s['pseudo_true']:.3f}"
            lines.append(f"  {m:<12}{_num(s['mean']):>8}{_num(s['var'], '.5f'):>10}{_num(q['0.025']):>8}{_num(q['0.5']):>8}"
                         f"{_num(q['0.975']):>8}"
                         f"{ps:>8}{s['n_invalid']:>8}")
        lines.append("  AIC orders: " + ", ".join(f"{k}:{v}" for k, v in d["order_histogram"].items()))
    return "\n".join(lines)


def _coverage_config(args) -> CoverageStudyConfig:
    model = args.model
    names = [m.strip() for m in (args.methods or (_DEFAULT_AR if model == "ar" else _DEFAULT_ARMA)).split(",") if m.strip()]
    bad = [m for m in names if m not in ALL_METHODS and m not in ANALYTIC_METHODS]
    if bad or not names:
        raise InvalidParameterError(f"--methods: unknown method(s) {bad}; valid: {list(ALL_METHODS) + list(ANALYTIC_METHODS)}")
    boot = tuple(m for m in names if m in ALL_METHODS)
    if not boot:
        raise InvalidParameterError(f"--methods: expected at least one bootstrap method of {list(ALL_METHODS)}, got {names}")
    pq = parse_int_list(args.arma_order, "--arma-order")
    if len(pq) != 2:
        raise InvalidParameterError(f"--arma-order: expected P,Q, got {args.arma_order!r}")
    assessment = AssessmentConfig(
        reps=args.reps, order=_order(args.order), max_order=args.max_order, model=model, arma_order=pq,
        reselect_order=not args.no_reselect, level=args.level, methods=boot, nested_reps=args.nested_reps, draw=args.draw,
    )
    return CoverageStudyConfig(
        scenario=args.scenario, n_values=parse_int_list(args.n, "--n"), mc=args.mc, assessment=assessment,
        analytic=tuple(m for m in names if m in ("normal_method", "delta")),
        profile_windows=min(args.profile_mc, args.mc) if "profile_likelihood" in names else 0,
        b_grid=parse_int_list(args.b_grid, "--b-grid") if args.b_grid else (), seed=args.seed,
    )


def _progress(args):
    enabled = not args.no_progress
    return lambda items, total, label: progress(items, total, label, enabled=enabled)


def run(args: argparse.Namespace) -> int:
    if args.study == "panel":
        doc = _run_panel(args)
        write_json(doc, args.json)
        if args.json != "-":
            print(format_panel(doc) if "cells" in doc else format_model_choices(doc))
        return 0
    if args.study == "coverage":
        config = _coverage_config(args)
        store = DirectoryStore(args.chunk_dir, config.to_dict()) if args.chunk_dir else None
        with task_map_from_args(args) as task_map:
            doc = coverage_study(config, chunk_size=args.chunk_size, store=store, progress=_progress(args),
                                 task_map=task_map).to_dict()
        text = format_coverage(doc)
    else:
        arma = parse_int_list(args.arma, "--arma") if args.arma else None
        if arma is not None and len(arma) != 2:
            raise InvalidParameterError(f"--arma: expected P,Q, got {args.arma!r}")
        fixed = parse_int_list(args.fixed, "--fixed") if args.fixed else ()
        doc = order_study(args.scenario, n_values=parse_int_list(args.n, "--n"), mc=args.mc, fixed_orders=fixed,
                          max_order=args.max_order, arma_order=arma, arma_method=args.arma_method, seed=args.seed).to_dict()
        text = format_order(doc)
    write_json(doc, args.json)
    if args.json != "-":
        print(text)
    if args.save:
        write_recording(doc, args.study, args.save)
    if args.plot:
        write_plots(doc, args.study, args.plot)
    return 0


def _series(doc: dict, study: str) -> dict[str, tuple[list[int], list[float]]]:
    """Entity path → (N values, values): coverage and width per method (the paths
    ``recorders.blueprints.validation_tab`` draws), or var(ξ̂) per model."""
    out: dict[str, tuple[list[int], list[float]]] = {}

    def put(key: str, n: str, val) -> None:
        ns, vs = out.setdefault(key, ([], []))
        ns.append(int(n))
        vs.append(float("nan") if val is None else float(val))

    for n, d in doc["by_n"].items():
        if study == "coverage":
            for m, c in d["methods"].items():
                put(f"validation/coverage/{m}", n, c["coverage"])
                put(f"validation/width/{m}", n, c["mean_width"])
            put("validation/coverage/nominal", n, doc["config"]["level"])
        else:
            for m, s in d["models"].items():
                put(f"validation/order/var/{m}", n, s["var"])
    return out


def write_recording(doc: dict, study: str, path: str) -> None:
    """Coverage and width (or var(ξ̂)) against N per method on timeline ``n``, plus the JSON document."""
    import numpy as np
    import rerun as rr

    blueprint = None
    if study == "coverage":
        from recorders.blueprints import make_blueprint

        methods = list(next(iter(doc["by_n"].values()))["methods"])
        blueprint = make_blueprint([], validation_methods=methods, timeline="n")
    rec = rr.RecordingStream(f"cpa-stream-validate-{study}")
    rec.set_log_time_enabled(False)
    rec.save(path, default_blueprint=blueprint)
    for key, (ns, vs) in _series(doc, study).items():
        rec.send_columns(key, indexes=[rr.TimeColumn("n", sequence=np.asarray(ns))],
                         columns=rr.Scalars.columns(scalars=np.asarray(vs)))
    rec.log(f"validation/{study}/document", rr.TextDocument(json.dumps(doc, allow_nan=False), media_type="application/json"),
            static=True)
    rec.flush()


def write_plots(doc: dict, study: str, directory: str) -> list[Path]:
    """PNG figures: coverage vs N (with ±2 MC errors) and vs B', or var(ξ̂) vs N and the AIC order histogram."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:  # pragma: no cover - optional dependency
        raise InvalidParameterError("--plot: needs matplotlib (pip install cpa-stream[report])") from None
    out_dir = Path(directory)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    fig, ax = plt.subplots(figsize=(7, 4.5))
    ns = [int(n) for n in doc["by_n"]]
    if study == "coverage":
        for m in next(iter(doc["by_n"].values()))["methods"]:
            c = [doc["by_n"][str(n)]["methods"][m] for n in ns]
            cov = [float("nan") if x["coverage"] is None else x["coverage"] for x in c]
            ax.errorbar(ns, cov, yerr=[2 * (x["coverage_se"] or 0.0) for x in c], marker="o", label=m)
        ax.axhline(doc["config"]["level"], color="k", lw=0.8)
        ax.set(xscale="log", xlabel="N", ylabel="coverage of the true ξ", title=doc["scenario"])
    else:
        for m in next(iter(doc["by_n"].values()))["models"]:
            var = [doc["by_n"][str(n)]["models"][m]["var"] for n in ns]
            ax.plot(ns, [float("nan") if v is None else v for v in var], marker="o", label=m)
        ax.set(xscale="log", yscale="log", xlabel="N", ylabel="var(ξ̂)", title=doc["scenario"])
    ax.legend(fontsize=8)
    paths.append(out_dir / f"{study}_vs_n.png")
    fig.savefig(paths[-1], dpi=110, bbox_inches="tight")
    plt.close(fig)
    for n, d in doc["by_n"].items():
        extra = d.get("by_b") if study == "coverage" else {"hist": d["order_histogram"]}
        if not extra:
            continue
        fig, ax = plt.subplots(figsize=(6, 4))
        if study == "coverage":
            bs = [int(b) for b in extra]
            for m in next(iter(extra.values())):
                cov = [extra[str(b)][m]["coverage"] for b in bs]
                ax.plot(bs, [float("nan") if c is None else c for c in cov], marker="o", label=m)
            ax.axhline(doc["config"]["level"], color="k", lw=0.8)
            ax.set(xscale="log", xlabel="B", ylabel="coverage of the true ξ", title=f"N = {n}")
            ax.legend(fontsize=8)
        else:
            h = extra["hist"]
            ax.bar([int(k) for k in h], list(h.values()))
            ax.set(xlabel="AIC order", ylabel="windows", title=f"N = {n}")
        paths.append(out_dir / f"{study}_{'vs_b' if study == 'coverage' else 'orders'}_n{n}.png")
        fig.savefig(paths[-1], dpi=110, bbox_inches="tight")
        plt.close(fig)
    return paths
