"""The grid bootstrap of ξ (cpa_stream/assess/grid_bootstrap.py; docs/methods.md#grid-bootstrap).

Cheap checks only (N = 300, B = 99, 6 grid points of 49 draws); its coverage is a
Monte Carlo study (benchmarks/grid_study.py, docs/validation.md#grid-bootstrap).
"""
from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import lfilter

from cpa_stream.assess.assessment import summarise_bootstrap
from cpa_stream.assess.bootstrap import AssessmentConfig, residual_bootstrap
from cpa_stream.assess.grid_bootstrap import constrained_ar_fit, grid_invert
from cpa_stream.assess.indices import harris_index
from cpa_stream.errors import InvalidParameterError
from cpa_stream.models.ar import fit_ar


def _window(n=300, seed=4):
    # the sluggish panel loop's ψ = (1 − 0.3 z⁻¹)/(1 − z⁻¹ + 0.03 z⁻²), b = 2
    e = np.random.default_rng(seed).standard_normal(n + 500)
    return lfilter([1.0, -0.3], [1.0, -1.0, 0.03], e)[500:]


@pytest.mark.parametrize("target", [1.8, 3.0, 6.0, 25.0])
def test_constraint_holds_at_the_constrained_fit(target):
    y = _window()
    x = y - y.mean()
    fit = constrained_ar_fit(x, order=3, hold_back=20, target_xi=target, delay_samples=2)
    assert fit.converged
    assert float(harris_index(fit.ar, delay_samples=2)) == pytest.approx(target, rel=1e-8)
    assert fit.rss_increase >= 0.0
    # the residuals are the fit's own: A(z⁻¹) x_t over the regression sample
    assert np.allclose(fit.resid, lfilter(fit.ar, [1.0], x)[20:])


def test_constrained_fit_at_the_estimate_is_the_ls_fit():
    y = _window()
    ls = fit_ar(y, 3, hold_back=20)
    xi_hat = float(harris_index(ls.ar[0], delay_samples=2))
    fit = constrained_ar_fit(y - y.mean(), order=3, hold_back=20, target_xi=xi_hat, delay_samples=2)
    assert np.allclose(fit.ar, ls.ar[0], atol=1e-8)
    assert fit.rss_increase == pytest.approx(0.0, abs=1e-8)


def test_constrained_fit_is_nearest_in_rss():
    """Another point of the constraint surface costs at least as much RSS."""
    y = _window()
    x = y - y.mean()
    fit = constrained_ar_fit(x, order=2, hold_back=20, target_xi=4.0, delay_samples=2)
    other = constrained_ar_fit(x, order=2, hold_back=20, target_xi=4.0, delay_samples=2, start=fit.ar + [0, 0.05, -0.04],
                               max_iter=0)
    assert float(harris_index(other.ar, delay_samples=2)) == pytest.approx(4.0, rel=1e-8)
    assert fit.rss_increase <= other.rss_increase + 1e-9


def _grid_run(seed=7, methods=("basic_log", "grid")):
    cfg = AssessmentConfig(reps=99, methods=methods, grid_points=6, grid_reps=49)
    res = residual_bootstrap(_window(), delay_samples=2, config=cfg, seed=seed)
    return res, summarise_bootstrap(res, cfg)


def test_grid_interval_contains_the_estimate_and_is_reproducible():
    res, est = _grid_run()
    lo, hi = est["xi"].ci["grid"]
    assert 1.0 <= lo < res.estimate["xi"] < hi
    assert res.grid.u.size >= 6 and res.grid.reps.shape == (res.grid.u.size, 49)
    # η = 1/ξ: the same interval, mapped; τ_s has no grid
    eta_lo, eta_hi = est["eta"].ci["grid"]
    assert eta_lo == pytest.approx(1.0 / hi) and eta_hi == pytest.approx(1.0 / lo)
    assert np.isnan(est["settling_time"].ci["grid"]).all()
    res2, est2 = _grid_run()
    assert est2["xi"].ci["grid"] == est["xi"].ci["grid"]
    assert np.array_equal(res2.grid.reps, res.grid.reps, equal_nan=True)


def test_asking_for_grid_changes_no_other_interval():
    _, with_grid = _grid_run()
    _, without = _grid_run(methods=("basic_log",))
    assert with_grid["xi"].ci["basic_log"] == without["xi"].ci["basic_log"]


def test_grid_invert_follows_a_scale_family():
    """Spread growing with the parameter: the upper limit is further out than a basic interval's."""
    u = np.linspace(-1.0, 2.0, 13)
    z = np.random.default_rng(0).standard_normal(4000)
    reps = u[:, None] + (0.2 + 0.1 * (u[:, None] + 1.0)) * z[None, :]
    lo, hi = grid_invert(u, reps, 0.5, 0.95)
    # exact: u ± 1.96 (0.2 + 0.1 (u + 1)) = 0.5, i.e. lo = (0.5 − 0.588)/1.196, hi = (0.5 + 0.588)/0.804
    assert lo == pytest.approx((0.5 - 0.392 - 0.196) / 1.196, abs=0.03)
    assert hi == pytest.approx((0.5 + 0.392 + 0.196) / 0.804, abs=0.03)


def test_grid_needs_the_ar_route():
    with pytest.raises(InvalidParameterError, match="grid"):
        AssessmentConfig(model="arma", methods=("grid",))
    with pytest.raises(InvalidParameterError, match="grid"):
        AssessmentConfig(bias_correction="kilian", methods=("grid",))


@pytest.mark.parametrize("target", [1.8, 6.0, 25.0])
def test_radial_path_meets_the_constraint(target):
    from cpa_stream.assess.grid_bootstrap import _Problem

    y = _window()
    prob = _Problem(y - y.mean(), 3, 20, 2)
    fit = prob.fit_radial(float(np.log(target - 1.0)))
    assert fit.converged
    assert float(harris_index(fit.ar, delay_samples=2)) == pytest.approx(target, rel=1e-8)
    # the roots of the window's model, all scaled by one factor
    ratio = np.sort(np.abs(np.roots(fit.ar))) / np.sort(np.abs(np.roots(np.r_[1.0, prob.a_hat])))
    assert np.allclose(ratio, ratio[0])
