"""Bootstrap-t on log(ξ − 1) studentized by the normal-method variance (T2.7), on panel windows: a prototype.

The nested bootstrap-t (``studentized_log``) costs 25× a window; this studentizes
each replicate instead by the *analytic* standard error at that replicate's own
fitted model (the thesis's normal method, Eq T2.7, which depends on the model
only), and the window by the same formula at the window's model (Hall 1992:
any consistent σ̂ serves, as long as both levels use the same one):

    T*_j = (g(ξ*_j) − g(ξ̂)) / se_g(model*_j),   CI_g = [ĝ − T*_(0.975) se_g(model̂), ĝ − T*_(0.025) se_g(model̂)]

with ``g = log(ξ − 1)`` and ``se_g = se_ξ / (ξ − 1)``. Why it could help on
``sluggish``: there the bootstrap spread correlates +0.8 with ĝ over windows
(docs/validation.md#fast-double-bootstrap), the scale of the root depends on the
parameter, which is what studentizing removes.

Not a core method (it was not adopted): it reaches into the bootstrap's private
helpers for the replicate models, which :class:`BootstrapResult` does not keep. The
windows, seeds and replicates are exactly the panel's (``basic_log`` here equals
the panel's window by window).

    OPENBLAS_NUM_THREADS=1 PYTHONPATH=. python benchmarks/studentized_nm_study.py --loop sluggish --n 200 --mc 200
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from cpa_stream.assess import bootstrap as bs
from cpa_stream.assess.intervals import TRANSFORMS, basic_log_interval, order_statistic
from cpa_stream.models.lagpoly import is_stable
from cpa_stream.validation.panel import get_loop, panel_truth
from cpa_stream.validation.panel_study import bootstrap_seed, study_windows


def nm_var_rows(ar: np.ndarray, ma: np.ndarray, b: int, nobs: int, lags: int) -> np.ndarray:
    """Normal-method ``Var(ξ̂)`` (T2.7) of many models at once (rows of ``ar``, ``ma``).

    Equal to :func:`cpa_stream.assess.analytic.normal_method_variance` row by row (to
    rounding, with the autocorrelations truncated at ``lags``).
    """
    rows, length = ar.shape[0], 2 * lags + 8
    imp = np.zeros((rows, length))
    imp[:, 0] = 1.0
    psi = bs.filter_rows(ar, ma, imp)
    nfft = 1 << int(np.ceil(np.log2(2 * length)))
    spec = np.fft.rfft(psi, nfft, axis=1)
    gam = np.fft.irfft(spec * np.conj(spec), nfft, axis=1)[:, :lags + 1]
    rho = gam / gam[:, :1]
    head_psi = psi[:, :b]
    xi = gam[:, 0] / np.sum(head_psi ** 2, axis=1)
    ge = np.stack([np.sum(head_psi[:, :b - k] * head_psi[:, k:], axis=1) for k in range(b)], axis=1)
    head = np.sum((rho[:, 1:b] - ge[:, 1:b] / ge[:, :1]) ** 2, axis=1)
    return 4.0 / nobs * xi ** 2 * (head + np.sum(rho[:, b:] ** 2, axis=1))


def nm_se_rows(ar: np.ndarray, ma: np.ndarray, b: int, nobs: int) -> np.ndarray:
    """``se(ξ̂)`` by the normal method per row; NaN for an unstable or non-finite model."""
    ok = np.isfinite(ar).all(1) & np.isfinite(ma).all(1)
    ok[ok] = np.asarray(is_stable(ar[ok]), bool)
    out = np.full(ar.shape[0], np.nan)
    if ok.any():
        r = max(bs._max_radius(ar[ok]), 1e-3)
        lags = int(min(4000, max(64, np.ceil(np.log(1e-12) / (2 * np.log(r))))))
        out[ok] = np.sqrt(nm_var_rows(ar[ok], ma[ok], b, nobs, lags))
    return out


def window_intervals(y: np.ndarray, loop: str, n: int, k: int, seed: int, cfg: bs.AssessmentConfig, b: int):
    """``basic_log`` and the normal-method bootstrap-t of one panel window (the panel's replicates)."""
    rng = np.random.default_rng(bootstrap_seed(loop, n, k, seed))
    point, fixed = bs._point_fit(y, cfg)                 # the steps of residual_bootstrap, in its order
    est = float(bs._statistics(point, b, cfg.threshold)["xi"][0])
    burn = bs._burn_in(point.ar[0], point.ma[0], cfg)
    rf = bs._replicate_fits(point, cfg, fixed, rng, n, burn)
    xs = bs._statistics(rf, b, cfg.threshold)["xi"]
    g, ginv = TRANSFORMS["xi"]
    basic = basic_log_interval(est, xs[np.isfinite(xs)], cfg.level)
    se_w = nm_se_rows(point.ar, point.ma, b, n)[0] / (est - 1)
    se_r = nm_se_rows(rf.ar, rf.ma, b, n) / np.maximum(xs - 1, 1e-12)
    ok = np.isfinite(xs) & np.isfinite(se_r) & (se_r > 0)
    t = np.sort((g(xs[ok]) - g(est)) / se_r[ok])
    a = 1 - cfg.level
    lo = g(est) - order_statistic(t, 1 - a / 2, "upper") * se_w
    hi = g(est) - order_statistic(t, a / 2, "lower") * se_w
    return basic, (float(ginv(lo)), float(ginv(hi)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--loop", default="sluggish")
    ap.add_argument("--n", type=int, default=200)
    ap.add_argument("--mc", type=int, default=200)
    ap.add_argument("--reps", type=int, default=499)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    loop = get_loop(args.loop)
    truth = panel_truth(loop).xi
    cfg = bs.AssessmentConfig(reps=args.reps, order="aic", max_order=20, methods=("percentile", "basic_log"))
    y = study_windows(args.loop, args.n, args.mc, args.seed)
    out = {"basic_log": [], "studentized_nm_log": []}
    t0 = time.process_time()
    for k in range(args.mc):
        basic, stud = window_intervals(y[k], args.loop, args.n, k, args.seed, cfg, loop.delay_samples)
        out["basic_log"].append(basic)
        out["studentized_nm_log"].append(stud)
    cpu = (time.process_time() - t0) / args.mc
    for m, ci in out.items():
        ci = np.asarray(ci)
        below, above = float(np.mean(ci[:, 1] < truth)), float(np.mean(ci[:, 0] > truth))
        cov = 1 - below - above
        print(f"{args.loop} N={args.n} M={args.mc} {m:<20} {100 * cov:.1f} ± {100 * np.sqrt(cov * (1 - cov) / args.mc):.1f} "
              f"({100 * below:.1f}/{100 * above:.1f}) median width {np.median(ci[:, 1] - ci[:, 0]):.3g}")
    print(f"CPU per window (both intervals, the bootstrap included): {1e3 * cpu:.0f} ms")


if __name__ == "__main__":
    main()
