"""Batched ARMA(5,5) CSS fit vs a statsmodels ``ARIMA(order=(5,0,5)).fit()`` loop.

Data: B replicates of the worked-example closed loop (docs/methods.md#worked-example, an MA zero on
the unit circle), N samples each. statsmodels is timed on a subset of fits and
extrapolated to B (said so in the output); both run in this process, one BLAS
thread, so the ratio is measured on the same machine in the same run.

Bootstrap refits (``--refits``): B replicates generated from one window's ARMA(5,5)
fit exactly as :func:`cpa_stream.assess.bootstrap.residual_bootstrap` does, refitted
warm-started from that fit, by the compiled kernel (:mod:`cpa_stream.models.arma_css`,
what ``fit_arma`` runs) and by the numpy reference of the same iteration
(:func:`cpa_stream.models.arma.refine` on :func:`cpa_stream.models.arma.css_objective`, the
path before the kernel) in the same run: seconds, ratio, and agreement of the
objective and ξ.

Also measures the design choice in :func:`cpa_stream.models.arma._css_pass`: recursive
filtering with a *different* ``C`` per row, as ``scipy.signal.lfilter`` per row
vs a Python loop over time vectorised across rows.

Usage::

    python benchmarks/arma_speed.py [--reps 1000] [--n 1000] [--sm-fits 8] [--ml-reps 50]
    python benchmarks/arma_speed.py --refits [--reps 1000] [--n 1000] [--repeat 3]
"""
from __future__ import annotations

import sys as _sys
from pathlib import Path as _Path

_sys.path.insert(0, str(_Path(__file__).resolve().parents[1]))  # run from a checkout without installing

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402
from scipy.signal import lfilter  # noqa: E402
from statsmodels.tsa.arima.model import ARIMA  # noqa: E402

from cpa_stream.assess import bootstrap as bs  # noqa: E402
from cpa_stream.assess.indices import harris_index  # noqa: E402
from cpa_stream.models import arma as arma_module  # noqa: E402
from cpa_stream.models.arma import fit_arma  # noqa: E402
from cpa_stream.models.arma_css import refine_css  # noqa: E402


def worked_example_loop() -> tuple[np.ndarray, np.ndarray]:
    """``(A, C)`` of the closed loop ``y = C/A a`` (docs/methods.md#worked-example)."""
    ctrl_den = np.array([0.33, -0.1, 0.0, 0.0, -0.23])
    num = np.convolve([1, -0.4], ctrl_den)
    den = np.convolve([1, -0.67], ctrl_den) + np.r_[0, 0, 0, 0, 0.33 * 0.7, -0.33 * 0.47]
    return den / den[0], num / num[0]


def simulate(reps: int, n: int, seed: int) -> np.ndarray:
    ar, ma = worked_example_loop()
    a = np.random.default_rng(seed).normal(0.0, 0.6, (reps, n + 500))
    return lfilter(ma, ar, a, axis=1)[:, 500:]


def time_statsmodels(y: np.ndarray, fits: int) -> tuple[float, np.ndarray]:
    """Seconds per ``ARIMA(5,0,5).fit()`` (default options) and the ξ of each fit."""
    xi = []
    start = time.perf_counter()
    for row in y[:fits]:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = ARIMA(row - row.mean(), order=(5, 0, 5), trend="n").fit()
        xi.append(harris_index(np.r_[1.0, -res.arparams], np.r_[1.0, res.maparams], 4))
    return (time.perf_counter() - start) / fits, np.array(xi)


def filter_per_row(x: np.ndarray, ma: np.ndarray) -> np.ndarray:
    """x: (B, ch, N); one ``lfilter`` call per row over its (ch, N) block."""
    return np.stack([lfilter([1.0], ma[b], x[b], axis=-1) for b in range(x.shape[0])])


def filter_time_loop(x: np.ndarray, ma: np.ndarray) -> np.ndarray:
    """x: (B, ch, N); loop over time, each step vectorised across rows and channels."""
    bsz, ch, n = x.shape
    q = ma.shape[1] - 1
    xt = np.ascontiguousarray(x.transpose(0, 2, 1))  # (B, N, ch)
    out = np.zeros((bsz, n + q, ch))
    crev = np.ascontiguousarray(ma[:, :0:-1])[:, None, :]  # (B, 1, q): c_q … c_1
    for t in range(n):
        out[:, t + q] = xt[:, t] - (crev @ out[:, t : t + q])[:, 0]
    return out[:, q:].transpose(0, 2, 1)


def compare_filters(reps: int, n: int, seed: int) -> tuple[float, float]:
    rng = np.random.default_rng(seed)
    x = rng.standard_normal((reps, 6, n))  # residual + 5 AR-derivative channels, as for ARMA(5,5)
    ma = np.c_[np.ones(reps), rng.uniform(-0.15, 0.15, (reps, 5))]
    t0 = time.perf_counter()
    a = filter_per_row(x, ma)
    t1 = time.perf_counter()
    b = filter_time_loop(x, ma)
    t2 = time.perf_counter()
    assert np.allclose(a, b), "the two filter implementations disagree"
    return t1 - t0, t2 - t1


def time_ml(y: np.ndarray, xi_sm: np.ndarray) -> float:
    """``method="ml"`` (the same estimator as statsmodels) on a subset of rows."""
    t0 = time.perf_counter()
    fit = fit_arma(y, 5, 5, method="ml")
    per_fit = (time.perf_counter() - t0) / y.shape[0]
    xi = harris_index(fit.ar, fit.ma, 4)[: xi_sm.size]
    rel = np.abs(xi / xi_sm - 1)
    print(f"  cpa_stream fit_arma(method='ml') on {y.shape[0]} rows: {per_fit * 1e3:7.1f} ms per fit "
          f"({fit.converged.mean():.0%} converged); xi vs statsmodels: median |rel diff| {np.median(rel):.2%}, "
          f"max {rel.max():.2%}")
    return per_fit


def main(reps: int = 1000, n: int = 1000, sm_fits: int = 8, seed: int = 0, ml_reps: int = 50) -> None:
    y = simulate(reps, n, seed)
    t0 = time.perf_counter()
    fit = fit_arma(y, 5, 5)
    ours = time.perf_counter() - t0
    xi = harris_index(fit.ar, fit.ma, 4)
    per_fit, xi_sm = time_statsmodels(y, sm_fits)
    sm_total = per_fit * reps
    print(f"ARMA(5,5), B = {reps} replicates of N = {n} (worked-example closed loop, one BLAS thread)")
    print(f"  cpa_stream fit_arma (CSS, batched):  {ours:8.2f} s  "
          f"({fit.converged.mean():.1%} converged, n_iter = {fit.n_iter})")
    print(f"  statsmodels ARIMA(5,0,5).fit() loop: {sm_total:8.1f} s  "
          f"(EXTRAPOLATED from {sm_fits} fits at {per_fit:.3f} s each)")
    print(f"  speed-up: {sm_total / ours:6.0f}x   (target >= 100x)")
    rel = np.abs(xi[:sm_fits] / xi_sm - 1)
    print(f"  xi, CSS vs statsmodels ML on those {sm_fits} fits: median |rel diff| {np.median(rel):.2%}, "
          f"max {rel.max():.2%};  mean xi over all B: {xi.mean():.3f} (truth 1.516)")
    if ml_reps:
        ml_per_fit = time_ml(y[: max(ml_reps, sm_fits)], xi_sm)
        print(f"  ML speed-up per fit vs statsmodels: {per_fit / ml_per_fit:5.1f}x")
    per_row, time_loop = compare_filters(reps, n, seed)
    print(f"Recursive 1/C filter, different C per row, (B, 6, N) = ({reps}, 6, {n}):")
    print(f"  lfilter per row: {per_row * 1e3:7.1f} ms   time loop vectorised over rows: {time_loop * 1e3:7.1f} ms")


def bootstrap_refits(reps: int, n: int, seed: int, repeat: int) -> None:
    """Warm-started ARMA(5,5) refits of B bootstrap replicates: compiled kernel vs the numpy reference."""
    y = simulate(1, n, seed)[0]
    cfg = bs.AssessmentConfig(reps=reps, model="arma", arma_order=(5, 5))
    point, _ = bs._point_fit(y, cfg)
    burn = bs._burn_in(point.ar[0], point.ma[0], cfg)
    e = bs._draw(np.random.default_rng(seed + 1), point.resid, point.sigma2, (reps, n + burn), cfg.draw)
    ystar = bs.filter_shared(point.ar[0], point.ma[0], e)[:, burn:]
    x = ystar - ystar.mean(axis=1, keepdims=True)
    theta0 = arma_module._start_params(x, 5, 5, (point.ar, point.ma))
    bound = arma_module._kappa_bound(5, 10)
    refine_css(x[:2], 5, 5, 5, theta0[:2], 50, 1e-8, bound)  # compile / load the kernel outside the timing
    new_s, old_s, new_cpu, old_cpu = [], [], [], []
    for _ in range(repeat):  # interleaved, so both sides see the same machine load
        t0, c0 = time.perf_counter(), time.process_time()
        th, resid, conv, _ = refine_css(x, 5, 5, 5, theta0, 50, 1e-8, bound)
        new_s.append(time.perf_counter() - t0)
        new_cpu.append(time.process_time() - c0)
        t0, c0 = time.perf_counter(), time.process_time()
        th0, resid0, conv0, _ = arma_module.refine(arma_module.css_objective(x, 5, 5), theta0.copy(), 5, 50, 1e-8)
        old_s.append(time.perf_counter() - t0)
        old_cpu.append(time.process_time() - c0)
    t0 = time.perf_counter()
    fit_arma(ystar, 5, 5, start=(point.ar, point.ma))
    fit_s = time.perf_counter() - t0
    s, s0 = np.sum(resid**2, axis=1), np.sum(resid0**2, axis=1)
    xi = harris_index(*arma_module._split(th, 5), 4)
    xi0 = harris_index(*arma_module._split(th0, 5), 4)
    ds, dx = np.abs(s / s0 - 1), np.abs(xi / xi0 - 1)
    new, old = float(np.median(new_s)), float(np.median(old_s))
    print(f"ARMA(5,5) bootstrap refits, B = {reps}, N = {n}, warm start from the window fit (one BLAS thread)")
    print(f"  compiled (arma_css.refine_css):   {new:7.3f} s wall, {np.median(new_cpu):7.3f} s CPU, median of "
          f"{repeat}   [target <= 0.5 s]")
    print(f"  numpy reference (arma.refine):    {old:7.3f} s wall, {np.median(old_cpu):7.3f} s CPU, median of {repeat}")
    print(f"  ratio: {old / new:5.1f}x;  fit_arma(..., start=point) end to end: {fit_s:.3f} s")
    print(f"  agreement: S rel diff median {np.median(ds):.1e}, max {ds.max():.1e}; xi rel diff median "
          f"{np.median(dx):.1e}, 99 % {np.quantile(dx, 0.99):.1e}, max {dx.max():.1e}; converged "
          f"{conv.mean():.1%} vs {conv0.mean():.1%}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=1000, help="replicates B (default 1000)")
    parser.add_argument("--n", type=int, default=1000, help="samples per replicate N (default 1000)")
    parser.add_argument("--sm-fits", type=int, default=8, help="statsmodels fits timed (default 8)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--ml-reps", type=int, default=50, help="rows fitted with method='ml' (0: skip)")
    parser.add_argument("--refits", action="store_true", help="only the bootstrap-refit comparison (kernel vs numpy)")
    parser.add_argument("--repeat", type=int, default=3, help="with --refits: timed runs of each side (median)")
    args = parser.parse_args()
    if args.refits:
        bootstrap_refits(args.reps, args.n, args.seed, args.repeat)
    else:
        main(args.reps, args.n, args.sm_fits, args.seed, args.ml_reps)
