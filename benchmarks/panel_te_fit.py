"""Fit the panel's Tennessee Eastman loop once, offline: AR by AIC on XMEAS(9) of d00_te.dat.

The coefficients printed here are stored in ``cpa_stream/validation/panel.py``
(loop ``te-reactor-temperature``); rerun this script to reproduce them:

    PYTHONPATH=. python benchmarks/panel_te_fit.py
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from cpa_stream.models.ar_select import select_ar_order

DATA = Path(__file__).resolve().parents[1] / "tests" / "data" / "tennessee-eastman" / "d00_te.dat"


def main() -> None:
    y = np.loadtxt(DATA)[:, 8]  # XMEAS(9), reactor temperature, column 9 (1-based)
    fit = select_ar_order(y, 20, ic="aic", demean=True)
    ar = np.trim_zeros(np.round(np.asarray(fit.ar, float).ravel(), 6) + 0.0, "b")
    print(f"AR({int(np.ravel(fit.order)[0])}) by AIC over 1..20, N = {y.size}, sigma2 = {float(np.ravel(fit.sigma2)[0]):.6g}")
    print("ar =", "[" + ", ".join(f"{c:.6f}" for c in ar) + "]")
    print("max |root| =", float(np.abs(np.roots(ar)).max()))


if __name__ == "__main__":
    main()
