"""Sweep of the mismatch workflow over seeded hidden-effect cases (docs/methods.md#mismatch-workflow): naming accuracy, false alarms, gap.

    OPENBLAS_NUM_THREADS=1 python benchmarks/workflow_sweep.py --seeds 200 [--n 3000] [--reps 200]

Each seed draws a case (:func:`cpa_stream.mismatch.workflow.cases.draw_case`: kind, pair,
size of the effect, SISO or 2×2), simulates closed-loop data with input dither
and runs the workflow on the model and the data only. Printed:

* naming accuracy: the named pairs are exactly the hidden ones and every hidden
  effect is named there with the right direction (extra effects on a right pair
  are counted separately);
* false-alarm rate on "none" and "disturbance changed only" cases;
* coverage: how often the reported interval contains the hidden value
  (gain / time-constant ratio, dead-time samples, plant gain of a missing interaction);
* mean held-out prediction-error variance reduction on the mismatched outputs,
  and how often the held-out dither test no longer rejects.
"""
from __future__ import annotations

import sys as _sys
from pathlib import Path as _Path

_sys.path.insert(0, str(_Path(__file__).resolve().parents[1]))  # run from a checkout without installing

import argparse
import time
from collections import Counter, defaultdict

import numpy as np

from cpa_stream.mismatch.workflow import run_workflow
from cpa_stream.mismatch.workflow.cases import draw_case


def score(case, res) -> dict:
    named = {(f.i, f.j): f for f in res.findings if f.effects}
    truth_pairs = {(t.i, t.j) for t in case.truth}
    out = {"pairs_ok": set(named) == truth_pairs, "effects_ok": True, "extra": 0, "cover": [], "false_alarm": None}
    for t in case.truth:
        f = named.get((t.i, t.j))
        eff = {e.effect: e for e in f.effects} if f else {}
        e = eff.get(t.effect)
        if e is None or e.direction != t.direction:
            out["effects_ok"] = False
            continue
        if t.effect != "unmodelled_dynamics":
            out["cover"].append((t.effect, e.ci[0] - 1e-9 <= t.value <= e.ci[1] + 1e-9))
    for p, f in named.items():
        hidden = {t.effect for t in case.truth if (t.i, t.j) == p}
        out["extra"] += len({e.effect for e in f.effects} - hidden - ({"unmodelled_dynamics"} if not hidden else set()))
    if case.kind in ("none", "disturbance"):
        out["false_alarm"] = bool(named) or any(f.status != "none" for f in res.findings)
    if res.gap is not None and case.truth:
        rows = sorted({t.i for t in case.truth})
        out["var_reduction"] = float(np.mean(res.gap.variance_reduction[rows]))
        out["closed"] = res.gap.closed
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=100)
    ap.add_argument("--first", type=int, default=1000)
    ap.add_argument("--n", type=int, default=3000)
    ap.add_argument("--reps", type=int, default=200)
    args = ap.parse_args(argv)
    by_kind: dict = defaultdict(list)
    cover: dict = defaultdict(list)
    t0 = time.perf_counter()
    for seed in range(args.first, args.first + args.seeds):
        case = draw_case(seed, n_samples=args.n)
        res = run_workflow(case.model, case.data, n_boot=args.reps, seed=seed)
        s = score(case, res)
        by_kind[case.kind].append(s)
        for eff, ok in s["cover"]:
            cover[eff].append(ok)
    elapsed = time.perf_counter() - t0
    print(f"{args.seeds} cases, N = {args.n}, B = {args.reps}: {elapsed:.0f} s ({elapsed / args.seeds:.2f} s per case; shared CPU, noisy)")
    print(f"{'kind':<22}{'cases':>6}{'named right':>13}{'extra eff.':>11}{'var red.':>10}{'closed':>8}")
    for kind, rows in sorted(by_kind.items()):
        ok = np.mean([r["pairs_ok"] and r["effects_ok"] for r in rows])
        extra = np.mean([r["extra"] for r in rows])
        vr = [r["var_reduction"] for r in rows if "var_reduction" in r]
        cl = [r["closed"] for r in rows if "closed" in r]
        print(f"{kind:<22}{len(rows):>6}{ok:>13.2f}{extra:>11.2f}{(np.mean(vr) if vr else np.nan):>10.2f}{(np.mean(cl) if cl else np.nan):>8.2f}")
    mism = [r for k, rows in by_kind.items() if k not in ("none", "disturbance") for r in rows]
    clean = [r for k, rows in by_kind.items() if k in ("none", "disturbance") for r in rows]
    print(f"naming accuracy (mismatch cases): {np.mean([r['pairs_ok'] and r['effects_ok'] for r in mism]):.3f} of {len(mism)}")
    if clean:
        print(f"false-alarm rate (none + disturbance-only): {np.mean([r['false_alarm'] for r in clean]):.3f} of {len(clean)}")
    print(f"mean held-out variance reduction (mismatched outputs): {np.mean([r['var_reduction'] for r in mism if 'var_reduction' in r]):.3f}")
    print(f"held-out dither test no longer rejects: {np.mean([r['closed'] for r in mism if 'closed' in r]):.3f}")
    for eff, oks in sorted(cover.items()):
        print(f"interval coverage of the hidden {eff}: {np.mean(oks):.3f} of {len(oks)} (nominal 0.95)")
    print("kinds drawn:", dict(Counter(k for k, rows in by_kind.items() for _ in rows)))


if __name__ == "__main__":
    main()
