"""Batched AR fits and per-row AIC order selection vs statsmodels and the naive lag tensor.

The residual bootstrap's hot path: B replicates of N samples, order re-selected
by AIC over 1..20 on every replicate (docs/methods.md#order-selection). Three things are timed in this
process on one BLAS thread, so every ratio compares runs on the same machine in
the same run:

* ``select_ar_order(y, 20)`` on the full (B, N) batch, against a statsmodels
  ``ar_select_order(maxlag=20, ic="aic", trend="n")`` + ``AutoReg(..., hold_back=20).fit()``
  loop timed on ``--sm-rows`` rows and extrapolated to B (said so in the output);
* ``fit_ar(y, p)`` for fixed p, against the seed implementation (an einsum over
  the (B, N, p) lag tensor, then ``np.linalg.solve``) on the same batch;
* the split of ``select_ar_order`` into its stages.

Times are the median of ``--repeat`` runs; on a shared machine they are noisy,
the ratios less so. The stated budget is 60 ms for the selection at B = 2000,
N = 1000 (the whole bootstrap has 100 ms).

Usage::

    python benchmarks/ar_fit_speed.py [--reps 2000] [--n 1000] [--max-order 20] [--sm-rows 40]
"""
from __future__ import annotations

import sys as _sys
from pathlib import Path as _Path

_sys.path.insert(0, str(_Path(__file__).resolve().parents[1]))  # run from a checkout without installing
_sys.path.insert(0, str(_Path(__file__).resolve().parent))
from timing import median_time  # noqa: E402  (benchmarks/timing.py, beside this script)

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402
from scipy.signal import lfilter  # noqa: E402
from statsmodels.tsa.ar_model import AutoReg, ar_select_order  # noqa: E402

from cpa_stream.models import ar as ar_mod  # noqa: E402
from cpa_stream.models.ar import fit_ar  # noqa: E402
from cpa_stream.models.ar_select import (
    information_criterion,
    nested_coefficients,
    nested_ls,
    select_ar_order,
)  # noqa: E402


def simulate(reps: int, n: int, seed: int) -> np.ndarray:
    """ARMA(3,1) rows with a non-zero mean: AIC picks orders around 4-8."""
    e = np.random.default_rng(seed).standard_normal((reps, n + 200))
    return lfilter([1.0, 0.5], [1.0, -0.6, 0.3, -0.1], e, axis=1)[:, 200:] + 2.0



def seed_fit_ar(y: np.ndarray, p: int) -> np.ndarray:
    """The seed's fixed-order LS fit: (B, nobs, p) lag tensor, einsum Gram, solve."""
    x = y - y.mean(axis=1, keepdims=True)
    n = x.shape[1]
    target = x[:, p:]
    lags = np.stack([x[:, p - i : n - i] for i in range(1, p + 1)], axis=2)
    gram = np.einsum("bti,btj->bij", lags, lags)
    rhs = np.einsum("bti,bt->bi", lags, target)
    phi = np.linalg.solve(gram, rhs[..., None])[..., 0]
    resid = target - np.einsum("bti,bi->bt", lags, phi)
    return np.concatenate([np.ones((x.shape[0], 1)), -phi], axis=1), resid


def statsmodels_select(y: np.ndarray, max_order: int) -> tuple[float, np.ndarray]:
    """Seconds per row of ar_select_order + the common-hold-back refit, and the orders chosen."""
    orders = []
    start = time.perf_counter()
    for row in y:
        x = row - row.mean()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            sel = ar_select_order(x, maxlag=max_order, ic="aic", trend="n")
        m = len(sel.ar_lags) if sel.ar_lags else 0
        if m:
            AutoReg(x, lags=m, trend="n", hold_back=max_order).fit()
        orders.append(m)
    return (time.perf_counter() - start) / y.shape[0], np.array(orders)


def stages(y: np.ndarray, pmax: int, repeat: int) -> dict[str, float]:
    """Median seconds of each stage of select_ar_order (same calls, run one by one)."""
    blocks = ar_mod.prepare_blocks(y, pmax, pmax, demean=True, difference=0)
    gram = ar_mod.block_gram(blocks, pmax, pmax)
    chol, rss = nested_ls(gram)
    nobs = y.shape[1] - pmax
    order = np.argmin(information_criterion(rss[:, 1:] / nobs, nobs), axis=1) + 1
    poly = nested_coefficients(chol, order)
    return {
        "validate, demean, rfft, lag products (row blocks)": median_time(
            lambda: ar_mod.prepare_blocks(y, pmax, pmax, demean=True, difference=0), repeat),
        "Gram edge corrections": median_time(lambda: ar_mod.block_gram(blocks, pmax, pmax), repeat),
        "Cholesky, nested RSS": median_time(lambda: nested_ls(gram), repeat),
        "coefficients": median_time(lambda: nested_coefficients(chol, order), repeat),
        "residuals (FFT, row blocks)": median_time(lambda: ar_mod.block_residuals(blocks, poly, pmax), repeat),
    }


def main(reps: int, n: int, max_order: int, sm_rows: int, repeat: int, seed: int) -> None:
    y = simulate(reps, n, seed)
    print(f"B = {reps}, N = {n}, max_order = {max_order}, OPENBLAS_NUM_THREADS = "
          f"{os.environ.get('OPENBLAS_NUM_THREADS')}, median of {repeat} runs")

    ours = median_time(lambda: select_ar_order(y, max_order), repeat)
    bare = median_time(lambda: select_ar_order(y, max_order, residuals=False), repeat)
    fft_pair = median_time(lambda: np.fft.irfft(np.fft.rfft(y, n=ar_mod.fft_length(n + max_order), axis=1),
                                                axis=1), repeat)
    sm_per_row, sm_orders = statsmodels_select(y[:sm_rows], max_order)
    agree = np.mean(select_ar_order(y[:sm_rows], max_order).order == sm_orders)
    print("\nAIC order selection over 1..max_order, every row")
    print(f"  cpa_stream select_ar_order (batched):  {ours * 1e3:8.2f} ms  (budget 60 ms)")
    print(f"  ... with residuals=False:              {bare * 1e3:8.2f} ms")
    print(f"  yardstick: one rfft + irfft of the batch {fft_pair * 1e3:6.2f} ms "
          f"(selection = {ours / fft_pair:.1f} of them)")
    print(f"  statsmodels loop, {sm_rows} rows x {reps / sm_rows:.0f} (extrapolated): "
          f"{sm_per_row * reps * 1e3:8.1f} ms  ({sm_per_row * 1e3:.2f} ms per row)")
    print(f"  ratio statsmodels / ours: {sm_per_row * reps / ours:8.1f}x; same order chosen on "
          f"{agree:.0%} of the {sm_rows} rows")

    print("\nFixed-order least squares, full batch")
    for p in (2, max_order):
        fast = median_time(lambda: fit_ar(y, p), repeat)
        naive = median_time(lambda: seed_fit_ar(y, p), max(1, repeat // 3))
        print(f"  AR({p:2d}): fit_ar {fast * 1e3:7.2f} ms, seed lag-tensor einsum {naive * 1e3:7.1f} ms, "
              f"ratio {naive / fast:5.1f}x")

    print("\nselect_ar_order stages")
    for name, sec in stages(y, max_order, repeat).items():
        print(f"  {name:50s} {sec * 1e3:7.2f} ms")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=2000)
    parser.add_argument("--n", type=int, default=1000)
    parser.add_argument("--max-order", type=int, default=20)
    parser.add_argument("--sm-rows", type=int, default=40)
    parser.add_argument("--repeat", type=int, default=15)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    main(args.reps, args.n, args.max_order, args.sm_rows, args.repeat, args.seed)
