"""Stiction size panel: the Hammerstein (S, J) fit against the known valve of the simulator.

    OPENBLAS_NUM_THREADS=1 PYTHONPATH=. python benchmarks/stiction_size.py [--reps 8] [--json out.json]
    OPENBLAS_NUM_THREADS=1 PYTHONPATH=. python benchmarks/stiction_size.py --integrating [--reps 8]

Fixed seeds; the same loops as ``benchmarks/diagnostics_panel.py`` (PI loops on
``e^{−2s}/(10s+1)``, three tunings, AR(1) noise and a random-walk load, windows of
3000 samples) with a Choudhury valve, S ∈ {0.5, 1, 2, 3, 5} and J ∈ {0, 0.2 S, 0.5 S},
and linear loops (same tunings; sinusoidal loads of period 40 and 200). With
``--integrating`` the loops are levels instead: PI loops on ``0.1 e^{−2s}/s`` with
SIMC tunings for ``τ_c`` = 4, 8 and 16 s (:func:`cpa_stream.sim.stiction.pi_level_loop`),
fitted with ``integrating=True``.

Reported per cell: the share of windows where the fit is estimable, the bias
``mean(Ŝ − S)`` and spread ``std(Ŝ)`` of the estimates (relative to S), likewise
for J, each with its Monte Carlo standard error, and how often the interval holds
the truth (and, pooled over the cells with J > 0, with its Monte Carlo error) and the
median interval width (% of S). Then the fit's likelihood ratio against a linear OP→PV model as a
detector of a valve nonlinearity: AUC and detection at ≤ 5 % false alarms, for
J > 0 and for a pure dead band (J = 0), against the linear loops.
"""
from __future__ import annotations

import sys as _sys
from pathlib import Path as _Path

_sys.path.insert(0, str(_Path(__file__).resolve().parents[1]))  # run from a checkout without installing
_sys.path.insert(0, str(_Path(__file__).resolve().parent))

import argparse
import json
import math
import time

import numpy as np

from cpa_stream.diagnostics.stiction_size import fit_stiction_size
from cpa_stream.sim.stiction import pi_fopdt_loop, pi_level_loop, simulate_valve_loop
from diagnostics_panel import N, TUNINGS, auc, detection_at_fa, rate

#: SIMC tunings of the level loop 0.1 e^{-2s}/s for τ_c = 4, 8, 16 s: K_c = 1/(K(τ_c + θ)), T_i = 4(τ_c + θ)
LEVEL_TUNINGS = tuple((1.0 / (0.1 * (tc + 2.0)), 4.0 * (tc + 2.0)) for tc in (4.0, 8.0, 16.0))
INTEGRATING = False    # set by --integrating


def _windows(s, j, reps, seed, **kw):
    out = []
    tunings, make = (LEVEL_TUNINGS, pi_level_loop) if INTEGRATING else (TUNINGS, pi_fopdt_loop)
    for i, (kc, ti) in enumerate(tunings):
        n_here = reps // len(tunings) + (1 if i < reps % len(tunings) else 0)
        if n_here:
            d = simulate_valve_loop(s, j, N, reps=n_here, seed=seed + i, loop=make(kc=kc, ti_s=ti),
                                    walk_std=0.005, **kw)
            out += [(d["op"][k], d["pv"][k]) for k in range(n_here)]
    return out


def _moments(x) -> dict:
    """Mean and std with their Monte Carlo standard errors (normal approximation for the std)."""
    x = np.asarray(x, float)
    n = x.size
    if n < 2:
        return {"n": int(n), "mean": float(np.mean(x)) if n else None, "mean_se": None, "std": None, "std_se": None}
    sd = float(x.std(ddof=1))
    return {"n": int(n), "mean": float(x.mean()), "mean_se": sd / math.sqrt(n), "std": sd,
            "std_se": sd / math.sqrt(2 * (n - 1))}


def _cell(s, j, reps, seed) -> dict:
    fits = [fit_stiction_size(op, pv, integrating=INTEGRATING) for op, pv in _windows(s, j, reps, seed)]
    ok = [f for f in fits if f.estimable]
    out = {"s": s, "j": j, "n": len(fits), "estimable": rate([f.estimable for f in fits]),
           "lr": [f.lr_linear for f in fits]}
    if ok:
        out["s_rel_err"] = _moments([(f.s - s) / s for f in ok])
        out["s_cover"] = rate([f.s_interval[0] <= s <= f.s_interval[1] for f in ok])
        out["j_err"] = _moments([(f.j - j) / s for f in ok])          # relative to S (J may be 0)
        out["j_cover"] = rate([f.j_interval[0] <= j <= f.j_interval[1] for f in ok])
        out["j_median_over_truth"] = float(np.median([f.j for f in ok]) / j) if j > 0 else None
        out["s_width"] = float(np.median([(f.s_interval[1] - f.s_interval[0]) / s for f in ok]))   # of S
        out["j_width"] = float(np.median([(f.j_interval[1] - f.j_interval[0]) / s for f in ok]))   # of S
        out["s_in"] = int(sum(f.s_interval[0] <= s <= f.s_interval[1] for f in ok))
        out["j_in"] = int(sum(f.j_interval[0] <= j <= f.j_interval[1] for f in ok))
        out["n_ok"] = len(ok)
        out["batch_means"] = int(sum(f.interval == "batch_means" for f in ok))
    return out


def run(reps: int) -> dict:
    cells, seed = {}, 5000
    for s in (0.5, 1.0, 2.0, 3.0, 5.0):
        for frac in (0.0, 0.2, 0.5):
            cells[f"S={s:g} J={frac * s:g}"] = _cell(s, frac * s, reps, seed)
            seed += 10
    neg = [fit_stiction_size(op, pv, segments=0, integrating=INTEGRATING).lr_linear
           for op, pv in _windows(0.0, 0.0, 2 * reps, seed)]
    for period in (40, 200):
        neg += [fit_stiction_size(op, pv, segments=0, integrating=INTEGRATING).lr_linear
                for op, pv in _windows(0.0, 0.0, reps, seed + period, sine_amplitude=1.0, sine_period_samples=period)]
    neg_est = rate([x >= 100.0 for x in neg])     # the default min_lr of fit_stiction_size
    det = {}
    for label, keep in (("J>0", lambda c: c["j"] > 0), ("J=0", lambda c: c["j"] == 0)):
        pos = [x for c in cells.values() if keep(c) for x in c["lr"]]
        a, se = auc(pos, neg)
        d, d_se, thr = detection_at_fa(pos, neg)
        det[label] = {"auc": a, "auc_se": se, "det_at_5fa": d, "det_se": d_se, "threshold": thr,
                      "n_pos": len(pos), "n_neg": len(neg)}
    pooled = {}
    for key in ("s", "j"):
        sized = [c for c in cells.values() if c["j"] > 0 and c.get("n_ok")]
        hit, tot = sum(c[f"{key}_in"] for c in sized), sum(c["n_ok"] for c in sized)
        pooled[key] = [*rate([True] * hit + [False] * (tot - hit)), tot]
    pooled["batch_means"] = sum(c.get("batch_means", 0) for c in cells.values() if c["j"] > 0)
    return {"cells": cells, "detection": det, "linear_estimable": neg_est, "pooled_cover": pooled}


def _fmt(m, scale=100.0) -> str:
    if not m or m.get("std") is None:
        return "—"
    return (f"{scale * m['mean']:+6.1f} ± {scale * m['mean_se']:4.1f}   {scale * m['std']:5.1f} ± "
            f"{scale * m['std_se']:4.1f}")


def _print(res: dict) -> None:
    kind = "level loops (integrating)" if INTEGRATING else "self-regulating loops"
    print(f"STICTION SIZE (Hammerstein fit, Jelali 2008), {kind}, windows of {N} samples; % of S, ± Monte Carlo SE")
    print(f"{'cell':16s} {'n':>3s} {'estimable':>10s}  {'S bias':>14s} {'S spread':>13s} {'S in int':>9s}"
          f"  {'J bias':>14s} {'J spread':>13s} {'J in int':>9s} {'med Ĵ/J':>8s} {'S width':>8s} {'J width':>8s}")
    for k, c in res["cells"].items():
        e = c["estimable"]
        row = f"{k:16s} {c['n']:3d} {100 * e[0]:6.1f} %   "
        if "s_rel_err" in c:
            jm = c["j_median_over_truth"]
            row += (f"{_fmt(c['s_rel_err'])} {100 * c['s_cover'][0]:6.1f} %  {_fmt(c['j_err'])} "
                    f"{100 * c['j_cover'][0]:6.1f} % " + (f"{jm:8.2f}" if jm is not None else f"{'—':>8s}")
                    + f" {100 * c['s_width']:7.1f}% {100 * c['j_width']:7.1f}%")
        print(row)
    pc = res["pooled_cover"]
    print(f"interval holds the truth, windows with J > 0 pooled: S {100 * pc['s'][0]:.1f} ± {100 * pc['s'][1]:.1f} %, "
          f"J {100 * pc['j'][0]:.1f} ± {100 * pc['j'][1]:.1f} % of {pc['s'][2]} estimable windows "
          f"({pc['batch_means']} with batch-means intervals, the rest the profile set)")
    le = res["linear_estimable"]
    print(f"linear loops called estimable: {100 * le[0]:.1f} ± {100 * le[1]:.1f} %")
    for k, d in res["detection"].items():
        print(f"LR against linear as a detector, {k}: AUC {d['auc']:.3f} ± {d['auc_se']:.3f}, detection at ≤ 5 % "
              f"false alarms {100 * d['det_at_5fa']:.1f} ± {100 * d['det_se']:.1f} % "
              f"(threshold {d['threshold']:.3g}; {d['n_pos']} vs {d['n_neg']} windows)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=8, help="windows per cell")
    ap.add_argument("--json", type=_Path, help="also write the numbers here")
    ap.add_argument("--integrating", action="store_true", help="level loops (K e^{-θs}/s), fitted as integrating")
    args = ap.parse_args()
    global INTEGRATING
    INTEGRATING = args.integrating
    t0 = time.perf_counter()
    res = run(args.reps)
    _print(res)
    print(f"\n{time.perf_counter() - t0:.0f} s")
    if args.json:
        args.json.write_text(json.dumps(res, indent=1, default=float))


if __name__ == "__main__":
    main()
