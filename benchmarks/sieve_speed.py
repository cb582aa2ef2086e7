"""Sieve bootstrap speed: 3×3 closed loop, N = 3000, 80 coefficients per model, B = 1000.

Ours (:func:`cpa_stream.mismatch.closed_loop_theta`: one VAR, replicates generated
in (channels, block, N) arrays, one factored normal matrix, batched FIR-matrix
inversion) against a straightforward loop that handles one replicate at a time
(resample, regenerate through the VAR, re-estimate Π* and Ω* from scratch, invert).
The loop is timed on a subset of replicates and extrapolated to B — said so in
the output. Run with one BLAS thread::

    OPENBLAS_NUM_THREADS=1 PYTHONPATH=. python benchmarks/sieve_speed.py [--subset 10] [--repeats 3]
"""
from __future__ import annotations

import sys as _sys
from pathlib import Path as _Path

_sys.path.insert(0, str(_Path(__file__).resolve().parents[1]))  # run from a checkout without installing

import argparse
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from cpa_stream.mismatch._var import fit_var, simulate_var  # noqa: E402
from cpa_stream.mismatch.closed_loop import _theta, closed_loop_theta  # noqa: E402
from cpa_stream.mismatch.correlation import estimate_fir, fir_response  # noqa: E402
from cpa_stream.sim.scenarios import get_scenario  # noqa: E402

N, N_COEF, B, BURN = 3000, 80, 1000, 200


def data(seed: int = 1):
    sc = get_scenario("shell-dmc", mismatch="shell-example-1", setpoint_dither_variance=1.0, input_dither_variance=0.0)
    res = sc.simulate(N, seed=seed)
    return res.eps, res.u, res.rd


def per_replicate(eps, u, r, n_rep: int, seed: int = 0) -> np.ndarray:
    """The straightforward way: every replicate on its own, nothing shared but the VAR."""
    rng = np.random.default_rng(seed)
    sig = np.concatenate([eps, u])
    sig = sig - sig.mean(axis=1, keepdims=True)
    g = estimate_fir(sig, r, N_COEF).g
    fitted = fir_response(g, r - r.mean(axis=1, keepdims=True))
    var = fit_var((sig - fitted)[:, N_COEF:], max_order=10)
    e = var.resid - var.resid.mean(axis=0)
    out = []
    for _ in range(n_rep):
        idx = rng.integers(0, e.shape[0], size=N + BURN)
        v = simulate_var(var.coefs, e[idx][None])[0, BURN:].T
        gs = estimate_fir(fitted + v, r, N_COEF).g
        out.append(_theta(gs[: eps.shape[0]], gs[eps.shape[0] :], N_COEF))
    return np.stack(out)


def main(subset: int = 10, repeats: int = 3) -> None:
    """Best of ``repeats`` for both sides (the machine is shared: the minimum is the least disturbed run)."""
    eps, u, r = data()
    ours = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        res = closed_loop_theta(eps, u, r, N_COEF, n_boot=B, seed=0)
        ours.append(time.perf_counter() - t0)
    loops = []
    for k in range(repeats):
        t0 = time.perf_counter()
        per_replicate(eps, u, r, subset, seed=k)
        loops.append((time.perf_counter() - t0) * B / subset)
    ours, loop = min(ours), min(loops)
    print(f"3x3 closed loop, N={N}, {N_COEF} coefficients per model, B={B}, VAR order {res.var_order}")
    print(f"ours (vectorised):        {ours:8.2f} s  (best of {repeats})")
    print(f"per-replicate loop:       {loop:8.2f} s  (best of {repeats} runs of {subset} replicates, "
          f"extrapolated x{B / subset:.0f})")
    print(f"speed-up:                 {loop / ours:8.1f}x   (target >= 20x, ours < 30 s on one core)")
    print("flagged pairs (0-based):", [tuple(map(int, p)) for p in np.argwhere(res.mismatched)])


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--subset", type=int, default=10, help="replicates per timed run of the per-replicate baseline")
    ap.add_argument("--repeats", type=int, default=3, help="timed runs per side (the best is reported)")
    args = ap.parse_args()
    main(args.subset, args.repeats)
