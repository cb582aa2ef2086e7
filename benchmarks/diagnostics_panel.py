"""Diagnostics panel: stiction and oscillation detection on test sets with a known truth, and on TE data.

    OPENBLAS_NUM_THREADS=1 PYTHONPATH=. python benchmarks/diagnostics_panel.py [--reps 20] [--json out.json]

Fixed seeds. Test sets (built here, nothing stored):

* stiction: PI loops on ``e^{−2s}/(10s+1)`` (Ts = 1 s, three tunings) with a
  Choudhury (S, J) valve, S ∈ {0.5, 1, 2, 3, 5} and J ∈ {0.2 S, 0.5 S} (plus J = 0,
  reported apart: a pure dead band gives no limit cycle on a self-regulating
  loop), coloured noise and a random-walk load, against linear loops: the same
  tunings, aggressive tunings that oscillate, and external sinusoidal loads of
  period 40, 80 and 200 samples (the classic false alarm);
* oscillation: sinusoids and square waves (period 10–200 samples, amplitude
  0.5–2× the noise) and sticky loops against white noise, AR(1), random walks,
  damped AR(2) (ζ = 0.5) and well-tuned linear loops; a detection counts when
  the period is within 10 % (sinusoids/squares) of the truth;
* Tennessee Eastman: XMEAS(9) with XMV(10), IDV(14) against normal operation
  (Braatz rows 161:960 in four windows of 200; Ricker's decentralised runs).

Reported: AUC (Hanley–McNeil standard error), detection at the threshold that
keeps false alarms ≤ 5 % on the negatives, and the rates of the library's own
verdicts, each rate with its binomial Monte Carlo standard error: ``likely``
of ``detect_stiction``, and what the diagnosis says (``diagnose_loop`` on the
same results, as the pipeline calls it): the warning "check valve: stiction
likely" (stiction likely on a regularly oscillating loop) or the information
item "stiction possible" (likely without a regular oscillation). The (S, J)
fit is not run here (``benchmarks/stiction_size.py``).
"""
from __future__ import annotations

import sys as _sys
from pathlib import Path as _Path

_sys.path.insert(0, str(_Path(__file__).resolve().parents[1]))  # run from a checkout without installing

import argparse
import json
import math
import time

import numpy as np
from scipy import signal

from cpa_stream.diagnostics.diagnosis import diagnose_loop, diagnose_window
from cpa_stream.diagnostics.oscillation import detect_oscillation
from cpa_stream.diagnostics.stiction import detect_stiction
from cpa_stream.sim.stiction import pi_fopdt_loop, simulate_valve_loop

DATA = _Path(__file__).resolve().parents[1] / "tests" / "data"
TUNINGS = ((1.0, 8.0), (0.6, 10.0), (0.4, 5.0))
N = 3000


def auc(pos, neg) -> tuple[float, float]:
    """Mann–Whitney AUC with the Hanley–McNeil (1982) standard error."""
    pos, neg = np.asarray(pos, float), np.asarray(neg, float)
    greater = (pos[:, None] > neg[None, :]).mean() + 0.5 * (pos[:, None] == neg[None, :]).mean()
    a, n1, n2 = float(greater), pos.size, neg.size
    q1, q2 = a / (2 - a), 2 * a * a / (1 + a)
    se = math.sqrt(max(a * (1 - a) + (n1 - 1) * (q1 - a * a) + (n2 - 1) * (q2 - a * a), 0.0) / (n1 * n2))
    return a, se


def rate(x) -> tuple[float, float]:
    x = np.asarray(x, float)
    p = float(x.mean())
    return p, math.sqrt(p * (1 - p) / x.size)


def detection_at_fa(pos, neg, fa: float = 0.05) -> tuple[float, float, float]:
    """Detection rate (and its SE) at the smallest threshold with false alarms ≤ ``fa``."""
    neg = np.sort(np.asarray(neg, float))
    k = int(math.floor(fa * neg.size))
    thr = neg[-k - 1] if k < neg.size else -np.inf          # at most k negatives strictly above
    p, se = rate(np.asarray(pos) > thr)
    return p, se, float(thr)


def stiction_scores(r) -> dict[str, float]:
    """Per-method scores (0 when the method could not run: no evidence) and the combined one."""
    out = {}
    for m in r.methods:
        out[m.method] = m.score if np.isfinite(m.score) else (0.0 if m.method != "choudhury2004" else -1.0)
    # combined: stiction votes minus no-stiction votes, the He index breaking ties
    out["combined"] = r.n_stiction - r.n_no_stiction + out["he2007"]
    return out


def _stiction_cell(label, rng_seed, reps, s=0.0, j=0.0, loop_kw=None, **kw):
    """``reps`` windows, spread over the three tunings unless ``loop_kw`` fixes one."""
    tunings = TUNINGS if loop_kw is None else ((loop_kw["kc"], loop_kw["ti_s"]),)
    rows = []
    for i, (kc, ti) in enumerate(tunings):
        n_here = reps // len(tunings) + (1 if i < reps % len(tunings) else 0)
        if n_here == 0:
            continue
        d = simulate_valve_loop(s, j, N, reps=n_here, seed=rng_seed + i, loop=pi_fopdt_loop(kc=kc, ti_s=ti),
                                walk_std=0.005, **kw)
        for k in range(n_here):
            r = detect_stiction(d["op"][k], d["pv"][k], d["sp"][k], estimate_size=False)
            codes = diagnose_loop(label, oscillation=detect_oscillation(d["sp"][k] - d["pv"][k]), stiction=r).codes()
            rows.append({"cell": label, "s": s, "j": j, "likely": r.likely, "width": r.apparent_stiction,
                         "dead_band": r.dead_band, "warn": "stiction" in codes,
                         "possible": "stiction_possible" in codes, **stiction_scores(r)})
    return rows


def stiction_panel(reps: int) -> dict:
    pos, j0, neg = [], [], []
    seed = 1000
    for s in (0.5, 1.0, 2.0, 3.0, 5.0):
        for frac in (0.2, 0.5):
            pos += _stiction_cell(f"S={s:g} J={frac * s:g}", seed, reps, s, frac * s)
            seed += 10
        j0 += _stiction_cell(f"S={s:g} J=0", seed, reps, s, 0.0)
        seed += 10
    neg += _stiction_cell("linear", seed, 3 * reps)
    for kc, ti in ((5.0, 5.0), (4.0, 4.0)):
        neg += _stiction_cell(f"aggressive kc={kc:g} ti={ti:g}", seed + int(kc), reps, loop_kw={"kc": kc, "ti_s": ti})
    for period in (40, 80, 200):
        neg += _stiction_cell(f"sine load P={period}", seed + period, reps, sine_amplitude=1.0, sine_period_samples=period)
    out = {"n_pos": len(pos), "n_neg": len(neg), "methods": {}}
    for key in ("horch1999", "he2007", "choudhury2004", "combined"):
        a, se = auc([r[key] for r in pos], [r[key] for r in neg])
        det, det_se, thr = detection_at_fa([r[key] for r in pos], [r[key] for r in neg])
        out["methods"][key] = {"auc": a, "auc_se": se, "det_at_5fa": det, "det_se": det_se, "threshold": thr}
    out["likely_detection"] = rate([r["likely"] for r in pos])
    out["likely_false_alarm"] = rate([r["likely"] for r in neg])
    out["likely_detection_j0"] = rate([r["likely"] for r in j0])
    for key in ("warn", "possible"):
        out[f"{key}_detection"] = rate([r[key] for r in pos])
        out[f"{key}_false_alarm"] = rate([r[key] for r in neg])
        out[f"{key}_detection_j0"] = rate([r[key] for r in j0])
    cells = {}
    for r in pos + j0 + neg:
        c = cells.setdefault(r["cell"], {"likely": [], "warn": [], "possible": [], "width_rel": [], "band_rel": []})
        c["likely"].append(r["likely"])
        c["warn"].append(r["warn"])
        c["possible"].append(r["possible"])
        if r["s"] > 0 and np.isfinite(r["width"]):
            c["width_rel"].append(r["width"] / r["s"])
        if r["s"] > 0 and np.isfinite(r["dead_band"]):
            c["band_rel"].append(r["dead_band"] / r["s"])
    out["cells"] = {k: {"n": len(v["likely"]), "likely": float(np.mean(v["likely"])),
                        "warn": float(np.mean(v["warn"])), "possible": float(np.mean(v["possible"])),
                        "width_over_s_median": float(np.median(v["width_rel"])) if v["width_rel"] else None,
                        "dead_band_over_s": (np.quantile(v["band_rel"], [0.1, 0.5, 0.9]).round(2).tolist()
                                             if v["band_rel"] else None)}
                    for k, v in cells.items()}
    return out


def _osc_sets(reps: int, rng: np.random.Generator):
    t = np.arange(2000)
    pos, neg = [], []
    for period in (10, 25, 50, 100, 200):
        for amp in (0.5, 0.7, 1.0, 2.0):                # signal std / noise std
            for shape in ("sine", "square"):
                for _ in range(reps):
                    ph = rng.uniform(0, 2 * np.pi)
                    w = np.sin(2 * np.pi * t / period + ph)
                    x = (np.sqrt(2) * w if shape == "sine" else np.sign(w)) * amp + rng.standard_normal(t.size)
                    pos.append((f"{shape} P={period} A={amp:g}", x, float(period)))
    sticky = simulate_valve_loop(3.0, 1.0, 2000, reps=reps, seed=77, walk_std=0.005, loop=pi_fopdt_loop(kc=1.0, ti_s=8.0))
    for k in range(reps):
        pos.append(("sticky S=3 J=1", sticky["sp"][k] - sticky["pv"][k], float("nan")))
    e = rng.standard_normal((reps, t.size))
    z, wn = 0.5, 2 * np.pi / 30
    rr = math.exp(-z * wn)
    gens = {
        "white": e,
        "AR(1) 0.5": signal.lfilter([1], [1, -0.5], e, axis=1),
        "AR(1) 0.9": signal.lfilter([1], [1, -0.9], e, axis=1),
        "random walk + noise": 0.1 * np.cumsum(rng.standard_normal((reps, t.size)), axis=1) + e,
        "damped AR(2) zeta=0.5": signal.lfilter([1], [1, -2 * rr * math.cos(wn * math.sqrt(1 - z * z)), rr * rr], e, axis=1),
    }
    lin = simulate_valve_loop(0.0, 0.0, 2000, reps=reps, seed=78, walk_std=0.005)
    gens["linear PI loop"] = lin["sp"] - lin["pv"]
    for name, arr in gens.items():
        for x in arr:
            neg.append((name, x, float("nan")))
    return pos, neg


def oscillation_panel(reps: int) -> dict:
    pos, neg = _osc_sets(reps, np.random.default_rng(2024))
    res_p = [(name, detect_oscillation(x), p) for name, x, p in pos]
    res_n = [(name, detect_oscillation(x)) for name, x, _ in neg]
    ok = [r.oscillating and (not np.isfinite(p) or abs(r.period_samples / p - 1) <= 0.1) for _, r, p in res_p]
    score_p = [r.regularity if r.oscillating or np.isfinite(r.regularity) else 0.0 for _, r, _ in res_p]
    score_n = [r.regularity if np.isfinite(r.regularity) else 0.0 for _, r in res_n]
    a, se = auc(np.nan_to_num(score_p, posinf=1e9), np.nan_to_num(score_n, posinf=1e9))
    cells = {}
    for (name, r, p), good in zip(res_p, ok):
        cells.setdefault(name, []).append(good)
    for name, r in res_n:
        cells.setdefault(name, []).append(r.oscillating)
    return {"n_pos": len(pos), "n_neg": len(neg), "detection_period_within_10pct": rate(ok),
            "false_alarm": rate([r.oscillating for _, r in res_n]), "auc_regularity": (a, se),
            "cells": {k: {"n": len(v), "rate": float(np.mean(v))} for k, v in cells.items()}}


def te_panel() -> dict:
    out = {}
    windows = {"normal": [], "IDV(14)": []}
    for label, f in (("normal", "d00_te.dat"), ("IDV(14)", "d14_te.dat")):
        d = np.loadtxt(DATA / "tennessee-eastman" / f)[160:960]
        pv, op = d[:, 8], d[:, 50]
        sp = np.full_like(pv, 120.40)
        full = detect_stiction(op, pv, sp, estimate_size=False)
        osc = detect_oscillation(sp - pv)
        diag = diagnose_window(pv, op, sp, ts_s=180.0, judge_stiction=True)
        out[f"braatz {label}"] = {"likely": full.likely, "verdicts": {m.method: m.verdict for m in full.methods},
                                  "diagnosis": [i.recommendation for i in diag.items],
                                  "oscillation": osc.oscillating, "period_samples": osc.period_samples,
                                  "osc_reason": osc.reason, "pv_std": float(pv.std())}
        for k in range(4):
            sl = slice(200 * k, 200 * (k + 1))
            windows[label].append(stiction_scores(detect_stiction(op[sl], pv[sl], sp[sl], estimate_size=False))["combined"])
    out["braatz windows combined AUC"] = auc(windows["IDV(14)"], windows["normal"])
    for label in ("idv1", "idv14"):
        u = np.loadtxt(DATA / "tennessee-eastman-ricker" / label / "u.dat")[10:]
        y = np.loadtxt(DATA / "tennessee-eastman-ricker" / label / "y.dat")[10:]
        r = detect_stiction(u[:, 9], y[:, 8], estimate_size=False)
        out[f"ricker {label}"] = {"likely": r.likely, "verdicts": {m.method: m.verdict for m in r.methods},
                                  "reasons": {m.method: m.reason for m in r.methods}}
    return out


def _print(st: dict, osc: dict, te: dict) -> None:
    print(f"STICTION  {st['n_pos']} sticky (J > 0) vs {st['n_neg']} linear windows of {N} samples")
    print(f"{'method':16s} {'AUC':>14s} {'det @ FA<=5%':>16s}")
    for k, m in st["methods"].items():
        print(f"{k:16s} {m['auc']:.3f} ± {m['auc_se']:.3f}   {100 * m['det_at_5fa']:5.1f} ± {100 * m['det_se']:.1f} %")
    d, f = st["likely_detection"], st["likely_false_alarm"]
    print(f"verdict 'likely' (He stiction, Horch not against): detection {100 * d[0]:.1f} ± {100 * d[1]:.1f} %, "
          f"false alarms {100 * f[0]:.1f} ± {100 * f[1]:.1f} %; J = 0 detection {100 * st['likely_detection_j0'][0]:.1f} %")
    for key, what in (("warn", "diagnosis 'check valve: stiction likely'"), ("possible", "diagnosis 'stiction possible'")):
        d, f, z = st[f"{key}_detection"], st[f"{key}_false_alarm"], st[f"{key}_detection_j0"]
        print(f"{what}: detection {100 * d[0]:.1f} ± {100 * d[1]:.1f} %, false alarms {100 * f[0]:.1f} ± "
              f"{100 * f[1]:.1f} %; J = 0 {100 * z[0]:.1f} ± {100 * z[1]:.1f} %")
    for k, c in st["cells"].items():
        w, b = c["width_over_s_median"], c["dead_band_over_s"]
        print(f"   {k:28s} n={c['n']:3d} likely {100 * c['likely']:5.1f} %  warn {100 * c['warn']:5.1f} %  "
              f"possible {100 * c['possible']:5.1f} %" + (f"  ellipse/S {w:.2f}" if w else "")
              + (f"  span/S {b[1]:.2f} [{b[0]:.2f}, {b[2]:.2f}]" if b else ""))
    print(f"\nOSCILLATION  {osc['n_pos']} oscillating vs {osc['n_neg']} non-oscillating windows of 2000 samples")
    d, f, a = osc["detection_period_within_10pct"], osc["false_alarm"], osc["auc_regularity"]
    print(f"detection (period within 10 %) {100 * d[0]:.1f} ± {100 * d[1]:.1f} %, false alarms {100 * f[0]:.1f} ± "
          f"{100 * f[1]:.1f} %, AUC of r {a[0]:.3f} ± {a[1]:.3f}")
    for k, c in osc["cells"].items():
        print(f"   {k:28s} n={c['n']:3d} rate {100 * c['rate']:5.1f} %")
    print("\nTENNESSEE EASTMAN  XMEAS(9) / XMV(10)")
    for k, v in te.items():
        print(f"   {k}: {v}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=20, help="windows per test-set cell")
    ap.add_argument("--json", type=_Path, help="also write the numbers here")
    args = ap.parse_args()
    t0 = time.perf_counter()
    st, osc, te = stiction_panel(args.reps), oscillation_panel(args.reps), te_panel()
    _print(st, osc, te)
    print(f"\n{time.perf_counter() - t0:.0f} s")
    if args.json:
        args.json.write_text(json.dumps({"stiction": st, "oscillation": osc, "te": te}, indent=1, default=float))


if __name__ == "__main__":
    main()
