"""False flags of the stationarity rule on the validation panel, and its power on drifts, steps, random walks.

    OPENBLAS_NUM_THREADS=1 PYTHONPATH=. python benchmarks/stationarity_calibration.py --mc 200 --seed 5

Stationary cases: every loop of ``cpa_stream.validation.panel`` plus an AR(1) with
φ = 0.8 (issue 15). Alternatives, built on the ``pi-integrated`` loop's windows
``y`` (sd ``s`` per window, ``t = k/N``): a random walk (cumulated white noise), a
drift ``y + c·s·t`` (c = 1, 3) and a mid-window step ``y + c·s·[t ≥ ½]`` (c = 1, 2).
A "flag" is any verdict but ``stationary`` (the window record's ``stationary: false``).
"""
from __future__ import annotations

import argparse
import warnings

import numpy as np

from cpa_stream.assess.stationarity import check_stationarity
from cpa_stream.validation.panel import PANEL, PanelLoop, panel_windows

_AR1 = PanelLoop("ar1-phi-0.8", "AR(1), phi = 0.8", (1.0, -0.8), (1.0,), 1)


def _alternatives(n: int, mc: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    base = panel_windows(PANEL["pi-integrated"], n, mc, rng)
    sd = base.std(axis=1, keepdims=True)
    t = np.arange(n) / n
    return {"random-walk": np.cumsum(rng.standard_normal((mc, n)), axis=1),
            "drift-1sd": base + sd * t, "drift-3sd": base + 3 * sd * t,
            "step-1sd": base + sd * (t >= 0.5), "step-2sd": base + 2 * sd * (t >= 0.5)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mc", type=int, default=200)
    ap.add_argument("--n", default="200,500,1000,2000")
    ap.add_argument("--seed", type=int, default=5)
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    ns = [int(v) for v in args.n.split(",")]
    print("| N | case | kind | flagged % | of which unit_root % |")
    print("| --- | --- | --- | --- | --- |")
    for n in ns:  # one block per N, printed as it finishes
        rng = np.random.default_rng([args.seed, n])
        cases = {name: panel_windows(loop, n, args.mc, rng) for name, loop in PANEL.items()}
        cases[_AR1.name] = panel_windows(_AR1, n, args.mc, rng)
        kinds = {k: "stationary" for k in cases}
        alts = _alternatives(n, args.mc, rng)
        kinds.update({k: "non-stationary" for k in alts})
        cases.update(alts)
        for name, y in cases.items():
            verdicts = [check_stationarity(row).verdict for row in y]
            flagged = 100.0 * np.mean([v != "stationary" for v in verdicts])
            ur = 100.0 * np.mean([v == "unit_root" for v in verdicts])
            print(f"| {n} | {name} | {kinds[name]} | {flagged:.1f} | {ur:.1f} |", flush=True)


if __name__ == "__main__":
    main()
