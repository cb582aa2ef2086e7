"""Incremental AR vs batch refit per hop, and pipeline ingest throughput (ratios in one run).

Run: ``OPENBLAS_NUM_THREADS=1 python benchmarks/window_speed.py [--n 200000]``.
Prints the cost per hop of (a) ``IncrementalAR.update`` + ``get`` and (b) a
batch ``fit_ar`` of the whole window, and their ratio; then samples/s through
``Pipeline.feed`` with a no-op assessment (the ingest path alone).
"""
from __future__ import annotations

import sys as _sys
from pathlib import Path as _Path

_sys.path.insert(0, str(_Path(__file__).resolve().parents[1]))  # run from a checkout without installing

import argparse
import time

import numpy as np
from scipy.signal import lfilter

from cpa_stream.models.ar import fit_ar
from cpa_stream.config import load_config
from cpa_stream.models.incremental_ar import IncrementalAR
from cpa_stream.stream import Pipeline


def _ar_costs(y: np.ndarray, window: int, hop: int, order: int) -> tuple[float, float]:
    est = IncrementalAR(order, window=window)
    est.update(y[:window])
    hops = range(window, y.size - hop, hop)
    t0 = time.perf_counter()
    for i in hops:
        est.update(y[i : i + hop])
        est.get(order)
    inc = (time.perf_counter() - t0) / len(hops)
    t0 = time.perf_counter()
    for i in hops:
        fit_ar(y[i + hop - window : i + hop], order)
    batch = (time.perf_counter() - t0) / len(hops)
    return inc, batch


def _aic_costs(y: np.ndarray, window: int, hop: int, max_order: int) -> tuple[float, float]:
    from statsmodels.tsa.ar_model import ar_select_order

    est = IncrementalAR(max_order, window=window)
    est.update(y[:window])
    hops = range(window, min(y.size - hop, window + 40 * hop), hop)
    t0 = time.perf_counter()
    for i in hops:
        est.update(y[i : i + hop])
        est.get("aic")
    inc = (time.perf_counter() - t0) / len(hops)
    t0 = time.perf_counter()
    for i in hops:
        w = y[i + hop - window : i + hop]
        ar_select_order(w - w.mean(), maxlag=max_order, ic="aic", trend="n")
    return inc, (time.perf_counter() - t0) / len(hops)


def _ingest_rate(n: int, batch: int) -> float:
    cfg = load_config('''
[defaults]
stationarity = "off"
order = 10
[[loop]]
name = "L"
ts_s = 1.0
delay_samples = 3
y = "p/a/L/y"
u = "p/a/L/u"
''')
    rng = np.random.default_rng(0)
    t, y, u = np.arange(float(n)), rng.standard_normal(n), rng.standard_normal(n)
    with Pipeline(cfg, assess=lambda y, **kw: None, mode="thread") as p:
        t0 = time.perf_counter()
        for i in range(0, n, batch):
            p.feed("p/a/L/y", (t[i : i + batch], y[i : i + batch]))
            p.feed("p/a/L/u", (t[i : i + batch], u[i : i + batch]))
        dt = time.perf_counter() - t0
    return 2 * n / dt


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=200_000)
    args = ap.parse_args()
    y = lfilter([1.0], [1.0, -0.7], np.random.default_rng(1).standard_normal(args.n))
    for window, hop, order in [(1000, 250, 10), (1000, 250, 20), (5000, 250, 20)]:
        inc, batch = _ar_costs(y, window, hop, order)
        print(f"N={window:5d} H={hop} p={order:2d}: incremental {inc * 1e3:7.3f} ms/hop, "
              f"batch fit_ar {batch * 1e3:7.3f} ms/hop, ratio batch/incremental {batch / inc:5.1f}x")
    inc, sm = _aic_costs(y, 1000, 250, 20)
    print(f"AIC order 1..20, N=1000: incremental {inc * 1e3:7.3f} ms/hop, statsmodels ar_select_order "
          f"{sm * 1e3:7.3f} ms/hop, ratio {sm / inc:5.1f}x")
    for b in (100, 1000):
        print(f"ingest (2 signals, batches of {b}): {_ingest_rate(args.n, b) / 1e6:.2f} M samples/s")


if __name__ == "__main__":
    main()
