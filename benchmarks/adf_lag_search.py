"""The ADF lag search: statsmodels' ``autolag="AIC"`` (one pseudo-inverse fit per lag) vs one QR of the nested designs.

    OPENBLAS_NUM_THREADS=1 python benchmarks/adf_lag_search.py [--n 1000] [--series 200]

Both sides run in this process on the same series (AR(1) with poles spread over
-0.9..0.99, random walks, ARMA(2,1), trending MA(1), rounded AR(1)): first every
series is checked to give the same lag, statistic and p-value
(:func:`cpa_stream.assess.stationarity.adf_aic_lag` then ``adfuller(maxlag=lag,
autolag=None)``), then both are timed (median of ``--repeat``) and the ratio printed.
"""
from __future__ import annotations

import sys as _sys
from pathlib import Path as _Path

_sys.path.insert(0, str(_Path(__file__).resolve().parents[1]))
_sys.path.insert(0, str(_Path(__file__).resolve().parent))
from timing import median_time  # noqa: E402

import argparse  # noqa: E402
import os  # noqa: E402
import warnings  # noqa: E402

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from scipy.signal import lfilter  # noqa: E402
from statsmodels.tsa.stattools import adfuller  # noqa: E402

from cpa_stream.assess.stationarity import adf_aic_lag  # noqa: E402


def panel(n: int, count: int, seed: int = 1) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    out = []
    for k in range(count):
        e = rng.standard_normal(n)
        kind = k % 5
        if kind == 0:
            x = lfilter([1], [1, -rng.uniform(-0.9, 0.99)], e)
        elif kind == 1:
            x = np.cumsum(e)
        elif kind == 2:
            x = lfilter([1, 0.9], [1, -1.6, 0.8], e)
        elif kind == 3:
            x = lfilter([1, -0.95], [1], e) + 0.01 * np.arange(n)
        else:
            x = np.round(lfilter([1], [1, -0.9], e), 1)
        out.append(x)
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=1000)
    p.add_argument("--series", type=int, default=200)
    p.add_argument("--repeat", type=int, default=5)
    args = p.parse_args(argv)
    warnings.simplefilter("ignore", FutureWarning)
    xs = panel(args.n, args.series)
    same = 0
    for x in xs:
        a = adfuller(x, regression="c", autolag="AIC", result_object=False)
        lag = adf_aic_lag(x)
        b = adfuller(x, maxlag=lag, regression="c", autolag=None, result_object=False) if lag is not None else a
        same += a[2] == b[2] and a[0] == b[0] and a[1] == b[1]
    theirs = median_time(lambda: [adfuller(x, regression="c", autolag="AIC", result_object=False) for x in xs[:20]],
                         args.repeat) / 20
    ours = median_time(lambda: [adfuller(x, maxlag=adf_aic_lag(x), regression="c", autolag=None, result_object=False)
                                for x in xs[:20]], args.repeat) / 20
    print(f"N = {args.n}: identical lag, statistic and p-value on {same} of {len(xs)} series; "
          f"statsmodels' search {theirs * 1e3:.1f} ms, one QR {ours * 1e3:.1f} ms per window ({theirs / ours:.1f}x); "
          f"load {' '.join(f'{v:.1f}' for v in os.getloadavg())}")
    return 0 if same == len(xs) else 1


if __name__ == "__main__":
    _sys.exit(main())
