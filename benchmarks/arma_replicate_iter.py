"""Would fewer Levenberg–Marquardt iterations per ARMA replicate refit keep the intervals? (issue 15, ARMA cost)

The ARMA route's cost is the replicate refits: 85–90 % of a window in
``cpa_stream.models.arma_css._refine_rows`` (cProfile, thesis loop, N = 1000, B = 1000).
Replicates start from the window's own fit (a √N-consistent start), so a few
iterations may be enough. This study caps the warm-started refits at ``--cap``
iterations (``AssessmentConfig.arma_refit_iter``, default ``ARMA_REFIT_ITER``; the point fit keeps 50) and compares, on the same panel
windows and the same replicates' innovations, the coverage of the true ξ and the
CPU time per window against the uncapped route.

    OPENBLAS_NUM_THREADS=1 PYTHONPATH=. python benchmarks/arma_replicate_iter.py --loop thesis-example --n 1000 --mc 100 --reps 499 --cap 10
"""
from __future__ import annotations

import argparse
import math
import time
import zlib
from dataclasses import replace

import numpy as np

from cpa_stream.assess import bootstrap as bs
from cpa_stream.assess.assessment import summarise_bootstrap
from cpa_stream.validation.panel import get_loop, panel_truth, panel_windows

METHODS = ("percentile", "bc_percentile", "basic_log")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--loop", default="thesis-example")
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--mc", type=int, default=100)
    ap.add_argument("--reps", type=int, default=499)
    ap.add_argument("--cap", type=int, default=10)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    lp = get_loop(args.loop)
    truth = panel_truth(lp).xi
    key = zlib.crc32(args.loop.encode("utf-8"))
    y = panel_windows(lp, args.n, args.mc, np.random.SeedSequence([args.seed, key, args.n, 0]))
    base = bs.AssessmentConfig(reps=args.reps, model="arma", methods=METHODS, arma_refit_iter=None)
    out = {}
    for label, cfg in (("uncapped (50)", base), (f"capped ({args.cap})", replace(base, arma_refit_iter=args.cap))):
        cover = {m: [] for m in METHODS}
        cpu, limits = [], []
        for k in range(args.mc):
            t0 = time.process_time()
            res = bs.residual_bootstrap(y[k], delay_samples=lp.delay_samples, config=cfg,
                                        seed=np.random.SeedSequence([args.seed, key, args.n, 1, k]))
            est = summarise_bootstrap(res, cfg)["xi"]
            cpu.append(time.process_time() - t0)
            for m in METHODS:
                lo, hi = est.ci[m]
                cover[m].append(lo <= truth <= hi)
            limits.append(est.ci["basic_log"])
        out[label] = (cover, cpu, np.asarray(limits, float))
    print(f"{args.loop}, N = {args.n}, M = {args.mc}, B = {args.reps}, model arma(5,5); coverage ± MC error, %")
    for label, (cover, cpu, _) in out.items():
        cells = []
        for m in METHODS:
            c = float(np.mean(cover[m]))
            cells.append(f"{m} {100 * c:.1f} ± {100 * math.sqrt(c * (1 - c) / args.mc):.1f}")
        print(f"  {label:<14} {', '.join(cells)}; CPU {1e3 * np.median(cpu):.0f} ms / window (median)")
    a, b = out["uncapped (50)"][0]["basic_log"], out[f"capped ({args.cap})"][0]["basic_log"]
    print(f"  basic_log windows that change verdict: {sum(x != z for x, z in zip(a, b))} of {args.mc}")
    la, lb = out["uncapped (50)"][2], out[f"capped ({args.cap})"][2]
    rel = np.abs(lb - la) / np.abs(la)       # the same window and draws: what the cap moves each limit by
    print(f"  basic_log limits moved by the cap: median {100 * np.median(rel):.2f} %, 95th percentile "
          f"{100 * np.quantile(rel, 0.95):.2f} %, largest {100 * rel.max():.2f} % (lower, upper pooled)")


if __name__ == "__main__":
    main()
