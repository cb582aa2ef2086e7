"""The full Monte Carlo validation behind docs/validation.md (docs/methods.md#monte-carlo-validation), printed as tables with run times.

Parts (each a `cpa-stream validate` configuration; seeds fixed, so every number
is reproducible; `--part` runs one):

  aic      AR route, AIC order re-selected per replicate, N = 50..1000, M = 1000, B = 999,
           coverage vs B' = 49, 99, 199, 499, 999; analytic normal and delta methods
  ar10     AR(10) fixed order, N = 50..1000, M = 500, B = 499
  arma     ARMA(5,5) route (CSS), N = 200, 1000, M = 100, B = 199
  boott    bootstrap-t (25 inner draws), AR AIC route, N = 200, M = 100, B = 199
  profile  profile likelihood (first 40 windows) vs normal/delta, AR(10), N = 200, 1000, M = 100, B = 99
  order    model-order study: AR(4), AR(10), AR(20), AIC, ARMA(5,5) CSS, N = 50..1000, M = 1000
  order_ml ARMA(5,5) by exact Gaussian ML (the reference's estimator), N = 50, 100, 200, M = 100
  batching per-window loop vs one (K·B, N) block: is batching windows worth it?

`--scale S` multiplies every M (e.g. 0.1 for a quick look). Chunks go to
`--out DIR/<part>/` so an interrupted run resumes; JSON documents to
`DIR/<part>.json`. Timings depend on machine load: the development machine is
shared, so they are noisy.

Usage::

    OPENBLAS_NUM_THREADS=1 python benchmarks/validation_full.py --out out/validation [--part aic] [--scale 1]
"""
from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from cpa_stream.models.ar_select import select_ar_order  # noqa: E402
from cpa_stream.assess.bootstrap import AssessmentConfig, residual_bootstrap  # noqa: E402
from cpa_stream.cli.validate import DirectoryStore, format_coverage, format_order  # noqa: E402
from cpa_stream.validation import CoverageStudyConfig, coverage_study, order_study, simulate_windows  # noqa: E402

NS = (50, 100, 200, 500, 1000)
BOOT = ("normal", "bc_normal", "percentile", "bc_percentile")


def _cov(mc, **kw):
    return lambda s: CoverageStudyConfig(mc=max(2, int(mc * s)), **kw)


PARTS = {
    "aic": _cov(1000, n_values=NS, seed=1, b_grid=(49, 99, 199, 499, 999),
                assessment=AssessmentConfig(reps=999, order="aic", methods=BOOT)),
    "ar10": _cov(500, n_values=NS, seed=2, assessment=AssessmentConfig(reps=499, order=10, methods=BOOT)),
    "arma": _cov(100, n_values=(200, 1000), seed=3, analytic=("normal_method",),
                 assessment=AssessmentConfig(reps=199, model="arma", methods=BOOT)),
    "boott": _cov(100, n_values=(200,), seed=4,
                  assessment=AssessmentConfig(reps=199, order="aic", methods=BOOT + ("bootstrap_t",), nested_reps=25)),
    "profile": _cov(100, n_values=(200, 1000), seed=5, profile_windows=40,
                    assessment=AssessmentConfig(reps=99, order=10, methods=("normal", "percentile"))),
}


def _progress(items, total, label):
    t0 = time.perf_counter()
    for i, item in enumerate(items, 1):
        yield item
        print(f"    {label}: chunk {i}/{total}, {time.perf_counter() - t0:.0f} s", flush=True)


def run_coverage(name: str, scale: float, out: Path) -> None:
    cfg = PARTS[name](scale)
    store = DirectoryStore(out / name, cfg.to_dict())
    t0 = time.perf_counter()
    doc = coverage_study(cfg, chunk_size=50, store=store, progress=_progress).to_dict()
    (out / f"{name}.json").write_text(json.dumps(doc, indent=1, allow_nan=False))
    print(f"\n=== {name}: {json.dumps(cfg.to_dict())}\n{format_coverage(doc)}\n=== {name} took {time.perf_counter() - t0:.0f} s\n",
          flush=True)


def run_order(scale: float, out: Path) -> None:
    t0 = time.perf_counter()
    doc = order_study(n_values=NS, mc=max(2, int(1000 * scale)), fixed_orders=(4, 10, 20), arma_order=(5, 5), seed=6).to_dict()
    (out / "order.json").write_text(json.dumps(doc, indent=1, allow_nan=False))
    print(f"\n=== order\n{format_order(doc)}\n=== order took {time.perf_counter() - t0:.0f} s\n", flush=True)


def run_order_ml(scale: float, out: Path) -> None:
    t0 = time.perf_counter()
    doc = order_study(n_values=(50, 100, 200), mc=max(2, int(100 * scale)), fixed_orders=(), arma_order=(5, 5),
                      arma_method="ml", seed=8).to_dict()
    (out / "order_ml.json").write_text(json.dumps(doc, indent=1, allow_nan=False))
    print(f"\n=== order_ml\n{format_order(doc)}\n=== order_ml took {time.perf_counter() - t0:.0f} s\n", flush=True)


def run_batching(n: int = 1000, k: int = 20, reps: int = 499) -> None:
    """Lower bound of batching K windows: one select_ar_order on the (K·B, N) block (no draws, no filters)
    against K residual_bootstrap calls, which also draw, filter and compute intervals."""
    y = simulate_windows("harris-example", n, k, seed=7)
    cfg = AssessmentConfig(reps=reps, order="aic")
    t0 = time.perf_counter()
    for i in range(k):
        residual_bootstrap(y[i], delay_samples=4, config=cfg, seed=i)
    loop = time.perf_counter() - t0
    block = np.repeat(y, reps, axis=0)
    t0 = time.perf_counter()
    select_ar_order(block, 20, ic="aic")
    fit_only = time.perf_counter() - t0
    print(f"\n=== batching (N={n}, K={k} windows, B={reps}): loop of residual_bootstrap {loop:.2f} s; "
          f"one AIC fit of the ({k * reps}, {n}) block alone {fit_only:.2f} s; ratio loop/block-fit {loop / fit_only:.2f}\n",
          flush=True)


def _p(x) -> str:
    return "—" if x is None else f"{100 * x:.1f}"


def _f(x, spec=".3f") -> str:
    return "—" if x is None else format(x, spec)


def markdown_coverage(doc: dict, methods=None) -> str:
    """Markdown table of a coverage document: one row per (N, method)."""
    rows = ["| N | true mean ξ̂ (sd) | method | coverage % ± MC | pseudo-true cover % | mean width | "
            "bias est. (true bias) | se est. (true sd) | failed |", "|" + " --- |" * 9]
    for n, d in doc["by_n"].items():
        t = d["truth"]
        for m, c in d["methods"].items():
            if methods and m not in methods:
                continue
            rows.append(f"| {n} | {_f(t['mean'])} ({_f(t['se'])}) | {m} | {_p(c['coverage'])} ± {_p(c['coverage_se'])} | "
                        f"{_p(c['coverage_pseudo_true'])} | {_f(c['mean_width'])} | {_f(c['mean_bias_estimate'])} "
                        f"({_f(t['bias'], '+.3f')}) | {_f(c['mean_se_estimate'])} ({_f(t['se'])}) | {c['n_failed']} |")
    return "\n".join(rows)


def markdown_by_b(doc: dict) -> str:
    rows = []
    for n, d in doc["by_n"].items():
        if not d["by_b"]:
            continue
        ms = list(next(iter(d["by_b"].values())))
        if not rows:
            rows = ["| N | B | " + " | ".join(ms) + " |", "|" + " --- |" * (2 + len(ms))]
        for b, row in d["by_b"].items():
            rows.append(f"| {n} | {b} | " + " | ".join(f"{_p(row[m]['coverage'])} ± {_p(row[m]['coverage_se'])}" for m in ms) + " |")
    return "\n".join(rows)


def markdown_settling(doc: dict) -> str:
    ms = list(next(iter(doc["by_n"].values()))["settling_time"]["methods"])
    rows = ["| N | mean τ̂_s | median τ̂_s | " + " | ".join(ms) + " |", "|" + " --- |" * (3 + len(ms))]
    for n, d in doc["by_n"].items():
        st = d["settling_time"]
        rows.append(f"| {n} | {_f(st['truth']['mean'], '.2f')} | {_f(st['truth']['quantiles']['0.5'], '.0f')} | "
                    + " | ".join(_p(st["methods"][m]["coverage"]) for m in ms) + " |")
    return "\n".join(rows)


def markdown_order(doc: dict) -> str:
    rows = ["| N | model | mean | variance | 2.5 % | 50 % | 97.5 % | pseudo-true | invalid |", "|" + " --- |" * 9]
    for n, d in doc["by_n"].items():
        for m, s in d["models"].items():
            q = s["quantiles"]
            rows.append(f"| {n} | {m} | {_f(s['mean'])} | {_f(s['var'], '.4g')} | {_f(q['0.025'])} | {_f(q['0.5'])} | "
                        f"{_f(q['0.975'])} | {_f(s['pseudo_true'])} | {s['n_invalid']} |")
    hist = ["| N | AIC orders (order: windows) |", "| --- | --- |"]
    hist += [f"| {n} | " + ", ".join(f"{k}: {v}" for k, v in d["order_histogram"].items()) + " |" for n, d in doc["by_n"].items()]
    return "\n".join(rows) + "\n\n" + "\n".join(hist)


def partial_document(name: str, out: Path) -> dict | None:
    """The document of an unfinished part from the chunks it completed (consecutive from window 0, per N)."""
    from cpa_stream.assess.bootstrap import AssessmentConfig as _AC  # noqa: F401 - config objects come from PARTS
    from cpa_stream.sim import get_scenario
    from cpa_stream.validation import scenario_truth, summarise_windows

    head = out / name / "study.json"
    if not head.exists():
        return None
    cfg = PARTS[name](1.0)
    if json.loads(head.read_text()) != cfg.to_dict():
        return None
    store = DirectoryStore(out / name, cfg.to_dict())
    truth = scenario_truth(get_scenario(cfg.scenario), max_order=20)
    by_n = {}
    for n in cfg.n_values:
        recs = []
        for lo in range(0, cfg.mc, 50):
            chunk = store.load(n, lo, min(cfg.mc, lo + 50))
            if chunk is None:
                break
            recs += chunk
        if len(recs) >= 2:
            d = summarise_windows(recs, truth, cfg, n).to_dict()
            d["partial"] = f"{len(recs)} of {cfg.mc} windows"
            by_n[str(n)] = d
    return {"scenario": cfg.scenario, "true": {"xi": truth.xi, "settling_time": truth.settling_time},
            "config": cfg.to_dict(), "by_n": by_n, "elapsed_s": float("nan"), "partial": True}


#: tests/data/validation_reference.json (section A of the worked-example reference): ARMA(5,5) Gaussian ML, 400 repetitions per N (mean, var, quantiles),
#: then the thesis's variance and "true 95 % interval" as the reference quotes them
REFERENCE_A = {"50": (1.806, 0.160, (1.262, 1.732, 2.858), 0.42, "(1.0, 1.90)"),
               "100": (1.605, 0.049, (1.251, 1.582, 2.170), 0.052, "(1.0, 1.90)"),
               "200": (1.522, 0.0151, (1.301, 1.515, 1.789), 0.017, "(1.30, 1.81)"),
               "500": (1.508, 0.0054, (1.374, 1.502, 1.661), 0.0058, "(1.44, 1.74)"),
               "1000": (1.508, 0.0023, (1.416, 1.507, 1.607), 0.0027, "(1.43, 1.63)")}


def markdown_reference(doc: dict) -> str:
    """Our order-study distributions beside reference section A and the thesis."""
    est = str(doc["config"].get("arma_method", "css")).upper()
    rows = [f"| N | ours ARMA(5,5) {est}: mean / var / 2.5, 50, 97.5 % | reference ARMA(5,5) ML: mean / var / quantiles | "
            "thesis var | thesis \"true 95 % interval\" | ours AR(AIC): mean / var | ours AR(10): mean / var |",
            "|" + " --- |" * 7]
    for n, (m, v, q, tv, ti) in REFERENCE_A.items():
        if n not in doc["by_n"] or "arma(5,5)" not in doc["by_n"][n]["models"]:
            continue
        mods = doc["by_n"][n]["models"]
        a, ai, a10 = mods["arma(5,5)"], mods["ar(aic)"], mods.get("ar(10)")
        aq = a["quantiles"]
        ar10 = "—" if a10 is None else f"{_f(a10['mean'])} / {_f(a10['var'], '.4g')} ({a10['n_invalid']} invalid)"
        rows.append(f"| {n} | {_f(a['mean'])} / {_f(a['var'], '.4g')} / {_f(aq['0.025'])}, {_f(aq['0.5'])}, {_f(aq['0.975'])} | "
                    f"{m} / {v} / {q[0]}, {q[1]}, {q[2]} | {tv} | {ti} | {_f(ai['mean'])} / {_f(ai['var'], '.4g')} "
                    f"({ai['n_invalid']} invalid) | {ar10} |")
    return "\n".join(rows)


def report(out: Path) -> None:
    """Print the markdown tables of docs/validation.md from the JSON documents under ``out``
    (an unfinished part is summarised from its completed chunks and marked partial)."""
    for name in ("order", "order_ml", *PARTS):
        path = out / f"{name}.json"
        doc = json.loads(path.read_text()) if path.exists() else (None if name.startswith("order") else partial_document(name, out))
        if doc is None or not doc["by_n"]:
            print(f"\n## {name}: not run\n")
            continue
        print(f"\n## {name}" + (" (PARTIAL: " + "; ".join(f"N={n}: {d['partial']}" for n, d in doc["by_n"].items()) + ")"
                                 if doc.get("partial") else "") + "\n")
        if name.startswith("order"):
            print(markdown_reference(doc) + "\n\n" + markdown_order(doc))
            continue
        per_n = ", ".join(f"{n}: {d['elapsed_s']:.0f} s" for n, d in doc["by_n"].items())
        total = "unfinished" if doc.get("partial") else f"{doc['elapsed_s']:.0f} s (per N: {per_n})"
        print(f"config: `{json.dumps(doc['config'])}`, run time {total}\n")
        print(markdown_coverage(doc))
        if any(d["by_b"] for d in doc["by_n"].values()):
            print("\ncoverage vs B:\n\n" + markdown_by_b(doc))
        print("\nsettling time τ_s = 6, coverage %:\n\n" + markdown_settling(doc))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/validation")
    ap.add_argument("--part", action="append", choices=(*PARTS, "order", "order_ml", "batching"), default=None)
    ap.add_argument("--scale", type=float, default=1.0)
    ap.add_argument("--report", action="store_true", help="print the markdown tables from the JSON under --out, run nothing")
    args = ap.parse_args()
    out = Path(args.out)
    if args.report:
        report(out)
        return
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    for part in args.part or ["batching", "order", "order_ml", "aic", "arma", "boott", "profile", "ar10"]:
        print(f"--- {part} started {time.strftime('%H:%M:%S')}", flush=True)
        if part == "order":
            run_order(args.scale, out)
        elif part == "order_ml":
            run_order_ml(args.scale, out)
        elif part == "batching":
            run_batching()
        else:
            run_coverage(part, args.scale, out)
    print(f"total {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
