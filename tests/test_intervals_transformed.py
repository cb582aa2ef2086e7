"""Known-answer tests of the basic, basic_log, studentized_log and bca intervals and the BCa acceleration."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import lfilter
from scipy.special import ndtr, ndtri

from cpa_stream.assess.acceleration import lag_product_acceleration
from cpa_stream.errors import InsufficientDataError, InvalidParameterError
from cpa_stream.assess.intervals import (
    RECOMMENDED,
    TRANSFORMS,
    basic_interval,
    basic_log_interval,
    bc_percentile_interval,
    bca_interval,
    order_statistic,
    recommended_method,
    studentized_log_interval,
    summarise,
)

REPS = np.arange(1.0, 40.0)  # 39 replicates: ranks 1 and 39 at 95 %


def test_basic_reflects_the_percentile_limits_about_the_estimate():
    assert basic_interval(20.0, REPS, 0.95) == (1.0, 39.0)
    assert basic_interval(10.0, REPS, 0.95) == (2 * 10.0 - 39.0, 2 * 10.0 - 1.0)


def test_basic_log_is_basic_on_log_xi_minus_one():
    u = np.linspace(-1.0, 1.0, 39)
    lo, hi = basic_log_interval(1.0 + np.exp(0.25), 1.0 + np.exp(u), 0.95)
    assert lo == pytest.approx(1.0 + np.exp(2 * 0.25 - 1.0)) and hi == pytest.approx(1.0 + np.exp(2 * 0.25 + 1.0))


def test_basic_log_never_goes_below_one_even_near_one():
    rng = np.random.default_rng(0)
    reps = 1.0 + rng.exponential(0.02, 199)
    lo, hi = basic_log_interval(1.0 + 1e-3, reps, 0.95)
    assert 1.0 <= lo <= hi and np.isfinite(hi)
    lo1, hi1 = basic_log_interval(1.0, np.r_[1.0, reps], 0.95)  # ξ = 1 exactly: floored, finite
    assert 1.0 <= lo1 <= hi1 and np.isfinite(hi1)


def test_log_scale_methods_respect_the_eta_transformation():
    rng = np.random.default_rng(1)
    xi_reps = 1.0 + np.exp(rng.normal(-0.5, 0.4, 499))
    xi_hat = 1.6
    ex = summarise(xi_hat, xi_reps, methods=("basic_log",), statistic="xi").ci["basic_log"]
    ee = summarise(1 / xi_hat, 1 / xi_reps, methods=("basic_log",), statistic="eta").ci["basic_log"]
    assert ee[0] == pytest.approx(1 / ex[1], rel=1e-12) and ee[1] == pytest.approx(1 / ex[0], rel=1e-12)


def test_settling_time_scale_is_log1p():
    g, ginv = TRANSFORMS["settling_time"]
    assert ginv(g(6.0)) == pytest.approx(6.0) and g(0.0) == 0.0


def test_studentized_log_equals_basic_log_when_the_inner_se_is_the_outer_one():
    rng = np.random.default_rng(2)
    reps = 1.0 + np.exp(rng.normal(0.0, 0.3, 199))
    c = float(np.std(np.log(reps - 1.0), ddof=1))
    st = studentized_log_interval(2.0, reps, 0.95, se_inner=(reps - 1.0) * c)
    bl = basic_log_interval(2.0, reps, 0.95)
    assert st == pytest.approx(bl, rel=1e-5)


def test_studentized_log_errors():
    with pytest.raises(InvalidParameterError, match="se_inner: the studentized_log method needs the nested-bootstrap"):
        studentized_log_interval(2.0, REPS, 0.95)
    with pytest.raises(InvalidParameterError, match=r"se_inner: expected shape \(39,\)"):
        studentized_log_interval(2.0, REPS, 0.95, se_inner=[0.1])
    with pytest.raises(InsufficientDataError, match="se_inner: at least 2 replicates with a positive inner se"):
        studentized_log_interval(2.0, REPS, 0.95, se_inner=np.zeros(39))


def test_bca_with_zero_acceleration_is_bc_and_with_a_known_a_follows_efron():
    rng = np.random.default_rng(3)
    reps = np.sort(rng.gamma(4.0, 0.25, 999) + 1.0)
    est = 1.9
    assert bca_interval(est, reps, 0.95, acceleration=0.0) == bc_percentile_interval(est, reps, 0.95)
    assert bca_interval(est, reps, 0.95, acceleration=None) == bc_percentile_interval(est, reps, 0.95)
    a = 0.05
    z0 = ndtri(np.mean(reps < est))
    want = []
    for z, side in ((ndtri(0.025), "lower"), (ndtri(0.975), "upper")):
        alpha = ndtr(z0 + (z0 + z) / (1 - a * (z0 + z)))
        want.append(order_statistic(reps, alpha, side))
    assert bca_interval(est, reps, 0.95, acceleration=a) == tuple(want)
    lo0, hi0 = bca_interval(est, reps, 0.95, acceleration=0.0)
    lo, hi = bca_interval(est, reps, 0.95, acceleration=a)
    assert lo >= lo0 and hi >= hi0                 # a > 0 moves both limits up


def test_acceleration_matches_a_brute_force_influence_computation():
    # brute force: ξ of the AR(1) projection is 1/(1 − ρ⁴), ρ = γ1/γ0; u_t by the analytic gradient
    rng = np.random.default_rng(4)
    y = lfilter([1.0], [1.0, -0.8], rng.standard_normal(1200))[200:]
    x = y - y.mean()
    p0, p1 = x[1:] * x[1:], x[1:] * x[:-1]
    g0, g1 = p0.mean(), p1.mean()
    rho = g1 / g0
    dxi_drho = 4 * rho**3 / (1 - rho**4) ** 2
    u = dxi_drho * ((p1 - g1) / g0 - rho * (p0 - g0) / g0)
    want = np.sum(u**3) / (6 * np.sum(u**2) ** 1.5)
    assert lag_product_acceleration(y, order=1, delay_samples=2) == pytest.approx(want, rel=1e-3, abs=1e-7)


def test_acceleration_is_small_at_moderate_n():
    # a = O(N^-1/2): the skewness of ξ̂ comes from the curvature of ξ(φ), which BC already handles
    rng = np.random.default_rng(5)
    y = lfilter([1.0], [1.0, -0.8], rng.standard_normal((20, 1200)), axis=1)[:, 200:]
    acc = np.array([lag_product_acceleration(row, order=1, delay_samples=2) for row in y])
    assert np.all(np.abs(acc) < 0.02)


def test_acceleration_errors():
    with pytest.raises(InvalidParameterError, match="order: expected 1 <= order < N/2"):
        lag_product_acceleration(np.zeros(10), order=6, delay_samples=1)


def test_recommended_method_falls_back_when_not_computed():
    assert recommended_method({RECOMMENDED["xi"]: (1, 2)}, "xi") == RECOMMENDED["xi"]
    assert recommended_method({"normal": (1, 2)}, "xi") == "normal"
    assert recommended_method({}, "xi") is None
