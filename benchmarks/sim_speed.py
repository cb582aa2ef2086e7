"""Simulator speed: vectorised replicate runs against a per-replicate loop measured in the same run.

    OPENBLAS_NUM_THREADS=1 PYTHONPATH=. python benchmarks/sim_speed.py [--reps 1000] [--n 1000]

Prints seconds per replicate and the speed-up ratio over the baseline (the same
engine called once per replicate, ``reps=1``). Timings on a shared machine are
noisy; the ratio is what to compare.
"""
from __future__ import annotations

import sys as _sys
from pathlib import Path as _Path

_sys.path.insert(0, str(_Path(__file__).resolve().parents[1]))  # run from a checkout without installing

import argparse
import time

import numpy as np

from cpa_stream.sim import get_scenario, run_signals


def _per_rep(loop, n, reps, method):
    ny, nu = loop.plant.shape
    rng = np.random.default_rng(0)
    v, r, ud = rng.standard_normal((reps, ny, n)), np.zeros((reps, ny, n)), rng.standard_normal((reps, nu, n))
    t = time.perf_counter()
    run_signals(loop, v, r, ud, method=method)
    batch = (time.perf_counter() - t) / reps
    k = max(3, min(reps, 20))
    t = time.perf_counter()
    for i in range(k):
        run_signals(loop, v[i : i + 1], r[i : i + 1], ud[i : i + 1], method="step")
    single = (time.perf_counter() - t) / k
    return batch, single


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=1000)
    ap.add_argument("--n", type=int, default=1000)
    args = ap.parse_args()
    cases = [("harris-example", None, "filter", args.reps), ("harris-example", None, "step", args.reps),
             ("higher-order-imc", None, "step", args.reps // 4), ("shell-dmc", "shell-example-1", "step", args.reps // 10)]
    print(f"{'scenario':18s} {'method':7s} {'reps':>6s} {'batch s/rep':>12s} {'loop s/rep':>12s} {'speed-up':>9s}")
    for name, mism, method, reps in cases:
        loop = get_scenario(name, mismatch=mism).loop
        batch, single = _per_rep(loop, args.n, reps, method)
        print(f"{name:18s} {method:7s} {reps:6d} {batch:12.2e} {single:12.2e} {single / batch:9.1f}")


if __name__ == "__main__":
    main()
