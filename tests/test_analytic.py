"""Analytic comparators (docs/methods.md#analytic-comparators) against closed forms and the worked example."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.signal import lfilter

from cpa_stream.assess.analytic import (
    delta_method_interval,
    normal_method_interval,
    normal_method_variance,
    profile_likelihood_interval,
    profile_quantile,
)
from cpa_stream.assess.assessment import AssessmentConfig, assess_window
from cpa_stream.errors import InvalidParameterError, UnstableModelError

Z975 = 1.959963984540054


@pytest.fixture(scope="module")
def ar1_window():
    phi = 0.6
    e = np.random.default_rng(11).standard_normal(800)
    return lfilter([1.0], [1.0, -phi], e)[300:]  # N = 500


def _hand_ar1(y):
    """Demeaned LS AR(1) by hand: φ̂, SSR, Σx²_{t−1}, nobs."""
    x = y - y.mean()
    g = float(np.sum(x[:-1] ** 2))
    phi = float(np.sum(x[1:] * x[:-1]) / g)
    ssr = float(np.sum((x[1:] - phi * x[:-1]) ** 2))
    return phi, ssr, g, x.size - 1


def test_normal_method_worked_example_true_parameters():
    ctrl_den = np.array([0.33, -0.1, 0.0, 0.0, -0.23])
    num = np.convolve([1, -0.4], ctrl_den)
    den = np.convolve([1, -0.67], ctrl_den) + np.r_[0, 0, 0, 0, 0.33 * 0.7, -0.33 * 0.47]
    var = normal_method_variance(den / den[0], num / num[0], delay_samples=4, nobs=1000)
    assert var * 1000 == pytest.approx(2.354, abs=5e-4)  # tests/data/validation_reference.json


@pytest.mark.parametrize("phi", [0.3, 0.8, -0.5])
def test_normal_method_ar1_closed_form(phi):
    # b = 2: ξ = 1/(1 − φ⁴); ρ_k = φᵏ; e_t = a_t + φ a_{t−1} so ρ_e,1 = φ/(1 + φ²)
    xi = 1 / (1 - phi**4)
    bracket = (phi - phi / (1 + phi**2)) ** 2 + phi**4 / (1 - phi**2)
    assert normal_method_variance([1, -phi], delay_samples=2, nobs=250) == pytest.approx(4 / 250 * xi**2 * bracket, rel=1e-9)
    # b = 1: ρ_e ≡ 0 beyond lag 0, so the bracket is Σ_{k≥1} φ^{2k}
    xi1 = 1 / (1 - phi**2)
    assert normal_method_variance([1, -phi], delay_samples=1, nobs=1) == pytest.approx(4 * xi1**2 * phi**2 / (1 - phi**2), rel=1e-9)


def test_normal_method_interval_uses_the_fit(ar1_window):
    phi, _, _, nobs = _hand_ar1(ar1_window)
    res = normal_method_interval(ar1_window, delay_samples=2, order=1)
    xi = 1 / (1 - phi**4)
    se = math.sqrt(normal_method_variance([1, -phi], delay_samples=2, nobs=nobs))
    assert res.estimate == pytest.approx(xi, rel=1e-10)
    assert res.ci == pytest.approx((max(1.0, xi - Z975 * se), xi + Z975 * se), rel=1e-9)
    assert res.model == "ar(1)" and res.method == "normal_method"


def test_delta_method_ar1_hand_gradient(ar1_window):
    phi, ssr, g, nobs = _hand_ar1(ar1_window)
    grad = 4 * phi**3 / (1 - phi**4) ** 2  # dξ/dφ of ξ = 1/(1 − φ⁴)
    se = abs(grad) * math.sqrt(ssr / nobs / g)  # Cov(φ̂) = σ̂²/Σx²_{t−1}
    res = delta_method_interval(ar1_window, delay_samples=2, order=1)
    assert res.se == pytest.approx(se, rel=1e-6)
    xi = 1 / (1 - phi**4)
    assert res.ci == pytest.approx((xi - Z975 * se, xi + Z975 * se), rel=1e-6)


@pytest.mark.slow
def test_profile_likelihood_ar1_closed_form(ar1_window):
    # S(φ) = SSR + G (φ − φ̂)², ξ(φ) = 1/(1 − φ⁴) is monotone for φ > 0, so the end-points solve
    # nobs · ln(1 + G δ²/SSR) = q  →  φ = φ̂ ± δ, δ = sqrt(SSR (e^{q/nobs} − 1)/G)
    phi, ssr, g, nobs = _hand_ar1(ar1_window)
    q = 3.841458820694124
    delta = math.sqrt(ssr * (math.exp(q / nobs) - 1) / g)
    assert phi - delta > 0
    expect = (1 / (1 - (phi - delta) ** 4), 1 / (1 - (phi + delta) ** 4))
    res = profile_likelihood_interval(ar1_window, delay_samples=2, order=1)
    assert res.ci == pytest.approx(expect, rel=1e-6)
    assert math.isnan(res.se) and res.method == "profile_likelihood"
    wide = profile_likelihood_interval(ar1_window, delay_samples=2, order=1, quantile=profile_quantile(0.95, "thesis"))
    assert wide.ci[0] < res.ci[0] and wide.ci[1] > res.ci[1]


def test_profile_lower_limit_truncates_at_one():
    y = lfilter([1.0], [1.0, -0.1], np.random.default_rng(5).standard_normal(200))  # ξ̂ ≈ 1.0001
    res = profile_likelihood_interval(y, delay_samples=2, order=1)
    assert res.ci[0] == 1.0 and res.ci[1] > res.estimate


def _worked_example_window(n: int, seed: int) -> np.ndarray:
    """One window of the worked-example closed loop (the simulator's ``harris-example``), delay b = 4."""
    from cpa_stream.sim import get_scenario

    return get_scenario("harris-example").simulate(n, seed=seed).y[0]


@pytest.mark.parametrize("seed", [1000, 1003])
@pytest.mark.slow
def test_profile_at_n200_ar10_converges_and_its_limits_sit_on_the_cutoff(seed, monkeypatch):
    """Short AR(10) windows: the upper limit needs constrained fits near the unit circle, where the φ-space
    SLSQP failed on every one of 40 windows; the reflection-coefficient fallback keeps every iterate stationary."""
    from cpa_stream.assess import analytic as an

    y = _worked_example_window(200, seed)
    calls = []
    fallback = an._Profile._stationary_fit
    monkeypatch.setattr(an._Profile, "_stationary_fit", lambda self, d, g: calls.append(d) or fallback(self, d, g))
    res = profile_likelihood_interval(y, delay_samples=4, order=10)
    assert calls                                        # these windows do need the fallback
    lo, hi = res.ci
    assert 1.0 <= lo < res.estimate < hi < 10.0
    fit = an._ls_fit(y, 10)
    prof = an._Profile(fit, 4)
    q = profile_quantile(0.95)
    for limit in (lo, hi):
        if limit > 1.0:
            assert fit.nobs * math.log(prof.ssr(limit) / fit.ssr) == pytest.approx(q, abs=1e-5)


def test_stationary_fallback_equals_the_direct_constrained_fit_where_both_converge():
    from cpa_stream.assess import analytic as an

    fit = an._ls_fit(_worked_example_window(200, 1000), 10)
    prof = an._Profile(fit, 4)
    gram = fit.gram / fit.ssr
    for d in (1.1, 1.3, 1.6):
        direct = prof.ssr(d)
        prof.start = fit.phi.copy()
        phi = prof._stationary_fit(d, gram)
        assert phi is not None
        assert fit.ssr * (1 + float((phi - fit.phi) @ gram @ (phi - fit.phi))) == pytest.approx(direct, rel=1e-10)


def test_profile_quantile_choices():
    assert profile_quantile(0.95) == pytest.approx(3.8415, abs=1e-4)
    assert profile_quantile(0.95, "thesis") == pytest.approx(5.0239, abs=1e-4)
    assert profile_quantile(0.90) == pytest.approx(2.7055, abs=1e-4)


@pytest.mark.slow
def test_same_shape_as_bootstrap(ar1_window):
    w = assess_window(ar1_window, delay_samples=2, config=AssessmentConfig(reps=199, order=1), seed=0)
    boot = w.harris["xi"].ci["percentile"]
    for fn in (normal_method_interval, delta_method_interval, profile_likelihood_interval):
        ci = fn(ar1_window, delay_samples=2, order=1).ci
        assert isinstance(ci, tuple) and len(ci) == 2 and isinstance(boot, tuple)
        assert ci[0] < boot[1] and boot[0] < ci[1]  # at N = 500 all methods overlap


def test_errors():
    with pytest.raises(InvalidParameterError, match="order: expected an integer AR order >= 1, got 0"):
        normal_method_interval(np.arange(50.0) % 7, delay_samples=2, order=0)
    with pytest.raises(InvalidParameterError, match="nobs: expected a sample count >= 1, got 0"):
        normal_method_variance([1, -0.5], delay_samples=1, nobs=0)
    with pytest.raises(InvalidParameterError, match=r"ar, ma: expected one model \(1-D lag polynomials\)"):
        normal_method_variance([[1, -0.5]], delay_samples=1, nobs=10)
    with pytest.raises(UnstableModelError, match=r"ar: the model \[1.0, -1.1\] is unstable"):
        normal_method_variance([1, -1.1], delay_samples=1, nobs=10)
    with pytest.raises(InvalidParameterError, match="convention: expected 'chi2_1' or 'thesis', got 'bonferroni'"):
        profile_quantile(0.95, "bonferroni")
    with pytest.raises(InvalidParameterError, match="quantile: expected a chi-square cut-off > 0, got -1"):
        profile_likelihood_interval(np.sin(np.arange(80.0)) + np.arange(80) % 3, delay_samples=1, order=1, quantile=-1)
    y = 1.1 ** np.arange(120) + np.random.default_rng(0).standard_normal(120)
    with pytest.raises(UnstableModelError, match=r"y: the least-squares AR\(1\) fit is unstable"):
        delta_method_interval(y, delay_samples=1, order=1)
