"""The fast double bootstrap: per-replicate-model lag products, the second level, and the fdb_* intervals.

docs/validation.md#fast-double-bootstrap has the coverage study; here: the kernel
equals filtering and refitting the series, the second level leaves the first
level's replicates (and so every other interval) unchanged, and the calibration
does nothing when the second-level roots look like the first and moves the
limit the right way when they are less biased.
"""
from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import lfilter

from cpa_stream.assess import bootstrap as bs
from cpa_stream.assess.assessment import AssessmentConfig, summarise_bootstrap
from cpa_stream.assess.intervals import (
    basic_log_interval,
    fdb_basic_log_interval,
    fdb_percentile_interval,
    percentile_interval,
    summarise,
)
from cpa_stream.assess.row_replicates import row_model_products
from cpa_stream.errors import InvalidParameterError
from cpa_stream.models.ar_select import select_ar_order, select_ar_order_products


def _models(b: int, rng) -> np.ndarray:
    """``b`` stable AR(3) rows zero-padded to AR(5)."""
    out = np.zeros((b, 6))
    out[:, 0] = 1.0
    for i in range(b):
        roots = rng.uniform(-0.95, 0.95, 3)
        out[i, :4] = np.poly(roots)
    return out


def test_row_products_equal_the_series_fits():
    rng = np.random.default_rng(3)
    b, n, burn, p = 23, 300, 80, 8
    ar = _models(b, rng)
    e = rng.standard_normal((n + burn, b))
    prod = row_model_products(ar, e, burn=burn, max_lag=p, hold_back=p)
    y = np.stack([lfilter([1.0], ar[i], e[:, i])[burn:] for i in range(b)])
    ref = select_ar_order(y, p, ic="aic", demean=True, residuals=False)
    got = select_ar_order_products(prod, p)
    assert np.array_equal(got.order, ref.order)
    assert np.allclose(got.ar, ref.ar, atol=1e-10)
    assert np.allclose(prod.mean, y.mean(axis=1))


def test_row_products_reject_mismatched_shapes():
    with pytest.raises(InvalidParameterError, match="ar, e"):
        row_model_products(np.ones((3, 2)), np.zeros((50, 4)), burn=0, max_lag=1, hold_back=1)


def _window(seed: int = 5, n: int = 400) -> np.ndarray:
    return lfilter([1.0, -0.3], [1.0, -1.0, 0.03], np.random.default_rng(seed).standard_normal(n + 800))[800:]


def test_second_level_keeps_the_first_level_replicates():
    y = _window()
    plain = AssessmentConfig(reps=199, methods=("percentile", "basic_log"))
    fdb = AssessmentConfig(reps=199, methods=("percentile", "basic_log", "fdb_basic_log", "fdb_percentile"))
    a = bs.residual_bootstrap(y, delay_samples=2, config=plain, seed=11)
    b = bs.residual_bootstrap(y, delay_samples=2, config=fdb, seed=11)
    assert a.inner is None and b.inner is not None
    assert np.array_equal(a.replicates["xi"], b.replicates["xi"], equal_nan=True)
    assert b.inner["xi"].shape == (199,) and np.isfinite(b.inner["xi"]).mean() > 0.9
    ea, eb = summarise_bootstrap(a, plain)["xi"], summarise_bootstrap(b, fdb)["xi"]
    assert ea.ci["basic_log"] == eb.ci["basic_log"]
    lo, hi = eb.ci["fdb_basic_log"]
    assert 1.0 <= lo < eb.value < hi


@pytest.mark.slow
def test_second_level_on_the_series_path_too():
    """A fixed-order ARMA route has no products kernel: the series are filtered per row and refitted."""
    y = _window(n=300)
    cfg = AssessmentConfig(reps=39, model="arma", arma_order=(2, 1), methods=("fdb_basic_log",))
    res = bs.residual_bootstrap(y, delay_samples=2, config=cfg, seed=2)
    assert res.inner["xi"].shape == (39,) and np.isfinite(res.inner["xi"]).sum() >= 30


def test_calibration_is_neutral_when_the_levels_agree():
    u = np.random.default_rng(0).standard_normal(499) * 0.3
    reps = 1.0 + np.exp(u)
    inner = 1.0 + np.exp(u + np.random.default_rng(1).permutation(u))    # R** a permutation of R* (to rounding)
    got, want = fdb_basic_log_interval(2.0, reps, 0.95, inner=inner), basic_log_interval(2.0, reps, 0.95)
    rank = lambda x: int(np.argmin(np.abs(np.sort(-u) - np.log(x - 1.0))))   # noqa: E731  (ĝ = 0: limit = −R*_(k))
    for a, b in zip(got, want):   # the rounding of R** (a hair off R*) may move a limit by one rank, no more
        assert abs(rank(a) - rank(b)) <= 1
    for a, b in zip(fdb_percentile_interval(2.0, reps, 0.95, inner=inner), percentile_interval(2.0, reps, 0.95)):
        assert abs(rank(a) - rank(b)) <= 1


def test_calibration_raises_the_upper_limit_when_the_bias_grows_with_the_parameter():
    """R* biased low by 0.3, R** by only 0.15: the truth is extrapolated to lie higher still."""
    rng = np.random.default_rng(4)
    r1 = rng.standard_normal(999) * 0.3 - 0.3
    r2 = rng.standard_normal(999) * 0.3 - 0.15
    reps, inner = 1.0 + np.exp(r1), 1.0 + np.exp(r1 + r2)
    lo0, hi0 = basic_log_interval(2.0, reps, 0.95)
    lo1, hi1 = fdb_basic_log_interval(2.0, reps, 0.95, inner=inner)
    assert hi1 > hi0 and lo1 > lo0


def test_fdb_methods_need_the_second_level():
    with pytest.raises(InvalidParameterError, match="inner"):
        summarise(1.5, np.linspace(1.1, 2.0, 39), methods=("fdb_basic_log",))


def test_kilian_route_refuses_the_fdb_methods():
    with pytest.raises(InvalidParameterError, match="fdb_"):
        AssessmentConfig(reps=99, bias_correction="kilian", methods=("percentile", "fdb_grid_log"))

