"""Speed of the residual bootstrap vs the obvious per-replicate statsmodels loop.

One window of the worked-example closed loop (docs/methods.md#worked-example),
N samples; every case runs ours and the baseline in this process, on the same
data, one BLAS thread, and prints the ratio (targets from the Foundation issue):

(a) B = 2000, AR order re-selected by AIC over 1..20 on every replicate, all
    interval methods but bootstrap_t — baseline: per replicate
    ``ar_select_order(maxlag=20, ic="aic")`` + ``AutoReg`` fit. Target ≥ 300×, ours ≤ 100 ms median.
    Then the same window against the replicate path before the fused kernels
    (``benchmarks/bootstrap_reference.py``), the two interleaved run by run:
    target ours ≤ 50 ms median on one core (issue 19).
(b) B = 2000, fixed AR(10) — baseline: ``AutoReg(lags=10).fit()`` per replicate. Target ≥ 100×.
(c) B = 1000, ARMA(5,5) — baseline: ``ARIMA(order=(5,0,5)).fit()`` per replicate. Target ≥ 100×.

The baselines are timed on a subset of replicates and extrapolated linearly to B
(the output says how many). Both sides generate the replicate series the same
way (draw + lfilter through the window model) and compute ξ and τ_s with
:mod:`cpa_stream.assess.indices`, so the ratio measures the fitting strategy. A stage
profile of our side (draws, filter, refit, indices, intervals) is printed for (a) and (b); for AR it
also times the series path (``filter_shared`` + FFT lag products) on the same innovations.

Usage::

    OPENBLAS_NUM_THREADS=1 python benchmarks/bootstrap_speed.py [--repeat 5] [--subset 40] [--skip-arma] [--against-old]
"""
from __future__ import annotations

import sys as _sys
from pathlib import Path as _Path

_sys.path.insert(0, str(_Path(__file__).resolve().parents[1]))  # run from a checkout without installing
_sys.path.insert(0, str(_Path(__file__).resolve().parent))
from timing import median_time, median_times  # noqa: E402  (benchmarks/timing.py, beside this script)
import bootstrap_reference  # noqa: E402  (the replicate path before the fused kernels)

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402
from scipy.signal import lfilter  # noqa: E402
from statsmodels.tsa.ar_model import AutoReg, ar_select_order  # noqa: E402
from statsmodels.tsa.arima.model import ARIMA  # noqa: E402

from cpa_stream.models import ar as ar_module  # noqa: E402
from cpa_stream.assess import bootstrap as bs  # noqa: E402
from cpa_stream.assess.assessment import AssessmentConfig, assess_window, summarise_bootstrap  # noqa: E402
from cpa_stream.models.ar_select import select_ar_order_products  # noqa: E402
from cpa_stream.assess.indices import closed_loop_indices, harris_index, settling_time  # noqa: E402
from cpa_stream.assess.replicates import shared_model_products  # noqa: E402
from cpa_stream.assess.resample_indices import resample_indices  # noqa: E402

DELAY = 4
METHODS = ("normal", "bc_normal", "percentile", "bc_percentile")


def window(n: int, seed: int) -> np.ndarray:
    ctrl_den = np.array([0.33, -0.1, 0.0, 0.0, -0.23])
    num = np.convolve([1, -0.4], ctrl_den)
    den = np.convolve([1, -0.67], ctrl_den) + np.r_[0, 0, 0, 0, 0.33 * 0.7, -0.33 * 0.47]
    a = np.random.default_rng(seed).normal(0.0, 0.6, n + 500)
    return lfilter(num / num[0], den / den[0], a)[500:]



def _replicate_series(y: np.ndarray, config: AssessmentConfig, count: int, seed: int) -> np.ndarray:
    """The first ``count`` replicate series exactly as ours generates them."""
    point, _ = bs._point_fit(y, config)
    burn = bs._burn_in(point.ar[0], point.ma[0], config)
    e = bs._draw(np.random.default_rng(seed), point.resid, point.sigma2, (count, y.size + burn), config.draw)
    return bs.filter_shared(point.ar[0], point.ma[0], e)[:, burn:]


def loop_seconds(y: np.ndarray, config: AssessmentConfig, subset: int, fit_one) -> float:
    """Seconds per replicate of the obvious loop: generate, fit with statsmodels, compute ξ and τ_s."""
    start = time.perf_counter()
    series = _replicate_series(y, config, subset, seed=1)
    for row in series:
        ar, ma = fit_one(row - row.mean())
        harris_index(ar, ma, DELAY)
        settling_time(ar, ma, config.threshold)
    return (time.perf_counter() - start) / subset


def _autoreg_aic(x):
    sel = ar_select_order(x, maxlag=20, ic="aic", trend="n")
    lags = sel.ar_lags or []
    if not lags:
        return np.ones(1), None
    res = AutoReg(x, lags=lags, trend="n").fit()
    phi = np.zeros(max(lags))
    phi[np.asarray(lags) - 1] = res.params
    return np.r_[1.0, -phi], None


def _autoreg_10(x):
    return np.r_[1.0, -AutoReg(x, lags=10, trend="n").fit().params], None


def _arima_55(x):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = ARIMA(x, order=(5, 0, 5), trend="n").fit()
    return np.r_[1.0, -res.arparams], np.r_[1.0, res.maparams]


def report(name: str, ours_s: float, loop_per_rep_s: float, reps: int, subset: int, target: float, cap_ms=None) -> None:
    loop_s = loop_per_rep_s * reps
    ratio = loop_s / ours_s
    verdict = "meets" if ratio >= target and (cap_ms is None or ours_s * 1e3 <= cap_ms) else "MISSES"
    cap = f", ours ≤ {cap_ms} ms" if cap_ms else ""
    print(
        f"{name}: ours {ours_s * 1e3:8.1f} ms median | loop {loop_s:8.2f} s "
        f"(timed {subset} replicates, extrapolated to {reps}) | ratio {ratio:7.1f}x "
        f"[target ≥ {target:.0f}x{cap}: {verdict}]"
    )


def profile_stages(y: np.ndarray, config: AssessmentConfig, repeat: int) -> None:
    """Median ms of each stage of our side (the parts this module owns vs the fitter)."""
    point, fixed = bs._point_fit(y, config)
    burn = bs._burn_in(point.ar[0], point.ma[0], config)
    rng = np.random.default_rng(0)
    res = bs.residual_bootstrap(y, delay_samples=DELAY, config=config, seed=0)
    if config.model == "ar" and "bootstrap_t" not in config.methods:   # the lag-product path
        shape = (y.size + burn, config.reps)
        p = config.max_order if fixed is None else fixed
        centred = point.resid[0] - point.resid[0].mean()
        idx = resample_indices(rng, centred.size, shape)
        e = centred[idx]
        prod = shared_model_products(point.ar[0], point.ma[0], centred, index=idx, burn=burn, max_lag=p, hold_back=p)
        refit = (lambda: ar_module.fit_ar_products(prod, p)) if fixed is not None else \
            (lambda: select_ar_order_products(prod, p))
        fit = refit()
        e_rows = np.ascontiguousarray(e.T)
        stages = {
            "resampling indices (N+Nb, B)": lambda: resample_indices(rng, centred.size, shape),
            "  same by Generator.integers": lambda: rng.integers(0, centred.size, size=shape, dtype=np.int32),
            "gather + filter + lag products": lambda: shared_model_products(
                point.ar[0], point.ma[0], centred, index=idx, burn=burn, max_lag=p, hold_back=p),
            "  old: gather (numpy)": lambda: centred[idx],
            "  old: filter + lag products": lambda: bootstrap_reference.old_products(point.ar[0], point.ma[0], e, burn, p),
            "  same by the series path": lambda: ar_module.prepare_blocks(
                bs.filter_shared(point.ar[0], point.ma[0], e_rows)[:, burn:], p, p, demean=True, difference=0),
            "refit from lag products": refit,
            "  old: refit (numpy batched)": lambda: bootstrap_reference.old_refit(prod, p, fixed is not None),
        }
    else:
        shape = (config.reps, y.size + burn)
        e = bs._draw(rng, point.resid, point.sigma2, shape, config.draw)
        ystar = bs.filter_shared(point.ar[0], point.ma[0], e)[:, burn:]
        fit = bs._fit(ystar, config, fixed, residuals=False)
        stages = {
            "draw (B, N+Nb)": lambda: bs._draw(rng, point.resid, point.sigma2, shape, config.draw),
            "filter Ĉ/Â (shared recursion)": lambda: bs.filter_shared(point.ar[0], point.ma[0], e),
            "refit (ar.py)": lambda: bs._fit(ystar, config, fixed, residuals=False),
        }
    stages.update({
        "ξ, η, τ_s (indices.closed_loop_indices)": lambda: closed_loop_indices(
            fit.ar, np.ones((fit.ar.shape[0], 1)), delay_samples=DELAY, threshold=config.threshold),
        "intervals (3 indices)": lambda: summarise_bootstrap(res, config),
    })
    print(f"  stage profile ({bs._model_name(config, int(point.order[0]))}, order={config.order}), median ms:")
    for label, t in median_times(stages, repeat).items():
        print(f"    {label:34s} {t * 1e3:8.2f}")


def against_old_path(y: np.ndarray, config: AssessmentConfig, repeat: int, cap_ms: float) -> None:
    """Ours against the replicate path before the fused kernels, interleaved; same seed, same replicates."""
    def old(run=assess_window):
        saved = bs._replicate_fits
        bs._replicate_fits = bootstrap_reference.replicate_fits
        try:
            return run(y, delay_samples=DELAY, config=config, seed=0)
        finally:
            bs._replicate_fits = saved
    new, ref = bs.residual_bootstrap(y, delay_samples=DELAY, config=config, seed=0), old(bs.residual_bootstrap)
    xi_rel = float(np.nanmax(np.abs(new.replicates["xi"] / ref.replicates["xi"] - 1)))
    same_orders = bool((new.replicate_orders == ref.replicate_orders).all())
    print(f"    same seed, both paths: replicate orders equal {same_orders}, settling times equal "
          f"{np.array_equal(new.replicates['settling_time'], ref.replicates['settling_time'], equal_nan=True)}, "
          f"xi to {xi_rel:.1e} relative")
    fns = {"ours": lambda: assess_window(y, delay_samples=DELAY, config=config, seed=0), "old": old}
    for what, clock in (("wall", time.perf_counter), ("CPU", time.process_time)):
        t = median_times(fns, repeat, clock)
        verdict = "meets" if t["ours"] * 1e3 <= cap_ms else "MISSES"
        print(f"    vs the old replicate path (interleaved, {repeat} runs each), {what}: ours {t['ours'] * 1e3:6.1f} ms | "
              f"old {t['old'] * 1e3:6.1f} ms median | old/ours {t['old'] / t['ours']:4.2f}x "
              f"[target ours ≤ {cap_ms:.0f} ms: {verdict}]")
    print(f"    load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")


def main(repeat: int, subset: int, skip_arma: bool, n: int, old_only: bool = False) -> None:
    y = window(n, seed=0)
    print(f"N = {n}, OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}, repeat {repeat} (timings on a shared machine are noisy)")
    cfg = AssessmentConfig(reps=2000, order="aic", max_order=20, methods=METHODS)
    if old_only:
        print("(a) AIC 1..20 every replicate, B=2000")
        against_old_path(y, cfg, repeat, 50)
        return
    ours = median_time(lambda: assess_window(y, delay_samples=DELAY, config=cfg, seed=0), repeat)
    report("(a) AIC 1..20 every replicate, B=2000", ours, loop_seconds(y, cfg, max(4, subset // 4), _autoreg_aic), 2000, max(4, subset // 4), 300, 100)
    against_old_path(y, cfg, max(repeat, 9), 50)
    profile_stages(y, cfg, repeat)
    cfg = AssessmentConfig(reps=2000, order=10, methods=METHODS)
    ours = median_time(lambda: assess_window(y, delay_samples=DELAY, config=cfg, seed=0), repeat)
    report("(b) fixed AR(10), B=2000              ", ours, loop_seconds(y, cfg, subset, _autoreg_10), 2000, subset, 100)
    profile_stages(y, cfg, repeat)
    if skip_arma:
        return
    cfg = AssessmentConfig(reps=1000, model="arma", arma_order=(5, 5), methods=METHODS)
    ours = median_time(lambda: assess_window(y, delay_samples=DELAY, config=cfg, seed=0), max(1, repeat // 2))
    report("(c) ARMA(5,5), B=1000                 ", ours, loop_seconds(y, cfg, 3, _arima_55), 1000, 3, 100)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5, help="timed runs of our side (median)")
    parser.add_argument("--subset", type=int, default=40, help="baseline replicates timed for (b); (a) uses a quarter")
    parser.add_argument("--n", type=int, default=1000, help="window length")
    parser.add_argument("--skip-arma", action="store_true", help="skip case (c) (slow statsmodels ARIMA baseline)")
    parser.add_argument("--against-old", action="store_true",
                        help="only case (a) against the replicate path before the fused kernels")
    args = parser.parse_args()
    main(args.repeat, args.subset, args.skip_arma, args.n, args.against_old)
