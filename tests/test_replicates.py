"""Replicates reduced on the fly to lag products (cpa_stream.assess.replicates) and the LS fits from them.

The compiled path must give what the series path gives: the same lag products,
edges and means as filter_shared + prepare_blocks, the same AR fits as fit_ar /
select_ar_order on the series, and residual_bootstrap's replicates must be
exactly "resampled residuals filtered through the window's model, refitted".
"""
from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import lfilter

from cpa_stream.models import ar as ar_mod
from cpa_stream.assess import bootstrap as bs
from cpa_stream.models.ar_select import select_ar_order, select_ar_order_products
from cpa_stream.assess.assessment import AssessmentConfig
from cpa_stream.errors import InsufficientDataError, InvalidParameterError, NonFiniteDataError
from cpa_stream.assess.indices import closed_loop_indices
from cpa_stream.assess.replicates import shared_model_products

MODELS = {
    "ar2": (np.array([1.0, -1.2, 0.5]), np.ones(1)),
    "arma(2,2)": (np.array([1.0, -0.9, 0.2]), np.array([1.0, 0.4, -0.3])),
    "ar1 near unit": (np.array([1.0, -0.97]), np.ones(1)),
    "white": (np.ones(1), np.array([1.0, 0.5])),
}


def _series_path(ar, ma, e_tb, burn):
    y = bs.filter_shared(ar, ma, np.ascontiguousarray(e_tb.T))[:, burn:]
    return y


@pytest.mark.parametrize("name", list(MODELS))
@pytest.mark.parametrize("p,h", [(1, 1), (6, 6), (6, 9), (20, 20)])
def test_products_equal_the_series_products(name, p, h):
    ar, ma = MODELS[name]
    rng = np.random.default_rng(7)
    burn, n, b = 60, 400, 37
    e = rng.standard_normal((burn + n, b)) + 3.0        # a non-zero mean: the demeaning correction is exercised
    prod = shared_model_products(ar, ma, e, burn=burn, max_lag=p, hold_back=h)
    y = _series_path(ar, ma, e, burn)
    x = y - y.mean(axis=1, keepdims=True)
    want = np.stack([np.einsum("bt,bt->b", x[:, k:], x[:, : n - k]) for k in range(p + 1)], axis=1)
    scale = np.abs(want).max()
    assert prod.n == n and prod.lags.shape == (b, p + 1)
    assert np.abs(prod.lags - want).max() <= 1e-12 * scale
    np.testing.assert_allclose(prod.mean, y.mean(axis=1), rtol=0, atol=1e-12 * np.abs(y).max())
    np.testing.assert_allclose(prod.head, x[:, :h], rtol=0, atol=1e-12 * np.abs(y).max())
    np.testing.assert_allclose(prod.tail, x[:, n - p:], rtol=0, atol=1e-12 * np.abs(y).max())
    np.testing.assert_allclose(prod.gram(p, h), ar_mod.lagged_gram(x, p, h), rtol=0, atol=1e-12 * scale)


@pytest.mark.parametrize("order", [1, 4, 10])
def test_fit_from_products_equals_fit_ar_on_the_series(order):
    ar, ma = MODELS["arma(2,2)"]
    e = np.random.default_rng(3).standard_normal((250 + 800, 64))
    prod = shared_model_products(ar, ma, e, burn=250, max_lag=order, hold_back=order)
    want = ar_mod.fit_ar(_series_path(ar, ma, e, 250), order, residuals=False)
    got = ar_mod.fit_ar_products(prod, order)
    np.testing.assert_allclose(got.ar, want.ar, rtol=0, atol=1e-10)
    np.testing.assert_allclose(got.sigma2, want.sigma2, rtol=1e-10)
    assert got.nobs == want.nobs and got.hold_back == order and got.resid is None


def test_order_selection_from_products_equals_select_ar_order_on_the_series():
    ar, ma = MODELS["arma(2,2)"]
    e = np.random.default_rng(4).standard_normal((200 + 600, 80))
    prod = shared_model_products(ar, ma, e, burn=200, max_lag=12, hold_back=12)
    want = select_ar_order(_series_path(ar, ma, e, 200), 12, residuals=False)
    got = select_ar_order_products(prod, 12)
    assert (got.order == want.order).all() and len(set(got.order.tolist())) > 1   # orders really vary by row
    np.testing.assert_allclose(got.ic_table, want.ic_table, rtol=1e-11)
    np.testing.assert_allclose(got.ar, want.ar, rtol=0, atol=1e-10)


@pytest.mark.parametrize("order", [10, "aic"])
def test_bootstrap_replicates_are_resampled_residuals_through_the_window_model(order):
    """Rebuild the replicates by hand (draw, lfilter per replicate, statsmodels-equal refit): same ξ and τ_s."""
    y = lfilter([1.0, 0.3], [1.0, -0.8, 0.2], np.random.default_rng(0).standard_normal(700))
    cfg = AssessmentConfig(reps=60, order=order, max_order=8, methods=("percentile",))
    res = bs.residual_bootstrap(y, delay_samples=2, config=cfg, seed=11)
    rng = np.random.default_rng(11)
    point, fixed = bs._point_fit(y, cfg)
    e = bs._draw(rng, point.resid, point.sigma2, (y.size + res.burn_in, cfg.reps), cfg.draw)
    series = np.stack([lfilter(point.ma[0], point.ar[0], e[:, b])[res.burn_in:] for b in range(cfg.reps)])
    refit = (ar_mod.fit_ar(series, fixed, residuals=False) if fixed is not None
             else select_ar_order(series, cfg.max_order, residuals=False))
    ind = closed_loop_indices(refit.ar, np.ones((cfg.reps, 1)), delay_samples=2, threshold=cfg.threshold)
    np.testing.assert_allclose(res.replicates["xi"], ind.xi, rtol=1e-9)
    assert (res.replicate_orders == refit.order).all()
    tau = np.asarray(ind.settling_time, float)
    tau[tau < 0] = np.nan
    np.testing.assert_array_equal(res.replicates["settling_time"], tau)


def test_bad_arguments_are_named():
    ar, ma = MODELS["ar2"]
    e = np.zeros((50, 3))
    with pytest.raises(InvalidParameterError, match=r"e: expected time-major innovations of shape \(T, B\)"):
        shared_model_products(ar, ma, np.zeros(50), burn=5, max_lag=2, hold_back=2)
    with pytest.raises(InvalidParameterError, match=r"1 <= max_lag <= hold_back < window length, got burn=5, "
                                                    r"max_lag=3, hold_back=2 for 50 samples"):
        shared_model_products(ar, ma, e, burn=5, max_lag=3, hold_back=2)
    bad = np.random.default_rng(0).standard_normal((50, 3))
    bad[10, 1] = np.nan
    with pytest.raises(NonFiniteDataError, match=r"e: replicate series overflowed or hold NaN"):
        shared_model_products(ar, ma, bad, burn=5, max_lag=2, hold_back=2)
    prod = shared_model_products(ar, ma, np.random.default_rng(1).standard_normal((50, 3)), burn=5, max_lag=2,
                                 hold_back=4)
    with pytest.raises(InvalidParameterError, match=r"these products serve 1 <= p <= 2 and p <= hold_back <= 4, "
                                                    r"got p=3, hold_back=3"):
        prod.gram(3, 3)
    short = shared_model_products(ar, ma, np.random.default_rng(1).standard_normal((10, 3)), burn=5, max_lag=2,
                                  hold_back=3)
    with pytest.raises(InsufficientDataError, match=r"5 samples leave 2 observation\(s\) after hold_back=3"):
        short.gram(2, 3)
