"""``model = "auto"``: how often each class is chosen, and what a window costs against the AR route.

Scenarios (closed-loop ψ = C/A in closed form, innovations N(0, σ²)):

* ``harris-example`` — the thesis example (integral action: a unit-circle zero of C),
  simulated by :func:`cpa_stream.sim.get_scenario`; b = 4.
* ``pi-loop`` — plant 0.5 z⁻³/(1 − 0.8 z⁻¹) under PI control (0.6 − 0.4 z⁻¹)/(1 − z⁻¹),
  integrated disturbance 1/(1 − z⁻¹): ψ = (1 − 0.8 z⁻¹)/A, no zero near the circle,
  so AR is a consistent model; b = 3.
* ``ar1`` — y = a/(1 − 0.8 z⁻¹); b = 2.

Part 1 counts the class :func:`cpa_stream.models.model_class.choose_model_class` picks on
``--windows`` windows per scenario and N. Part 2 times whole window assessments
(:func:`cpa_stream.assess.assessment.assess_window`: fit, B replicates, refits, indices,
the four default intervals) at N = 1000, B = 1000 with ``model="auto"`` (the new
default) and, in the same run on the same windows, ``model="ar"`` (the old default,
the in-run baseline). Wall and CPU seconds; CPU is steadier on a shared machine.

Usage::

    OPENBLAS_NUM_THREADS=1 python benchmarks/model_class_speed.py [--windows 50] [--cost-windows 5] [--reps 1000]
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
from collections import Counter  # noqa: E402

import numpy as np  # noqa: E402
from scipy.signal import lfilter  # noqa: E402

from cpa_stream.models.arma_css import warm_up  # noqa: E402
from cpa_stream.assess.assessment import AssessmentConfig, assess_window  # noqa: E402
from cpa_stream.models.model_class import choose_model_class  # noqa: E402
from cpa_stream.assess.replicates import warm_up as warm_up_products  # noqa: E402
from cpa_stream.sim import get_scenario  # noqa: E402

METHODS = ("normal", "bc_normal", "percentile", "bc_percentile")


def _pi_loop() -> tuple[np.ndarray, np.ndarray]:
    a, g, d, k0, k1 = 0.8, 0.5, 3, 0.6, -0.4
    den = np.convolve([1.0, -a], [1.0, -1.0])
    fb = np.r_[np.zeros(d), g * np.array([k0, k1])]
    ar = np.zeros(max(den.size, fb.size))
    ar[: den.size] += den
    ar[: fb.size] += fb
    return ar, np.array([1.0, -a])


def windows(name: str, n: int, count: int, seed: int) -> tuple[np.ndarray, int]:
    """``(count, n)`` windows of a scenario and its Harris horizon b."""
    if name == "harris-example":
        sim = get_scenario(name).simulate(n, reps=count, seed=np.random.SeedSequence([seed, n]))
        return sim.y[:, 0, :], 4
    ar, ma, b = (*_pi_loop(), 3) if name == "pi-loop" else (np.array([1.0, -0.8]), np.ones(1), 2)
    e = np.random.default_rng([seed, n]).standard_normal((count, n + 500))
    return lfilter(ma, ar, e, axis=1)[:, 500:], b


def count_classes(n_values, count: int, seed: int) -> None:
    print(f"Part 1: class chosen by model='auto' (BIC, AR(p̂ by AIC ≤ 20) vs ARMA(5,5)), {count} windows each")
    for name in ("harris-example", "pi-loop", "ar1"):
        for n in n_values:
            ys, _ = windows(name, n, count, seed)
            got = Counter(choose_model_class(y, max_order=20, arma_order=(5, 5)).model for y in ys)
            print(f"  {name:15s} N = {n:5d}: ar {got['ar']:3d}  arma {got['arma']:3d}  "
                  f"(ARMA {got['arma'] / count:5.1%})")


def _timed(fn) -> tuple[float, float, object]:
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return time.perf_counter() - t0, time.process_time() - c0, out


def cost(count: int, reps: int, seed: int) -> None:
    print(f"Part 2: one window assessed, N = 1000, B = {reps}, intervals {', '.join(METHODS)} "
          f"(ms; wall / CPU; target: default route <= 100 ms)")
    auto = AssessmentConfig(reps=reps, model="auto", methods=METHODS)
    base = AssessmentConfig(reps=reps, model="ar", methods=METHODS)
    for name in ("harris-example", "pi-loop", "ar1"):
        ys, b = windows(name, 1000, count, seed + 1)
        rows = []
        for i, y in enumerate(ys):
            wa, ca, res = _timed(lambda: assess_window(y, delay_samples=b, config=auto, seed=i))
            wb, cb, _ = _timed(lambda: assess_window(y, delay_samples=b, config=base, seed=i))
            rows.append((res.model, wa, ca, wb, cb))
        for cls in ("ar", "arma"):
            sel = [r for r in rows if r[0].startswith(cls + "(")]
            if not sel:
                continue
            med = np.median(np.array([r[1:] for r in sel]), axis=0) * 1e3
            print(f"  {name:15s} {len(sel):2d} windows chose {cls:4s}: auto {med[0]:7.0f} / {med[1]:7.0f}  "
                  f"ar (baseline) {med[2]:6.0f} / {med[3]:6.0f}  ratio (CPU) {med[1] / med[3]:5.1f}x")


def main(count: int, cost_windows: int, reps: int, seed: int) -> None:
    warm_up()
    warm_up_products()
    print(f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}, seed {seed}")
    count_classes((200, 1000), count, seed)
    cost(cost_windows, reps, seed)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--windows", type=int, default=50, help="windows per scenario and N for the counts")
    parser.add_argument("--cost-windows", type=int, default=5, help="windows per scenario timed")
    parser.add_argument("--reps", type=int, default=1000, help="bootstrap replicates B")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    main(args.windows, args.cost_windows, args.reps, args.seed)
