"""Residual bootstrap (docs/methods.md#residual-bootstrap): reproducibility, draws, filtering, accuracy of se."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import lfilter

from cpa_stream.models.ar import fit_ar
from cpa_stream.assess.bootstrap import AssessmentConfig, filter_rows, residual_bootstrap
from cpa_stream.errors import InvalidParameterError, UnstableModelError
from cpa_stream.assess.indices import harris_index

AR2 = np.array([1.0, -0.8, 0.3])  # y_t = 0.8 y_{t−1} − 0.3 y_{t−2} + a_t
B_HORIZON = 2


def _ar2(n: int, seed: int, rows: int | None = None) -> np.ndarray:
    rng = np.random.default_rng(seed)
    shape = (n + 300,) if rows is None else (rows, n + 300)
    return lfilter([1.0], AR2, rng.standard_normal(shape), axis=-1)[..., 300:]


@pytest.fixture(scope="module")
def window():
    return _ar2(600, seed=7)


FIXED = AssessmentConfig(reps=199, order=2)


def test_seed_reproduces_and_differs(window):
    a = residual_bootstrap(window, delay_samples=B_HORIZON, config=FIXED, seed=123)
    b = residual_bootstrap(window, delay_samples=B_HORIZON, config=FIXED, seed=np.random.SeedSequence(123))
    c = residual_bootstrap(window, delay_samples=B_HORIZON, config=FIXED, seed=124)
    np.testing.assert_array_equal(a.replicates["xi"], b.replicates["xi"])
    assert not np.allclose(a.replicates["xi"], c.replicates["xi"])
    assert a.estimate == c.estimate  # the point estimate does not depend on the seed


def test_point_estimate_is_the_window_fit(window):
    res = residual_bootstrap(window, delay_samples=B_HORIZON, config=FIXED, seed=0)
    fit = fit_ar(window, 2)
    assert res.estimate["xi"] == pytest.approx(float(harris_index(fit.ar[0], delay_samples=B_HORIZON)), rel=1e-12)
    assert res.estimate["eta"] == pytest.approx(1 / res.estimate["xi"])
    assert res.model == "ar(2)" and res.order == 2
    assert res.replicates["xi"].shape == (199,)
    assert (res.replicate_orders == 2).all()
    assert res.n == 600 and res.burn_in >= 200


def test_parametric_and_nonparametric_agree_in_spread_not_values(window):
    cfg_p = AssessmentConfig(reps=199, order=2, draw="parametric")
    non = residual_bootstrap(window, delay_samples=B_HORIZON, config=FIXED, seed=5)
    par = residual_bootstrap(window, delay_samples=B_HORIZON, config=cfg_p, seed=5)
    assert not np.allclose(non.replicates["xi"], par.replicates["xi"])
    ratio = np.std(par.replicates["xi"]) / np.std(non.replicates["xi"])
    assert 0.75 < ratio < 1.33  # Gaussian innovations: both draws estimate the same spread


def test_nonparametric_draws_only_fitted_residuals():
    """Every nonparametric innovation is one of the window's residuals, re-centred to zero mean."""
    from cpa_stream.assess.bootstrap import _draw

    rng = np.random.default_rng(0)
    resid = np.array([[1.0, 2.0, 4.0]])
    e = _draw(rng, resid, np.array([1.0]), (5, 50), "nonparametric")
    assert set(np.round(np.unique(e), 12)) <= {round(v - 7 / 3, 12) for v in (1.0, 2.0, 4.0)}
    assert e.shape == (5, 50)


def test_filter_rows_matches_lfilter_per_row():
    rng = np.random.default_rng(3)
    e = rng.standard_normal((4, 120))
    ar = np.array([[1, -0.5, 0.1], [1, 0.3, 0.0], [1, -1.2, 0.5], [1, 0.0, 0.0]])
    ma = np.array([[1, 0.4], [1, 0.0], [1, -0.7], [1, 0.2]])
    out = filter_rows(ar, ma, e)
    for i in range(4):
        np.testing.assert_allclose(out[i], lfilter(ma[i], ar[i], e[i]), rtol=1e-12, atol=1e-12)


def test_bootstrap_se_matches_monte_carlo_sd():
    """Seeded: the bootstrap se of ξ̂ estimates the true sampling sd of ξ̂.

    Truth: sd of ξ̂ over 2000 simulated AR(2) series of N = 1000 (one batched fit;
    its own relative error ≈ 1.6 %). Bootstrap: mean se over 8 independent windows,
    B = 300 each. A single window's se scatters by ≈ ±20 % (it is evaluated at
    that window's φ̂), the mean of 8 by ≈ ±7 %; tolerance ±20 % (≈ 3 sd).
    """
    truth = np.std(harris_index(fit_ar(_ar2(1000, 42, rows=2000), 2).ar, delay_samples=B_HORIZON), ddof=1)
    windows = _ar2(1000, 43, rows=8)
    cfg = AssessmentConfig(reps=300, order=2)
    se = [np.std(residual_bootstrap(w, delay_samples=B_HORIZON, config=cfg, seed=i).replicates["xi"], ddof=1)
          for i, w in enumerate(windows)]
    assert float(np.mean(se)) == pytest.approx(truth, rel=0.20)


def test_nested_bootstrap_for_bootstrap_t(window):
    cfg = AssessmentConfig(reps=59, order=2, methods=("percentile", "bootstrap_t"), nested_reps=20)
    res = residual_bootstrap(window, delay_samples=B_HORIZON, config=cfg, seed=1)
    assert res.se_inner is not None and res.se_inner["xi"].shape == (59,)
    outer = np.std(res.replicates["xi"], ddof=1)
    inner = np.nanmedian(res.se_inner["xi"])
    assert np.isfinite(res.se_inner["xi"]).all()
    assert 0.6 < inner / outer < 1.6  # each replicate's inner se estimates the same sampling spread
    no_t = residual_bootstrap(window, delay_samples=B_HORIZON, config=FIXED, seed=1)
    assert no_t.se_inner is None  # only computed when requested


def test_difference_reduces_n_and_fits_increments():
    walk = np.cumsum(_ar2(400, seed=9))
    cfg = AssessmentConfig(reps=39, order=2, difference=1)
    res = residual_bootstrap(walk, delay_samples=B_HORIZON, config=cfg, seed=0)
    assert res.n == 399
    direct = fit_ar(np.diff(walk), 2)
    assert res.estimate["xi"] == pytest.approx(float(harris_index(direct.ar[0], delay_samples=B_HORIZON)))


def test_burn_in_grows_with_the_slowest_pole():
    slow = lfilter([1.0], [1, -0.995], np.random.default_rng(2).standard_normal(3000))
    res = residual_bootstrap(slow, delay_samples=1, config=AssessmentConfig(reps=39, order=1), seed=0)
    assert res.burn_in > 2000  # log(1e-10)/log(0.99…) ≫ 200
    res = residual_bootstrap(slow, delay_samples=1, config=AssessmentConfig(reps=39, order=1, burn_in=50), seed=0)
    assert res.burn_in == 50


def test_unstable_window_fit_raises():
    y = 1.1 ** np.arange(120) + np.random.default_rng(0).standard_normal(120)
    with pytest.raises(UnstableModelError, match=r"y: the window's fitted ar\(1\) model has a root on or outside"):
        residual_bootstrap(y, delay_samples=1, config=AssessmentConfig(reps=39, order=1), seed=0)


def test_input_errors(window):
    with pytest.raises(InvalidParameterError, match=r"y: expected one window of shape \(N,\), got shape \(2, 300\)"):
        residual_bootstrap(window.reshape(2, 300), delay_samples=2, config=FIXED)
    with pytest.raises(InvalidParameterError, match="config: expected an AssessmentConfig, got dict"):
        residual_bootstrap(window, delay_samples=2, config={"reps": 10})


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"reps": 20}, r"reps: at level 0.95 the percentile ranks need .* reps >= 39, got 20"),
        ({"reps": 1.5}, r"reps: expected an integer >= 2, got 1.5"),
        ({"order": 0}, r"order: expected an integer >= 1, got 0"),
        ({"order": "bic"}, r"order: expected an integer >= 1, got 'bic'"),
        ({"max_order": 0}, r"max_order: expected an integer >= 1, got 0"),
        ({"model": "arx"}, r"model: expected one of \['ar', 'arma', 'auto'\], got 'arx'"),
        ({"arma_order": (5,)}, r"arma_order: expected a pair \(p, q\), got \(5,\)"),
        ({"arma_order": (5, -1)}, r"arma_order\[1\] \(q\): expected an integer >= 0, got -1"),
        ({"draw": "wild"}, r"draw: expected one of \['nonparametric', 'parametric'\], got 'wild'"),
        ({"reselect_order": 1}, r"reselect_order: expected True or False, got 1"),
        ({"burn_in": -1}, r"burn_in: expected an integer >= 0, got -1"),
        ({"level": 1.0}, r"level: expected a confidence level strictly between 0 and 1, got 1.0"),
        ({"methods": ("normal", "abc")}, r"methods: unknown interval method\(s\) \['abc'\]; valid: \['normal', 'bc_normal', 'percentile', 'bc_percentile', 'bootstrap_t', 'basic', 'basic_log', 'studentized_log', 'bca', 'fdb_basic_log', 'fdb_percentile', 'fdb_grid_log', 'grid'\]"),
        ({"nested_reps": 1}, r"nested_reps: expected an integer >= 2, got 1"),
        ({"threshold": 0}, r"threshold \(ε_s\): expected a number > 0, got 0"),
        ({"difference": -1}, r"difference: expected an integer >= 0, got -1"),
    ],
    ids=lambda v: v if isinstance(v, str) and len(v) < 30 else None,
)
def test_config_errors(kwargs, message):
    with pytest.raises(InvalidParameterError, match=message):
        AssessmentConfig(**kwargs)


def test_config_defaults_follow_design():
    cfg = AssessmentConfig()
    assert (cfg.reps, cfg.order, cfg.max_order, cfg.level) == (1000, "aic", 20, 0.95)
    assert "bootstrap_t" not in cfg.methods and cfg.nested_reps == 50
    assert AssessmentConfig(methods="normal").methods == ("normal",)


def test_aic_reselection_on_every_replicate(window):
    cfg = AssessmentConfig(reps=99, order="aic", max_order=8)
    res = residual_bootstrap(window, delay_samples=B_HORIZON, config=cfg, seed=0)
    assert res.model == f"ar({res.order})"
    assert len(np.unique(res.replicate_orders)) > 1  # order uncertainty is carried
    fixed = residual_bootstrap(window, delay_samples=B_HORIZON, config=AssessmentConfig(reps=99, max_order=8, reselect_order=False), seed=0)
    assert (fixed.replicate_orders == fixed.order).all()


def test_arma_route():
    arma = pytest.importorskip("cpa_stream.models.arma")
    y = lfilter([1.0, 0.4], [1.0, -0.6], np.random.default_rng(4).standard_normal(800))
    cfg = AssessmentConfig(reps=39, model="arma", arma_order=(1, 1))
    res = residual_bootstrap(y, delay_samples=2, config=cfg, seed=0)
    fit = arma.fit_arma(y, 1, 1)
    assert res.model == "arma(1,1)"
    assert res.estimate["xi"] == pytest.approx(float(np.squeeze(harris_index(fit.ar, fit.ma, delay_samples=2))), rel=1e-9)
    assert np.isfinite(res.replicates["xi"]).sum() >= 35


@pytest.mark.parametrize(("ar", "ma"), [([1.0, -0.6, 0.2], [1.0]), ([1.0, -0.9], [1.0, 0.4, -0.2]), ([1.0], [1.0, 0.5])],
                         ids=["ar2", "arma12", "ma1"])
def test_filter_shared_equals_lfilter_row_by_row(ar, ma):
    from scipy.signal import lfilter

    from cpa_stream.assess.bootstrap import filter_shared

    e = np.random.default_rng(7).standard_normal((25, 300))
    np.testing.assert_allclose(filter_shared(np.array(ar), np.array(ma), e), lfilter(ma, ar, e, axis=1),
                               rtol=1e-10, atol=1e-12)
