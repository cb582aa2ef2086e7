"""The fused replicate path of the AR bootstrap against the reference path it replaced.

Fused: resampling indices drawn in bulk (cpa_stream.assess.resample_indices), gathered,
filtered and reduced to lag products in one kernel (index= of shared_model_products),
refitted by the compiled nested LS (cpa_stream.models.ar_kernels.nested_ls_products).
Reference: numpy's Generator.integers, a gathered (T, B) array, filter_shared and
the batched numpy fits on the series. Same seed: the same indices (bit for bit)
and the generator left in the same state; the same replicate orders and settling
times, and ξ to rounding.
"""
from __future__ import annotations

import numpy as np
import pytest

from cpa_stream.assess import bootstrap as bs
from cpa_stream.assess.assessment import AssessmentConfig
from cpa_stream.assess.indices import closed_loop_indices
from cpa_stream.assess.replicates import shared_model_products
from cpa_stream.assess.resample_indices import resample_indices
from cpa_stream.errors import ConstantDataError, InvalidParameterError
from cpa_stream.models import ar as ar_mod
from cpa_stream.models.ar_kernels import nested_coefficients, nested_ls, nested_ls_products, solve_nested
from cpa_stream.models.ar_select import select_ar_order

CASES = {
    "window-sized pool": (980, (1277, 30)),
    "odd count": (980, (37, 11)),
    "one draw": (980, (1,)),
    "rejections common": (3 * 2**29, (3, 4, 5)),   # 2**32 mod n = 2**30: a quarter of the words rejected
    "largest int32 range": (2**31 - 1, (999,)),
    "n = 1 draws nothing": (1, (4, 4)),
    "empty": (5, (0, 3)),
}


def _same_state(a, b) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same_state(a[k], b[k]) for k in a)
    return bool(np.array_equal(a, b))


@pytest.mark.parametrize("bitgen", [np.random.PCG64, np.random.PCG64DXSM, np.random.MT19937])
@pytest.mark.parametrize("buffered", [False, True], ids=["fresh", "half-word-buffered"])
@pytest.mark.parametrize("case", list(CASES))
def test_resample_indices_are_generator_integers(case, buffered, bitgen):
    n, shape = CASES[case]
    for seed in range(5):
        a, b = np.random.Generator(bitgen(seed)), np.random.Generator(bitgen(seed))
        if buffered:   # an odd number of 32-bit draws leaves half a 64-bit word in the state
            a.integers(0, 5, size=3, dtype=np.int32)
            b.integers(0, 5, size=3, dtype=np.int32)
        want = a.integers(0, n, size=shape, dtype=np.int32)
        got = resample_indices(b, n, shape)
        assert got.dtype == np.int32 and got.shape == want.shape
        np.testing.assert_array_equal(got, want)
        assert _same_state(b.bit_generator.state, a.bit_generator.state)
        np.testing.assert_array_equal(b.integers(0, 10**9, size=7), a.integers(0, 10**9, size=7))


@pytest.mark.parametrize("ma", [np.ones(1), np.array([1.0, 0.4, -0.3])], ids=["ar", "arma"])
@pytest.mark.parametrize("rows", [37, 300, 513], ids=lambda r: f"B={r}")
def test_gathered_products_equal_the_products_of_the_gathered_array(ma, rows):
    ar = np.array([1.0, -0.9, 0.2, 0.05, -0.1, 0.02])
    rng = np.random.default_rng(8)
    pool = rng.standard_normal(150) + 1.0
    index = rng.integers(0, pool.size, size=(90 + 400, rows), dtype=np.int32)
    got = shared_model_products(ar, ma, pool, index=index, burn=90, max_lag=8, hold_back=9)
    want = shared_model_products(ar, ma, pool[index], burn=90, max_lag=8, hold_back=9)
    for field in ("lags", "head", "tail", "mean"):
        np.testing.assert_array_equal(getattr(got, field), getattr(want, field))
    # and both equal the series path, replicate blocks and all
    y = bs.filter_shared(ar, ma, np.ascontiguousarray(pool[index].T))[:, 90:]
    x = y - y.mean(axis=1, keepdims=True)
    lags = np.stack([np.einsum("bt,bt->b", x[:, k:], x[:, : 400 - k]) for k in range(9)], axis=1)
    np.testing.assert_allclose(got.lags, lags, rtol=0, atol=1e-12 * np.abs(lags).max())
    np.testing.assert_allclose(got.head, x[:, :9], rtol=0, atol=1e-12 * np.abs(y).max())


def test_gathered_products_name_bad_indices():
    ar, pool = np.array([1.0, -0.5]), np.arange(4.0)
    with pytest.raises(InvalidParameterError, match=r"index: expected indices into the 4 innovations of e, got 4\.\.4"):
        shared_model_products(ar, np.ones(1), pool, index=np.full((20, 3), 4), burn=2, max_lag=1, hold_back=1)
    with pytest.raises(InvalidParameterError, match=r"e, index: expected a pool of shape \(M,\) and integer indices"):
        shared_model_products(ar, np.ones(1), pool, index=np.zeros((20, 3)), burn=2, max_lag=1, hold_back=1)


@pytest.mark.parametrize("p,h", [(1, 1), (6, 9), (20, 20)])
def test_compiled_nested_ls_equals_numpys(p, h):
    rng = np.random.default_rng(2)
    e = rng.standard_normal((100 + 600, 50))
    prod = shared_model_products(np.array([1.0, -1.2, 0.5]), np.array([1.0, 0.4]), e, burn=100, max_lag=p, hold_back=h)
    chol, rss = nested_ls_products(prod.lags, prod.head, prod.tail, p, h)
    want_chol, want_rss = nested_ls(prod.gram(p, h))
    np.testing.assert_allclose(rss, want_rss, rtol=1e-12)
    np.testing.assert_allclose(np.tril(chol), want_chol, rtol=0, atol=1e-12 * np.abs(want_chol).max())
    order = rng.integers(1, p + 1, size=50)
    np.testing.assert_allclose(solve_nested(chol, order), nested_coefficients(want_chol, order), rtol=0, atol=1e-12)


def test_compiled_nested_ls_names_singular_rows():
    t = np.arange(300 + 50)
    e = np.stack([np.sin(0.3 * t), np.random.default_rng(0).standard_normal(t.size)], axis=1)
    prod = shared_model_products(np.ones(1), np.ones(1), e, burn=50, max_lag=4, hold_back=4)
    with pytest.raises(ConstantDataError, match=r"lagged Gram matrix of 1 series \(rows \[0\]\) is singular"):
        nested_ls_products(prod.lags, prod.head, prod.tail, 4, 4)


def _reference_replicates(y, cfg, seed):
    """The replicate statistics as the path before the fused kernels made them (numpy draws, series refits)."""
    rng = np.random.default_rng(seed)
    point, fixed = bs._point_fit(y, cfg)
    burn = bs._burn_in(point.ar[0], point.ma[0], cfg)
    centred = point.resid[0] - point.resid[0].mean()
    e = centred[rng.integers(0, centred.size, size=(y.size + burn, cfg.reps), dtype=np.int32)]
    series = bs.filter_shared(point.ar[0], point.ma[0], np.ascontiguousarray(e.T))[:, burn:]
    fit = (ar_mod.fit_ar(series, fixed, residuals=False) if fixed is not None
           else select_ar_order(series, cfg.max_order, residuals=False))
    ind = closed_loop_indices(fit.ar, np.ones((cfg.reps, 1)), delay_samples=3, threshold=cfg.threshold)
    tau = np.asarray(ind.settling_time, float)
    tau[tau < 0] = np.nan
    return np.atleast_1d(fit.order), ind.xi, tau, rng


@pytest.mark.parametrize("order", ["aic", 6])
def test_fused_bootstrap_equals_the_reference_path(order):
    from scipy.signal import lfilter
    y = lfilter([1.0, 0.3], [1.0, -1.1, 0.35, -0.05], np.random.default_rng(4).standard_normal(900))
    cfg = AssessmentConfig(reps=400, order=order, max_order=12, methods=("percentile",))
    rng = np.random.default_rng(17)
    res = bs.residual_bootstrap(y, delay_samples=3, config=cfg, seed=rng)
    orders, xi, tau, ref_rng = _reference_replicates(y, cfg, 17)
    np.testing.assert_array_equal(res.replicate_orders, orders)
    if order == "aic":
        assert len(set(orders.tolist())) > 1   # the re-selection really varies
    np.testing.assert_allclose(res.replicates["xi"], xi, rtol=1e-10)
    np.testing.assert_array_equal(res.replicates["settling_time"], tau)
    assert rng.bit_generator.state == ref_rng.bit_generator.state   # the same draws were consumed
