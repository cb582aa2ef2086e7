"""Batched ARMA fitting (docs/methods.md#arma-estimators) and model comparison across classes.

Reference: statsmodels ``ARIMA(order=(p, 0, q), trend="n").fit()`` (exact Gaussian
ML) on demeaned data. The default estimator is conditional least squares (CSS), so
that agreement is statistical, O(1/N), not to rounding; the tolerances below are
what CSS vs exact ML gives at N = 1000 (measured: ξ within 1.2 % on the worked
example). ``method="ml"`` is the same estimator as statsmodels: its likelihood is
checked to 1e-9 and its optimum to optimiser precision.
"""
from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy.signal import lfilter
from statsmodels.tsa.arima.model import ARIMA

from cpa_stream.models.ar import fit_ar
from cpa_stream.models.arma import (
    AR_KAPPA_LIMIT,
    ARMAFit,
    arma_min_length,
    fit_arma,
)
from cpa_stream.models.arma_ml import exact_loglike
from cpa_stream.errors import ConstantDataError, InsufficientDataError, InvalidParameterError, NonFiniteDataError
from cpa_stream.assess.indices import harris_index
from cpa_stream.models.model_select import select_model

XI_TRUE = 1.516078  # tests/data/validation_reference.json
XI_AR10_PSEUDO_TRUE = 1.299


@pytest.fixture(scope="module")
def worked_example():
    """Closed loop ψ = C/A of the worked example (docs/methods.md#worked-example) (same construction as tests/test_indices.py)."""
    ctrl_den = np.array([0.33, -0.1, 0.0, 0.0, -0.23])
    num = np.convolve([1, -0.4], ctrl_den)
    den = np.convolve([1, -0.67], ctrl_den) + np.r_[0, 0, 0, 0, 0.33 * 0.7, -0.33 * 0.47]
    return den / den[0], num / num[0]


def simulate(ar, ma, n, seeds, sigma=0.6, burn=500):
    """``y = (C/A) a`` per seed, ``a ~ N(0, σ²)``, burn-in discarded."""
    rows = [lfilter(ma, ar, np.random.default_rng(s).normal(0.0, sigma, n + burn))[burn:] for s in seeds]
    return np.array(rows)


def statsmodels_result(x, p, q):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # convergence / non-invertible-start chatter
        return ARIMA(x - x.mean(), order=(p, 0, q), trend="n").fit(method_kwargs={"maxiter": 1000})


def statsmodels_fit(x, p, q):
    """Exact-ML reference; polynomials converted to the sign convention of docs/methods.md#conventions-and-signals."""
    res = statsmodels_result(x, p, q)
    return np.r_[1.0, -res.arparams], np.r_[1.0, res.maparams]


def css_residuals(x, ar, ma, hold_back):
    """Independent CSS residuals: ``e = A x`` for ``t ≥ h``, then ``a = e / C`` from rest."""
    e = lfilter(ar, [1.0], x)[hold_back:]
    return lfilter([1.0], ma, e)


# --------------------------------------------------------------------------- agreement with statsmodels


@pytest.mark.parametrize(
    "ar_true, ma_true, coef_atol",
    [
        pytest.param([1, -0.6], [1, 0.4], 0.02, id="arma11"),
        pytest.param([1, -1.0, 0.5], [1, -0.3], 0.03, id="arma21"),
    ],
)
@pytest.mark.slow   # statsmodels' exact ML fit is the reference (seconds each)
def test_well_identified_models_match_statsmodels_ml(ar_true, ma_true, coef_atol):
    p, q = len(ar_true) - 1, len(ma_true) - 1
    y = simulate(ar_true, ma_true, 1000, seeds=[0, 1, 2], sigma=1.0)
    fit = fit_arma(y, p, q)
    assert fit.converged.all()
    for b in range(y.shape[0]):
        ar_ref, ma_ref = statsmodels_fit(y[b], p, q)
        np.testing.assert_allclose(fit.ar[b], ar_ref, atol=coef_atol)
        np.testing.assert_allclose(fit.ma[b], ma_ref, atol=coef_atol)
        xi, xi_ref = harris_index(fit.ar[b], fit.ma[b], 2), harris_index(ar_ref, ma_ref, 2)
        assert xi == pytest.approx(xi_ref, rel=0.01)


@pytest.mark.slow
def test_arma55_worked_example_xi_matches_statsmodels_ml(worked_example):
    """ARMA(5,5) is over-parameterised (coefficients not identified), so compare ξ: within 2 %."""
    ar, ma = worked_example
    y = simulate(ar, ma, 1000, seeds=[0, 1, 2])
    fit = fit_arma(y, 5, 5)
    xi = harris_index(fit.ar, fit.ma, 4)
    for b in range(y.shape[0]):
        xi_ref = harris_index(*statsmodels_fit(y[b], 5, 5), 4)
        assert xi[b] == pytest.approx(xi_ref, rel=0.02)


# --------------------------------------------------------------------------- exact ML


@pytest.mark.parametrize("p, q", [(2, 1), (5, 5)])
def test_exact_loglike_equals_statsmodels_at_the_same_parameters(worked_example, p, q):
    """Kalman filter check, independent of any optimiser: statsmodels loglike at (params, σ̂²)."""
    y = simulate(*worked_example, 300, seeds=[25])[0]
    x = y - y.mean()
    res = statsmodels_result(y, p, q)
    llf, sigma2, v = exact_loglike(x[None], np.r_[1.0, -res.arparams][None], np.r_[1.0, res.maparams][None])
    ref = res.model.loglike(np.r_[res.arparams, res.maparams, sigma2])
    assert llf[0] == pytest.approx(ref, rel=1e-9)
    assert v.shape == (1, 300)


@pytest.mark.parametrize(
    "ar_true, ma_true",
    [pytest.param([1, -0.6], [1, 0.4], id="arma11"), pytest.param([1, -1.0, 0.5], [1, -0.3], id="arma21")],
)
def test_ml_equals_statsmodels_ml(ar_true, ma_true):
    """Same estimator, so agreement is to optimiser precision, not statistical."""
    p, q = len(ar_true) - 1, len(ma_true) - 1
    y = simulate(ar_true, ma_true, 200, seeds=[26, 27], sigma=1.0)
    fit = fit_arma(y, p, q, method="ml")
    assert fit.converged.all() and fit.method == "ml" and fit.nobs == 200 and fit.resid.shape == (2, 200)
    for b in range(2):
        res = statsmodels_result(y[b], p, q)
        np.testing.assert_allclose(fit.ar[b], np.r_[1.0, -res.arparams], atol=2e-4)
        np.testing.assert_allclose(fit.ma[b], np.r_[1.0, res.maparams], atol=2e-4)
        assert -0.5 * fit.aic[b] + (p + q + 1) == pytest.approx(res.llf, abs=1e-5)
        assert fit.sigma2[b] == pytest.approx(res.params[-1], rel=1e-3)


@pytest.mark.slow
def test_ml_arma55_reaches_the_statsmodels_optimum(worked_example):
    """At N = 300 our optimum is at least as good as statsmodels' (ARMA(5,5) is multimodal and
    its optimum here sits near the MA unit root of the truth: seed 28 has MA root 0.99995)."""
    y = simulate(*worked_example, 300, seeds=[28, 29, 30])
    fit = fit_arma(y, 5, 5, method="ml")
    llf = -0.5 * fit.aic + 11
    for b in range(y.shape[0]):
        res = statsmodels_result(y[b], 5, 5)
        assert llf[b] >= res.llf - 1e-3
        xi_ref = harris_index(np.r_[1.0, -res.arparams], np.r_[1.0, res.maparams], 4)
        assert harris_index(fit.ar[b], fit.ma[b], 4) == pytest.approx(xi_ref, rel=0.01)


# --------------------------------------------------------------------------- the worked example: AR bias


def test_long_realisation_arma_recovers_xi_where_ar10_is_biased(worked_example):
    """With an MA zero on the unit circle AR(10) converges to ≈1.30, ARMA(5,5) to 1.516.

    se(ξ̂) at N = 20000 is ≈ 0.011 (T2.7: Var ≈ 2.354/N), so 0.05 is > 4 se.
    """
    ar, ma = worked_example
    y = simulate(ar, ma, 20000, seeds=[11])
    arma = fit_arma(y, 5, 5)
    xi_arma = float(harris_index(arma.ar[0], arma.ma[0], 4))
    xi_ar = float(harris_index(fit_ar(y, 10).ar[0], None, 4))
    assert xi_arma == pytest.approx(XI_TRUE, abs=0.05)
    assert xi_ar == pytest.approx(XI_AR10_PSEUDO_TRUE, abs=0.04)
    assert xi_arma - xi_ar > 0.15
    # the fitted MA polynomial carries the integral action's zero near z = 1
    assert np.abs(np.roots(arma.ma[0])).max() > 0.95


# --------------------------------------------------------------------------- estimator properties


def test_resid_sigma2_and_aic_are_the_css_of_the_returned_model(worked_example):
    y = simulate(*worked_example, 600, seeds=[3, 4])
    fit = fit_arma(y, 5, 5, hold_back=7)
    assert fit.resid.shape == (2, 600 - 7) and fit.nobs == 593 and fit.order == (5, 5)
    for b in range(2):
        ref = css_residuals(y[b] - y[b].mean(), fit.ar[b], fit.ma[b], 7)
        np.testing.assert_allclose(fit.resid[b], ref, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(fit.sigma2, np.mean(fit.resid**2, axis=1), rtol=1e-12)
    np.testing.assert_allclose(fit.aic, 593 * (np.log(2 * np.pi * fit.sigma2) + 1) + 2 * 11, rtol=1e-12)
    np.testing.assert_allclose(fit.mean, y.mean(axis=1))


def test_css_is_minimised_not_just_reduced(worked_example):
    """The statsmodels ML point, scored by CSS, is no better than ours (we minimise CSS)."""
    y = simulate(*worked_example, 1000, seeds=[5])
    fit = fit_arma(y, 2, 2)
    x = y[0] - y[0].mean()
    ar_ref, ma_ref = statsmodels_fit(y[0], 2, 2)
    css_ref = np.sum(css_residuals(x, ar_ref, ma_ref, 2) ** 2)
    assert np.sum(fit.resid[0] ** 2) <= css_ref * (1 + 1e-9)
    # and a perturbed point is strictly worse
    worse = np.sum(css_residuals(x, fit.ar[0] + np.r_[0, 0.02, 0], fit.ma[0], 2) ** 2)
    assert worse > np.sum(fit.resid[0] ** 2)


def test_batch_rows_are_fitted_independently(worked_example):
    y = simulate(*worked_example, 400, seeds=[6, 7, 8])
    batch = fit_arma(y, 3, 2)
    for b in range(3):
        single = fit_arma(y[b], 3, 2)
        np.testing.assert_allclose(batch.ar[b], single.ar[0], atol=1e-8)
        np.testing.assert_allclose(batch.ma[b], single.ma[0], atol=1e-8)
        assert batch.converged[b] == single.converged[0]


def test_pure_ar_equals_least_squares():
    y = simulate([1, -0.5, 0.2], [1], 500, seeds=[9, 10], sigma=1.0)
    fit = fit_arma(y, 2, 0)
    np.testing.assert_allclose(fit.ar, fit_ar(y, 2).ar, atol=1e-10)
    assert fit.ma.shape == (2, 1)


def test_pure_ma_recovers_coefficients():
    y = simulate([1], [1, 0.5, -0.3], 3000, seeds=[12], sigma=1.0)
    fit = fit_arma(y, 0, 2)
    assert fit.ar.shape == (1, 1)
    np.testing.assert_allclose(fit.ma[0], [1, 0.5, -0.3], atol=0.05)


def test_non_invertible_truth_gives_the_invertible_twin():
    """y = (1 − 2z⁻¹) a has the spectrum of (1 − 0.5z⁻¹)·2a: the fit must be the invertible one."""
    y = simulate([1], [1, -2.0], 4000, seeds=[13], sigma=1.0)
    fit = fit_arma(y, 0, 1, start=(np.ones((1, 1)), np.array([[1.0, -2.0]])))
    assert fit.ma[0, 1] == pytest.approx(-0.5, abs=0.05)
    assert fit.sigma2[0] == pytest.approx(4.0, rel=0.1)


def test_unit_root_ma_stays_on_the_admissible_side():
    """Over-differenced white noise has C = 1 − z⁻¹ exactly: the fit approaches it from inside."""
    rng = np.random.default_rng(14)
    y = np.diff(rng.standard_normal((4, 1001)), axis=1)
    fit = fit_arma(y, 1, 1)
    roots_ma = np.abs(np.stack([np.roots(m) for m in fit.ma])).max(axis=1)
    roots_ar = np.abs(np.stack([np.roots(a) for a in fit.ar])).max(axis=1)
    assert (roots_ma < 1).all() and (roots_ma > 0.95).all()
    assert (roots_ar < 1).all()


def test_ar_roots_are_kept_off_the_unit_circle():
    """A random walk is outside the model class: the AR root stops at the documented bound."""
    y = np.cumsum(np.random.default_rng(31).standard_normal((2, 2000)), axis=1)
    for method in ("css", "ml"):
        fit = fit_arma(y, 1, 1, method=method)
        assert (np.abs(fit.ar[:, 1]) <= AR_KAPPA_LIMIT + 1e-12).all()
        assert (np.abs(fit.ar[:, 1]) > 0.99).all()


def test_warm_start_from_a_fit_converges_faster(worked_example):
    y = simulate(*worked_example, 800, seeds=[15, 16])
    cold = fit_arma(y, 5, 5)
    warm = fit_arma(y, 5, 5, start=cold)
    assert warm.n_iter < cold.n_iter
    np.testing.assert_allclose(warm.sigma2, cold.sigma2, rtol=1e-6)


def test_iteration_cap_is_reported_as_not_converged(worked_example):
    y = simulate(*worked_example, 800, seeds=[17, 18])
    fit = fit_arma(y, 5, 5, max_iter=1)
    assert fit.n_iter == 1 and not fit.converged.any()
    assert isinstance(fit, ARMAFit) and fit.method == "css"


# --------------------------------------------------------------------------- model comparison


def test_select_model_prefers_arma_on_the_integral_action_loop(worked_example):
    y = simulate(*worked_example, 4000, seeds=[19])
    sel = select_model(y, [("ar", 4), ("ar", 10), ("arma", (5, 5))])
    assert sel.hold_back == 10 and sel.nobs == 4000 - 10
    assert all(f.nobs == sel.nobs for f in sel.fits)
    assert sel.candidates[int(sel.best[0])] == ("arma", (5, 5))
    xi = harris_index(sel.ar, sel.ma, 4)
    assert xi[0] == pytest.approx(XI_TRUE, abs=0.1)


def test_select_model_prefers_ar_on_an_ar_process():
    y = simulate([1, -0.7], [1], 3000, seeds=[20, 21], sigma=1.0)
    sel = select_model(y, [("ar", 1), ("arma", (1, 1)), ("arma", (2, 2))], ic="bic")
    assert [sel.candidates[i] for i in sel.best] == [("ar", 1), ("ar", 1)]
    assert sel.ar.shape == (2, 3)  # padded to the widest candidate, AR(2) of ARMA(2, 2)
    np.testing.assert_allclose(sel.ar, np.c_[sel.fits[0].ar, np.zeros(2)])
    np.testing.assert_allclose(sel.ma, np.ones((2, 1)) * np.r_[1.0, 0, 0])
    np.testing.assert_allclose(sel.sigma2, sel.fits[0].sigma2)


def test_ar_and_arma_q0_candidates_score_identically_on_the_common_sample():
    y = simulate([1, -0.5, 0.25], [1, 0.3], 800, seeds=[22], sigma=1.0)
    sel = select_model(y, [("ar", 2), ("arma", (2, 0)), ("arma", (3, 1))])
    assert sel.criterion[0, 0] == pytest.approx(sel.criterion[0, 1], rel=1e-10)


def test_ar_candidates_reproduce_select_ar_order_table():
    ar_select = pytest.importorskip("cpa_stream.models.ar_select", reason="cpa_stream.models.ar_select not available")
    y = simulate([1, -0.6, 0.3], [1, 0.5], 1000, seeds=[23, 24], sigma=1.0)
    sel = select_model(y, [("ar", p) for p in range(1, 7)])
    ref = ar_select.select_ar_order(y, max_order=6, ic="aic")
    np.testing.assert_allclose(sel.criterion, ref.ic_table, rtol=1e-9)


# --------------------------------------------------------------------------- errors


@pytest.mark.parametrize("p, q", [(-1, 1), (1, -2), (2.5, 1), (True, 1), (1, "2")])
def test_bad_orders_are_rejected(p, q):
    with pytest.raises(InvalidParameterError, match=r"(p|q): expected an integer >= 0, got"):
        fit_arma(np.random.default_rng(0).standard_normal(200), p, q)


def test_arma00_is_rejected():
    with pytest.raises(InvalidParameterError, match=r"p \+ q must be >= 1"):
        fit_arma(np.random.default_rng(0).standard_normal(200), 0, 0)


def test_too_short_series_names_the_requirement():
    need = arma_min_length(5, 5)
    y = np.random.default_rng(0).standard_normal(need - 1)
    with pytest.raises(InsufficientDataError, match=rf"{need - 1} samples, but at least {need} are needed"):
        fit_arma(y, 5, 5)
    assert fit_arma(np.random.default_rng(0).standard_normal(need), 5, 5).nobs == need - 5


def test_non_finite_and_constant_data_are_rejected():
    y = np.random.default_rng(0).standard_normal(200)
    y[10] = np.nan
    with pytest.raises(NonFiniteDataError, match="1 non-finite value"):
        fit_arma(y, 1, 1)
    with pytest.raises(ConstantDataError, match="constant"):
        fit_arma(np.ones((2, 200)), 1, 1)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"method": "mle"}, r"method must be 'css' or 'ml', got 'mle'"),
        ({"method": "ml", "hold_back": 3}, r"hold_back applies to method='css' only .*got 3"),
        ({"max_iter": 2.5}, r"max_iter must be an integer >= 1, got 2.5"),
        ({"max_iter": 0}, r"max_iter must be an integer >= 1, got 0"),
        ({"tol": 0.0}, r"tol must be > 0, got 0.0"),
        ({"hold_back": 0}, r"hold_back \(0\) must be >= p \(1\)"),
        ({"start": (np.ones(3), np.ones(2))}, r"start: expected \(ar, ma\) of shapes"),
    ],
)
def test_bad_options_are_rejected(kwargs, match):
    with pytest.raises(InvalidParameterError, match=match):
        fit_arma(np.random.default_rng(0).standard_normal(200), 1, 1, **kwargs)


@pytest.mark.parametrize(
    "candidates, match",
    [
        ([], "candidates: expected a non-empty list"),
        ("ar", "candidates: expected a non-empty list"),
        ([("ma", 2)], r"each entry must be \('ar', p >= 1\)"),
        ([("ar", 0)], r"each entry must be .*got \('ar', 0\)"),
        ([("arma", (0, 0))], r"p \+ q >= 1, got \('arma', \(0, 0\)\)"),
    ],
)
def test_bad_candidates_are_rejected(candidates, match):
    with pytest.raises(InvalidParameterError, match=match):
        select_model(np.random.default_rng(0).standard_normal(200), candidates)


def test_bad_criterion_is_rejected():
    with pytest.raises(InvalidParameterError, match=r"ic: expected one of \['aic', 'bic'\], got 'hqic'"):
        select_model(np.random.default_rng(0).standard_normal(200), [("ar", 1)], ic="hqic")
