"""Cost per window of the interval routes, against an in-run baseline (the plain AIC-reselected bootstrap).

    OPENBLAS_NUM_THREADS=1 PYTHONPATH=. python benchmarks/interval_cost.py --reps 1000 --n 1000 --repeat 7

Routes, each timed on the same windows of panel loops (median of ``repeat`` runs,
intervals included, ``assess_window`` end to end):

* ``baseline``: ``AssessmentConfig(reps=B)`` before this change's default
  (AIC order re-selected on every replicate; normal, bc_normal, percentile, bc_percentile);
* ``same-replicates``: the baseline plus basic, basic_log and bca (acceleration included);
* ``kilian``: ``bias_correction="kilian"`` (two fixed-order bootstraps of B);
* ``fdb``: the default methods plus ``fdb_basic_log``, ``fdb_percentile``, ``fdb_grid_log``
  (one second-level replicate per replicate, docs/validation.md#fast-double-bootstrap);
* ``default``: ``AssessmentConfig(reps=B)`` as it is now (the baseline plus basic_log);
* ``grid``: the default methods plus ``grid`` (G = 12 grid points of B_g = 199 constrained
  draws, docs/validation.md#grid-bootstrap); ``grid-radial`` the same on the radial path.

``--routes default,grid`` times a subset.
"""
from __future__ import annotations

import argparse
import statistics
import time


from cpa_stream.assess.assessment import assess_window
from cpa_stream.assess.bootstrap import AssessmentConfig
from cpa_stream.assess.intervals import DEFAULT_METHODS
from cpa_stream.assess.replicates import warm_up
from cpa_stream.validation.panel import get_loop, panel_windows

ROUTES = {
    "baseline": dict(methods=("normal", "bc_normal", "percentile", "bc_percentile")),
    "same-replicates": dict(methods=("normal", "bc_normal", "percentile", "bc_percentile", "basic", "basic_log", "bca")),
    "kilian": dict(methods=("percentile", "bc_percentile", "basic_log"), bias_correction="kilian"),
    "fdb": dict(methods=("normal", "bc_normal", "percentile", "bc_percentile", "basic_log", "fdb_basic_log",
                         "fdb_percentile", "fdb_grid_log")),
    "default": dict(),
    "grid": dict(methods=DEFAULT_METHODS + ("grid",)),
    "grid-radial": dict(methods=DEFAULT_METHODS + ("grid",), grid_path="radial"),
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=1000)
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--loops", default="pi-integrated,sluggish,oscillating")
    ap.add_argument("--routes", default=",".join(ROUTES), help=f"comma-separated subset of {', '.join(ROUTES)}")
    args = ap.parse_args()
    routes = {r: ROUTES[r] for r in args.routes.split(",")}
    warm_up()
    for name in args.loops.split(","):
        loop = get_loop(name)
        y = panel_windows(loop, args.n, 1, seed=11)[0]
        line = [f"{name:16s}"]
        for route, kw in routes.items():
            cfg = AssessmentConfig(reps=args.reps, **kw)
            assess_window(y, delay_samples=loop.delay_samples, config=cfg, seed=0)  # warm
            ts = []
            for r in range(args.repeat):
                t0 = time.perf_counter()
                assess_window(y, delay_samples=loop.delay_samples, config=cfg, seed=r)
                ts.append(time.perf_counter() - t0)
            line.append(f"{route} {1e3 * statistics.median(ts):7.1f} ms")
        print("  ".join(line), flush=True)


if __name__ == "__main__":
    main()
