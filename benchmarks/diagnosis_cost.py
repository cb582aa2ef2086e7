"""Where one window's diagnosis spends its time, stage by stage.

    OPENBLAS_NUM_THREADS=1 PYTHONPATH=. python benchmarks/diagnosis_cost.py [--n 1000] [--repeat 20]

Median wall time over ``--repeat`` calls, one core, on a linear PI loop window
(PV only; PV + OP + SP) and a sticky one (S = 3, J = 1.5: stiction likely, so
the (S, J) fit runs too). The stages are the calls ``diagnose_window`` makes;
their sum is a little below the total (the assembly itself).
"""
from __future__ import annotations

import sys as _sys
from pathlib import Path as _Path

_sys.path.insert(0, str(_Path(__file__).resolve().parents[1]))  # run from a checkout without installing

import argparse
import time

import numpy as np

from cpa_stream.assess.validity import check_validity
from cpa_stream.diagnostics.deadtime import harris_sensitivity
from cpa_stream.diagnostics.diagnosis import diagnose_window
from cpa_stream.diagnostics.oscillation import detect_oscillation
from cpa_stream.diagnostics.stiction import curve_fit_test, detect_stiction
from cpa_stream.diagnostics.stiction_size import fit_stiction_size
from cpa_stream.sim.stiction import simulate_valve_loop


def _median_ms(f, repeat: int) -> float:
    f()
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        f()
        times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1000, help="window length, samples")
    ap.add_argument("--repeat", type=int, default=20)
    args = ap.parse_args()
    rep = args.repeat
    for label, (s, j) in (("linear loop", (0.0, 0.0)), ("sticky loop S=3 J=1.5", (3.0, 1.5))):
        d = simulate_valve_loop(s, j, args.n, seed=11, walk_std=0.005)
        pv, op, sp = d["pv"][0], d["op"][0], d["sp"][0]
        e = sp - pv
        osc = detect_oscillation(e)
        r = detect_stiction(op, pv, sp, delay_samples=2, estimate_size=False, oscillation=osc)
        print(f"{label}, N = {args.n} (stiction likely: {r.likely})")
        stages = {
            "check_validity": lambda: check_validity(pv, op=op),
            "detect_oscillation": lambda: detect_oscillation(e),
            "detect_stiction (no size fit)": lambda: detect_stiction(op, pv, sp, delay_samples=2, estimate_size=False,
                                                                     oscillation=osc),
            "  of which He curve fit": lambda: curve_fit_test(op, period_samples=osc.period_samples),
            "harris_sensitivity": lambda: harris_sensitivity(e, 3),
        }
        if r.likely:
            stages["fit_stiction_size"] = lambda: fit_stiction_size(op, pv)
        for name, f in stages.items():
            print(f"   {name:32s} {_median_ms(f, rep):8.1f} ms")
        print(f"   {'diagnose_window, PV only':32s} {_median_ms(lambda: diagnose_window(pv, delay_samples=3), rep):8.1f} ms")
        print(f"   {'diagnose_window, PV + OP + SP':32s} "
              f"{_median_ms(lambda: diagnose_window(pv, op, sp, delay_samples=3), max(rep // 4, 3)):8.1f} ms")


if __name__ == "__main__":
    main()
