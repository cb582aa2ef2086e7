"""The ADF lag search from one QR chooses what statsmodels' ``autolag="AIC"`` chooses, and gives its statistic."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import lfilter
from statsmodels.tsa.stattools import adfuller

from cpa_stream.assess.stationarity import adf_aic_lag, check_stationarity


def _series(kind: int, n: int, rng) -> np.ndarray:
    e = rng.standard_normal(n)
    return [lambda: lfilter([1], [1, -rng.uniform(-0.9, 0.99)], e), lambda: np.cumsum(e),
            lambda: lfilter([1, 0.9], [1, -1.6, 0.8], e), lambda: lfilter([1, -0.95], [1], e) + 0.01 * np.arange(n),
            lambda: np.round(lfilter([1], [1, -0.9], e), 1)][kind]()


@pytest.mark.parametrize("n", [40, 200, 1000, 2000])
def test_the_lag_statistic_and_p_value_equal_statsmodels_search(n):
    rng = np.random.default_rng(n)
    for k in range(25):
        x = _series(k % 5, n, rng)
        ref = adfuller(x, regression="c", autolag="AIC", result_object=False)
        lag = adf_aic_lag(x)
        got = adfuller(x, maxlag=lag, regression="c", autolag=None, result_object=False)
        assert lag == ref[2], (n, k)
        assert got[0] == pytest.approx(ref[0], rel=1e-12) and got[1] == pytest.approx(ref[1], rel=1e-12, abs=1e-15)


@pytest.mark.filterwarnings("ignore::statsmodels.tools.sm_exceptions.SingularMatrixWarning")
def test_a_given_maxlag_bounds_the_search_and_a_collinear_design_falls_back():
    x = lfilter([1], [1, -0.5], np.random.default_rng(3).standard_normal(300))
    assert adf_aic_lag(x, 2) == adfuller(x, maxlag=2, regression="c", autolag="AIC", result_object=False)[2]
    assert adf_aic_lag(x, -1) is None
    steps = np.repeat(np.arange(30.0), 10)          # Δx is 0 or 1 on a grid: lagged columns repeat exactly
    steps[::7] += 0.5
    res = check_stationarity(steps)                  # whichever route: a result, never an exception
    assert res.adf_lags >= 0
