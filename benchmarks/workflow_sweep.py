"""Hidden-effect panel of the mismatch workflow: pair, effect, coverage, false alarms, and held-out harm.

    OPENBLAS_NUM_THREADS=1 python benchmarks/workflow_sweep.py --seeds 20          # the full panel
    OPENBLAS_NUM_THREADS=1 python benchmarks/workflow_sweep.py --quick             # 8 cases x 3 seeds
    OPENBLAS_NUM_THREADS=1 python benchmarks/workflow_sweep.py --seeds 20 --scheduler tcp://host:8786  # on a Dask cluster

Each case of :data:`cpa_stream.mismatch.workflow.panel.PANEL` (SISO FOPDT under IMC and
under a DMC that sees its dither; the Shell 3×3 at Ts = 10 s under a plain and
a dither-seeing DMC; gains, integer and fractional dead times, τ changes, a
missing second lag, a missing interaction, disturbance-only changes, valve
backlash and stiction) is simulated by the panel's own stepper, and the
workflow gets only the model and the data. Per case:

* pair: the pairs corrected are exactly the hidden ones (nonlinear cases: the
  valve's input is reported nonlinear and nothing is corrected; clean cases:
  nothing is corrected, nothing reported nonlinear);
* effect: on every hidden pair the named effects are exactly the hidden ones,
  with the right direction (missing lag: any correction on the pair that
  lowers the test-record error; nonlinear: the nonlinear finding);
* coverage: the hidden value inside the reported 95 % interval, over the
  reported effects with a true value;
* false alarm: a clean case (no mismatch, or the disturbance changed only) in
  which anything is corrected, named, refused or reported nonlinear;
* worse: the written model's prediction-error variance on an independent test
  record (same plant, other seed, 3000 samples) is above the original's on some output.

Each (case, seed) run is one keyed task (:mod:`cpa_stream.tasks`): ``--workers N`` /
``--scheduler ADDRESS`` run them on a Dask cluster (docs/scaling.md#batch-work-on-a-dask-cluster);
the table is the same, rows in (case, seed) order whatever finished first.
"""
from __future__ import annotations

import sys as _sys
from pathlib import Path as _Path

_sys.path.insert(0, str(_Path(__file__).resolve().parents[1]))  # run from a checkout without installing

import argparse
import time
from collections import defaultdict

import numpy as np

from cpa_stream.mismatch.workflow import run_workflow
from cpa_stream.mismatch.workflow.data import prediction_error
from cpa_stream.mismatch.workflow.panel import PANEL, QUICK, panel_case
from cpa_stream.stream.dask_runner import open_task_map
from cpa_stream.tasks import KeyedResults, serial_map

LINEAR = ("gain", "dead_time", "time_constant", "missing_interaction")


def score(case, res) -> dict:
    written = {p for p in res.corrected_model.elements if res.corrected_model.elements[p] != case.model.elements.get(p)}
    written |= {p for p in case.model.elements if p not in res.corrected_model.elements}
    named = {(f.i, f.j): f for f in res.findings if f.status == "mismatch" and f.effects}
    nl_truth = {t.j for t in case.truth if t.effect == "nonlinear"}
    nl_found = {f.j for f in res.findings if f.status == "nonlinear"}
    truth_pairs = {(t.i, t.j) for t in case.truth if t.effect != "nonlinear"}
    e_test0 = prediction_error(case.model.tf_matrix(), case.test.y, case.test.u).var(axis=1)
    e_test1 = prediction_error(res.corrected_model.tf_matrix(), case.test.y, case.test.u).var(axis=1)
    out = {"worse": bool(np.any(e_test1 > e_test0 * (1 + 1e-12))), "cover": [], "false_alarm": None,
           "reduction": float(np.max(1 - e_test1 / e_test0))}
    if nl_truth:
        out["pair"] = nl_found == nl_truth and not written
        out["effect"] = out["pair"]
    else:
        out["pair"] = set(named) == truth_pairs and written <= truth_pairs and not nl_found
        ok = out["pair"]
        for p in truth_pairs:
            hidden = {t.effect: t for t in case.truth if (t.i, t.j) == p}
            f = named.get(p)
            got = {e.effect: e for e in f.effects} if f else {}
            if "unmodelled_dynamics" in hidden:
                ok = ok and bool(got) and e_test1[p[0]] < e_test0[p[0]]
                continue
            ok = ok and set(got) == set(hidden) and all(got[k].direction == hidden[k].direction for k in hidden)
            for k, t in hidden.items():
                if k in got and k in LINEAR:
                    e = got[k]
                    out["cover"].append((k, bool(e.ci[0] - 1e-9 <= t.value <= e.ci[1] + 1e-9)))
        out["effect"] = ok
    if not case.truth:
        out["false_alarm"] = bool(written or nl_found or any(f.status != "none" for f in res.findings))
    return out


def run_case(name: str, seed: int, n: int, reps: int) -> tuple[dict, str]:
    """One run (one task): the score and a one-line account of the findings."""
    case = panel_case(name, seed, n_samples=n)
    res = run_workflow(case.model, case.data, n_boot=reps, seed=seed)
    s = score(case, res)
    txt = "; ".join(f"{res.original_model.label(f.i, f.j)} {f.status}: " + ", ".join(
        f"{e.effect} {e.estimate:.3g} [{e.ci[0]:.3g}, {e.ci[1]:.3g}]" for e in f.effects)
        for f in res.findings if f.status != "none")
    return s, txt


def run_panel(names, seeds, n: int, reps: int, first: int = 0, progress=None, task_map=None) -> dict:
    keys = [(name, seed) for name in names for seed in range(first, first + seeds)]
    filed = KeyedResults(keys)
    for key, (s, txt) in (task_map or serial_map)(run_case, ((k, (*k, n, reps)) for k in keys)):
        if filed.add(key, (s, txt)) and progress:
            progress(*key, s, txt)
    rows = defaultdict(list)
    for (name, _), (s, _) in filed.complete().items():
        rows[name].append(s)
    return rows


def _mean(x):
    return float(np.mean(x)) if len(x) else float("nan")


def table(rows: dict) -> str:
    lines = ["| case | runs | pair right | effect right | coverage (n) | false alarm | test error worse | max test-error reduction |",
             "|---|---|---|---|---|---|---|---|"]
    allc = defaultdict(list)
    for name, rs in rows.items():
        cov = [ok for r in rs for _, ok in r["cover"]]
        for r in rs:
            for k, ok in r["cover"]:
                allc[k].append(ok)
        fa = [r["false_alarm"] for r in rs if r["false_alarm"] is not None]
        lines.append(f"| {name} | {len(rs)} | {_mean([r['pair'] for r in rs]):.2f} | {_mean([r['effect'] for r in rs]):.2f} | "
                     f"{_mean(cov):.2f} ({len(cov)}) | {(_mean(fa) if fa else float('nan')):.2f} | "
                     f"{sum(r['worse'] for r in rs)} | {_mean([r['reduction'] for r in rs]):.3f} |")
    mism = [r for name, rs in rows.items() for r in rs if r["false_alarm"] is None]
    clean = [r for name, rs in rows.items() for r in rs if r["false_alarm"] is not None]
    cov = [ok for v in allc.values() for ok in v]
    lines.append(f"| **all mismatch cases** | {len(mism)} | {_mean([r['pair'] for r in mism]):.3f} | "
                 f"{_mean([r['effect'] for r in mism]):.3f} | {_mean(cov):.3f} ({len(cov)}) | – | "
                 f"{sum(r['worse'] for r in mism)} | |")
    lines.append(f"| **all clean cases** | {len(clean)} | {_mean([r['pair'] for r in clean]):.3f} | – | – | "
                 f"{_mean([r['false_alarm'] for r in clean]):.3f} | {sum(r['worse'] for r in clean)} | |")
    lines.append("")
    lines.append("coverage by parameter: " + ", ".join(f"{k} {_mean(v):.3f} ({len(v)})" for k, v in sorted(allc.items())))
    return "\n".join(lines)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--first", type=int, default=0)
    ap.add_argument("--n", type=int, default=3000)
    ap.add_argument("--reps", type=int, default=200)
    ap.add_argument("--quick", action="store_true", help="8 cases x 3 seeds (development)")
    ap.add_argument("--cases", default=None, help="comma-separated case names (default: the whole panel)")
    ap.add_argument("--verbose", action="store_true", help="one line per run")
    ap.add_argument("--workers", type=int, default=1, help="local worker processes (more than 1: a Dask LocalCluster)")
    ap.add_argument("--scheduler", default=None, help="a running Dask cluster, e.g. tcp://host:8786")
    args = ap.parse_args(argv)
    names = args.cases.split(",") if args.cases else (QUICK if args.quick else PANEL)
    seeds = 3 if args.quick and not args.cases else args.seeds

    def progress(name, seed, s, txt):
        if args.verbose:
            print(f"{name} seed {seed}: pair {s['pair']} effect {s['effect']} worse {s['worse']} | {txt}", flush=True)

    t0 = time.perf_counter()
    with open_task_map(scheduler=args.scheduler, workers=args.workers) as task_map:
        rows = run_panel(names, seeds, args.n, args.reps, args.first, progress, task_map)
    elapsed = time.perf_counter() - t0
    n_runs = sum(len(v) for v in rows.values())
    print(f"{n_runs} runs, N = {args.n}, B = {args.reps}: {elapsed:.0f} s ({elapsed / n_runs:.2f} s per run; shared CPU)")
    print(table(rows))


if __name__ == "__main__":
    main()
