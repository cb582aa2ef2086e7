"""Batched AR fitting and order selection against statsmodels (docs/methods.md#ar-estimators)."""
from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy.signal import lfilter
from statsmodels.regression.linear_model import burg, yule_walker
from statsmodels.tsa.ar_model import AutoReg, ar_select_order

from cpa_stream.models import ar
from cpa_stream.models.ar import (
    ARFit,
    fit_ar,
    lag_products,
    lagged_gram,
    prepare_series,
)
from cpa_stream.models.ar_select import information_criterion, select_ar_order
from cpa_stream.errors import (
    ConstantDataError,
    InsufficientDataError,
    InvalidParameterError,
    NonFiniteDataError,
)
from cpa_stream.assess.indices import harris_index

# (numerator, denominator) of stationary ARMA processes with distinct AIC orders
PROCESSES = {
    "ar1": ([1.0], [1.0, -0.7]),
    "ar2": ([1.0], [1.0, -0.6, 0.3]),
    "ar3_mix": ([1.0, 0.5], [1.0, -0.6, 0.3, -0.1]),
    "ar4": ([1.0], [1.0, -0.2, 0.1, 0.0, 0.5]),
    "resonant": ([1.0], [1.0, -1.6, 0.9]),
    "ma1": ([1.0, -0.6], [1.0]),
}


def simulate(name: str, n: int, rows: int = 1, seed: int = 0, offset: float = 3.0) -> np.ndarray:
    num, den = PROCESSES[name]
    e = np.random.default_rng(seed).standard_normal((rows, n + 200))
    return lfilter(num, den, e, axis=1)[:, 200:] + offset


@pytest.fixture
def batch():
    """Four different processes, stacked as one (4, 400) batch with non-zero means."""
    return np.vstack([simulate(k, 400, seed=i) for i, k in enumerate(["ar1", "ar2", "ar3_mix", "ma1"])])


def assert_close(actual, desired, tol=1e-10):
    scale = max(1.0, float(np.max(np.abs(desired))))
    np.testing.assert_allclose(actual, desired, rtol=0, atol=tol * scale)


# ---------------------------------------------------------------- fixed order


@pytest.mark.parametrize("order", [1, 5, 12])
@pytest.mark.parametrize("extra_hold_back", [None, 0, 9])
def test_ls_matches_autoreg_per_row(batch, order, extra_hold_back):
    hold_back = None if extra_hold_back is None else order + extra_hold_back
    fit = fit_ar(batch, order, hold_back=hold_back)
    for b, row in enumerate(batch):
        ref = AutoReg(row - row.mean(), lags=order, trend="n", hold_back=hold_back).fit()
        assert_close(fit.ar[b, 1:], -ref.params)
        assert_close(fit.sigma2[b], ref.sigma2)
        assert_close(fit.resid[b], ref.resid)
        assert fit.nobs == ref.nobs
    assert fit.mean == pytest.approx(batch.mean(axis=1))
    assert (fit.order == order).all() and fit.method == "ls" and fit.hold_back == (hold_back or order)


def test_ls_without_demeaning_matches_autoreg(batch):
    fit = fit_ar(batch - batch.mean(axis=1, keepdims=True) + 0.2, 3, demean=False)
    for b, row in enumerate(batch):
        ref = AutoReg(row - row.mean() + 0.2, lags=3, trend="n").fit()
        assert_close(fit.ar[b, 1:], -ref.params)
    assert (fit.mean == 0).all()


@pytest.mark.parametrize("order", [2, 8])
def test_yule_walker_matches_statsmodels_mle(batch, order):
    fit = fit_ar(batch, order, method="yule_walker")
    for b, row in enumerate(batch):
        ref = yule_walker(row, order=order, method="mle", demean=True, result_object=True)
        assert_close(fit.ar[b, 1:], -ref.rho)
        assert_close(fit.sigma2[b], ref.sigma**2)


@pytest.mark.parametrize("order", [1, 2, 8])
def test_burg_matches_statsmodels(batch, order):
    fit = fit_ar(batch, order, method="burg")
    for b, row in enumerate(batch):
        rho, sigma2 = burg(row, order=order, demean=True)
        assert_close(fit.ar[b, 1:], -rho)
        assert_close(fit.sigma2[b], sigma2)


@pytest.mark.parametrize("order", [1, 2, 4])
@pytest.mark.parametrize("method", ["ls", "yule_walker", "burg"])
def test_residuals_are_the_fitted_polynomial_applied_to_the_data(batch, method, order):
    fit = fit_ar(batch, order, method=method, hold_back=6)
    x = batch - batch.mean(axis=1, keepdims=True)
    for b in range(batch.shape[0]):
        assert_close(fit.resid[b], lfilter(fit.ar[b], [1.0], x[b])[6:])
    assert fit.resid.shape == (batch.shape[0], batch.shape[1] - 6) == (batch.shape[0], fit.nobs)


def test_batched_equals_row_by_row(batch):
    fit = fit_ar(batch, 6)
    for b, row in enumerate(batch):
        one = fit_ar(row, 6)
        assert one.ar.shape == (1, 7)
        assert_close(one.ar[0], fit.ar[b], tol=1e-12)


def test_fit_ar_recovers_known_coefficients():
    y = simulate("ar2", 20000, rows=2, seed=5)
    fit = fit_ar(y, 2)
    np.testing.assert_allclose(fit.ar, [[1.0, -0.6, 0.3]] * 2, atol=0.03)
    np.testing.assert_allclose(fit.sigma2, 1.0, atol=0.05)


# ------------------------------------------------------------ fast Gram matrix


@pytest.mark.parametrize(("p", "hold_back"), [(1, 1), (5, 5), (20, 20), (20, 33), (3, 50)])
def test_fast_gram_equals_direct_gram(p, hold_back):
    rng = np.random.default_rng(p + hold_back)
    x = rng.standard_normal((5, 300)) * np.array([[1], [10], [0.01], [1], [3]]) + 0.4
    n = x.shape[1]
    lags = np.stack([x[:, hold_back - i : n - i] for i in range(p + 1)], axis=2)
    direct = np.einsum("bti,btj->bij", lags, lags)
    fast = lagged_gram(x, p, hold_back)
    rel = np.abs(fast - direct).max(axis=(1, 2)) / np.abs(direct).max(axis=(1, 2))
    assert rel.max() < 1e-12
    assert (fast == np.swapaxes(fast, 1, 2)).all()


@pytest.mark.parametrize("p", [1, 2, 3, 30])
def test_lag_products_equal_numpy_correlate(p):
    x = np.random.default_rng(3).standard_normal((3, 257))
    full = np.stack([np.correlate(row, row, "full")[256:] for row in x])
    np.testing.assert_allclose(lag_products(x, p), full[:, : p + 1], rtol=1e-12, atol=1e-11)
    via_fft = lag_products(x, p, spectrum=ar._spectrum(x, p))  # the path small orders skip
    np.testing.assert_allclose(via_fft, full[:, : p + 1], rtol=1e-12, atol=1e-11)


def test_fft_length_prefers_powers_of_two():
    assert ar.fft_length(1020) == 1024 and ar.fft_length(1002) == 1024
    assert ar.fft_length(1100) == 1125  # 2048 would be 82% longer than the 5-smooth 1125
    assert ar.fft_length(1) >= 1


# ----------------------------------------------------------- order selection


@pytest.mark.parametrize("ic", ["aic", "bic"])
@pytest.mark.parametrize("method", ["ls", "yule_walker", "burg"])
def test_one_pass_ic_equals_brute_force_loop(batch, ic, method):
    pmax = 10
    sel = select_ar_order(batch, pmax, ic=ic, method=method)
    n = batch.shape[1]
    nobs = n - pmax if method == "ls" else n
    hold_back = pmax if method == "ls" else None
    penalty = 2.0 if ic == "aic" else np.log(nobs)
    brute = np.empty((batch.shape[0], pmax))
    for m in range(1, pmax + 1):
        sigma2 = fit_ar(batch, m, method=method, hold_back=hold_back).sigma2
        brute[:, m - 1] = nobs * (np.log(2 * np.pi * sigma2) + 1) + penalty * (m + 1)
    np.testing.assert_allclose(sel.ic_table, brute, rtol=1e-11)
    np.testing.assert_array_equal(sel.order, np.argmin(brute, axis=1) + 1)
    for b in range(batch.shape[0]):
        m = int(sel.order[b])
        single = fit_ar(batch[b], m, method=method, hold_back=hold_back)
        assert_close(sel.ar[b, : m + 1], single.ar[0])
        assert (sel.ar[b, m + 1 :] == 0).all()
        assert sel.sigma2[b] == pytest.approx(single.sigma2[0], rel=1e-11)


@pytest.mark.parametrize("ic", ["aic", "bic"])
def test_selection_agrees_with_statsmodels_ar_select_order(ic):
    pmax = 12
    series = [simulate(name, n, seed=s)[0] for s, (name, n) in enumerate(
        [("ar1", 300), ("ar2", 500), ("ar3_mix", 800), ("ar4", 600), ("resonant", 400), ("ma1", 1000),
         ("ar3_mix", 250), ("ar4", 2000)])]
    orders = set()
    for y in series:
        fit = select_ar_order(y, pmax, ic=ic)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ref = ar_select_order(y - y.mean(), maxlag=pmax, ic=ic, trend="n")
        table = getattr(ref, ic)
        ref_ic = np.array([table[tuple(range(1, m + 1))] for m in range(1, pmax + 1)])
        np.testing.assert_allclose(fit.ic_table[0], ref_ic, rtol=1e-11)
        assert ref.ar_lags is not None, "statsmodels chose order 0; pick a series with memory"
        assert fit.order[0] == len(ref.ar_lags)
        orders.add(int(fit.order[0]))
        # our coefficients are the common-hold-back fit, not statsmodels' refit with its own hold-back
        common = AutoReg(y - y.mean(), lags=int(fit.order[0]), trend="n", hold_back=pmax).fit()
        assert_close(fit.ar[0, 1 : fit.order[0] + 1], -common.params)
        assert_close(fit.resid[0], common.resid)
        assert_close(fit.sigma2[0], common.sigma2)
    assert len(orders) >= 3, f"the series should exercise several orders, got {orders}"


def test_residuals_can_be_skipped(batch):
    full, bare = select_ar_order(batch, 6), select_ar_order(batch, 6, residuals=False)
    assert bare.resid is None and bare.nobs == full.nobs
    np.testing.assert_array_equal(bare.ar, full.ar)
    assert fit_ar(batch, 3, residuals=False).resid is None


def test_selection_shapes_and_record(batch):
    fit = select_ar_order(batch, 7, difference=1)
    assert isinstance(fit, ARFit)
    assert fit.ar.shape == (4, 8) and fit.ic_table.shape == (4, 7)
    assert fit.resid.shape == (4, batch.shape[1] - 1 - 7) and fit.nobs == batch.shape[1] - 8
    assert fit.hold_back == 7 and fit.ic == "aic" and fit.difference == 1
    assert ((fit.order >= 1) & (fit.order <= 7)).all()


def test_select_finds_true_orders_in_a_large_batch():
    y = np.vstack([simulate("ar2", 3000, rows=20, seed=1), simulate("ar4", 3000, rows=20, seed=2)])
    fit = select_ar_order(y, 20, ic="bic")
    assert (fit.order[:20] == 2).mean() >= 0.9
    assert (fit.order[20:] == 4).mean() >= 0.9


# ------------------------------------------------------- differencing, stability


@pytest.mark.parametrize("d", [1, 2])
def test_differencing_equals_fitting_the_differenced_series(batch, d):
    walk = np.cumsum(batch, axis=1) if d == 1 else np.cumsum(np.cumsum(batch, axis=1), axis=1)
    fit = fit_ar(walk, 3, difference=d)
    ref = fit_ar(np.diff(walk, n=d, axis=1), 3)
    assert_close(fit.ar, ref.ar, tol=1e-8)
    assert_close(fit.resid, ref.resid, tol=1e-8)
    assert fit.difference == d and fit.nobs == batch.shape[1] - d - 3
    sel = select_ar_order(walk, 6, difference=d)
    np.testing.assert_array_equal(sel.order, select_ar_order(np.diff(walk, n=d, axis=1), 6).order)


def test_differencing_recovers_arima_coefficient():
    increments = simulate("ar1", 20000, offset=0.1, seed=7)
    fit = fit_ar(np.cumsum(increments, axis=1), 1, difference=1)
    assert fit.ar[0, 1] == pytest.approx(-0.7, abs=0.02)
    assert fit.mean[0] == pytest.approx(0.1, abs=0.1)


def test_stable_property():
    rng = np.random.default_rng(11)
    explosive = lfilter([1.0], [1.0, -1.02], rng.standard_normal(400))
    fit = fit_ar(np.vstack([simulate("ar2", 400)[0], explosive]), 1, demean=False)
    np.testing.assert_array_equal(fit.stable, [True, False])


def test_worked_example_ar_route_converges_to_its_pseudo_true_index():
    # tests/data/validation_reference.json: the AR(10) projection of the closed loop has ξ ≈ 1.299, not 1.516
    ctrl_den = np.array([0.33, -0.1, 0.0, 0.0, -0.23])
    num = np.convolve([1, -0.4], ctrl_den)
    den = np.convolve([1, -0.67], ctrl_den) + np.r_[0, 0, 0, 0, 0.33 * 0.7, -0.33 * 0.47]
    a = np.random.default_rng(4).normal(0, 0.6, (8, 21000))
    y = lfilter(num / num[0], den / den[0], a, axis=1)[:, 1000:]
    fit = fit_ar(y, 10)
    xi = harris_index(fit.ar, delay_samples=4)
    assert xi.mean() == pytest.approx(1.299, abs=0.015)
    # a finite AR cannot reach the innovation variance 0.36 of a process with a unit-circle zero
    assert 0.37 < fit.sigma2.mean() < 0.42


# ------------------------------------------------------------------- errors


def test_insufficient_data_after_hold_back_explains_the_arithmetic():
    with pytest.raises(InsufficientDataError, match=r"12 samples leave 4 observation\(s\) after hold_back=8, "
                                                    r"but an AR\(5\) model needs at least 7 \(order \+ 2\)"):
        fit_ar(np.arange(12.0) ** 2, 5, hold_back=8)
    with pytest.raises(InsufficientDataError, match=r"after differencing 1 time\(s\) leave 2 observation"):
        select_ar_order(np.random.default_rng(0).standard_normal(15), 12, difference=1)


def test_order_must_be_below_window():
    with pytest.raises(InvalidParameterError, match=r"order \(10\) must be smaller than the window length, "
                                                    r"got a window of 10 samples"):
        fit_ar(np.random.default_rng(0).standard_normal(10), 10)


@pytest.mark.parametrize("bad", [0, -2, 2.5, True, "3"])
def test_order_must_be_positive_integer(bad):
    with pytest.raises(InvalidParameterError, match="order: expected an integer >= 1, got"):
        fit_ar(np.zeros(50) + np.arange(50), bad)


def test_max_order_and_difference_validated(batch):
    with pytest.raises(InvalidParameterError, match="max_order: expected an integer >= 1, got 0"):
        select_ar_order(batch, 0)
    with pytest.raises(InvalidParameterError, match="difference: expected an integer >= 0, got -1"):
        fit_ar(batch, 2, difference=-1)


def test_hold_back_below_order_rejected(batch):
    with pytest.raises(InvalidParameterError, match=r"hold_back must be >= order \(4\), got 2"):
        fit_ar(batch, 4, hold_back=2)


def test_unknown_method_and_ic_list_valid_names(batch):
    with pytest.raises(InvalidParameterError, match=r"method: expected one of \['ls', 'yule_walker', 'burg'\], got 'ols'"):
        fit_ar(batch, 2, method="ols")
    with pytest.raises(InvalidParameterError, match=r"method: expected one of \['ls', 'yule_walker', 'burg'\], got 'mle'"):
        select_ar_order(batch, 3, method="mle")
    with pytest.raises(InvalidParameterError, match=r"ic: expected one of \['aic', 'bic'\], got 'hqic'"):
        select_ar_order(batch, 3, ic="hqic")


def test_non_finite_values_counted(batch):
    bad = batch.copy()
    bad[1, 7] = np.nan
    bad[3, 0] = np.inf
    with pytest.raises(NonFiniteDataError, match=r"y: 2 non-finite value\(s\) \(NaN/inf\)"):
        select_ar_order(bad, 4)


def test_constant_series_rejected(batch):
    flat = batch.copy()
    flat[2] = 5.0
    with pytest.raises(ConstantDataError, match="a series is constant \\(zero variance\\)"):
        fit_ar(flat, 2)
    ramp = np.vstack([batch[0], 2.0 + 0.5 * np.arange(batch.shape[1])])
    with pytest.raises(ConstantDataError, match=r"constant after differencing 1 time\(s\)"):
        fit_ar(ramp, 2, difference=1)


@pytest.mark.parametrize("order", [2, 4, 20])
def test_exactly_predictable_series_rejected(order):
    t = np.arange(300)
    exact = np.exp(0.01 * t) if order == 2 else np.sin(0.3 * t)  # exact AR(1) / AR(2) recursions
    noisy = np.random.default_rng(0).standard_normal((2, 300))
    singular = r"lagged Gram matrix of 1 series \(rows \[1\]\) is singular or nearly so"
    with pytest.raises(ConstantDataError, match=singular):
        fit_ar(np.vstack([noisy[0], exact, noisy[1]]), order, demean=False)


def test_integrated_series_asks_for_differencing():
    triple_walk = np.cumsum(np.cumsum(np.cumsum(np.random.default_rng(0).standard_normal(1000))))
    with pytest.raises(ConstantDataError, match=r"are integrated; use difference=d or a lower order"):
        select_ar_order(triple_walk, 8)
    assert 1 <= select_ar_order(triple_walk, 8, difference=3).order[0] <= 8


def test_bad_shape_rejected():
    with pytest.raises(InvalidParameterError, match=r"expected shape \(N,\) or \(B, N\) with B >= 1, got \(2, 3, 40\)"):
        fit_ar(np.zeros((2, 3, 40)), 2)
    with pytest.raises(InvalidParameterError, match=r"with B >= 1, got \(0, 40\)"):
        select_ar_order(np.zeros((0, 40)), 2)


# ------------------------------------------------------------ row blocks


@pytest.fixture
def small_blocks(monkeypatch):
    """Blocks of 16 rows, so that a 40-row batch spans three."""
    monkeypatch.setattr(ar, "ROW_BLOCK_BYTES", 1)  # the 16-row minimum applies


def test_row_blocks_cover_the_batch(monkeypatch):
    monkeypatch.setattr(ar, "ROW_BLOCK_BYTES", 2**21)
    blocks = ar.row_blocks(1000, 1024)
    assert blocks[0] == slice(0, 256) and blocks[-1] == slice(768, 1000) and len(blocks) == 4


@pytest.mark.parametrize("method", ["ls", "yule_walker", "burg"])
def test_blocked_fit_equals_one_block(small_blocks, method):
    y = simulate("ar3_mix", 300, rows=40, seed=9)
    assert len(ar.row_blocks(40, ar.fft_length(300 + 6))) == 3
    blocked_fit, blocked_sel = fit_ar(y, 6, method=method), select_ar_order(y, 6, method=method)
    ar.ROW_BLOCK_BYTES = 2**30
    one_fit, one_sel = fit_ar(y, 6, method=method), select_ar_order(y, 6, method=method)
    for a, b in [(blocked_fit, one_fit), (blocked_sel, one_sel)]:
        for name in ("ar", "sigma2", "resid", "mean"):
            assert_close(getattr(a, name), getattr(b, name), tol=1e-13)
        np.testing.assert_array_equal(a.order, b.order)
    np.testing.assert_allclose(blocked_sel.ic_table, one_sel.ic_table, rtol=1e-13)


def test_errors_name_rows_of_the_whole_batch(small_blocks):
    y = simulate("ar2", 300, rows=40, seed=3)
    y[35] = np.sin(0.3 * np.arange(300))
    with pytest.raises(ConstantDataError, match=r"lagged Gram matrix of 1 series \(rows \[35\]\)"):
        fit_ar(y, 5, demean=False)
    y[35] = 0.0
    y[2, 5] = y[20, 5] = y[39, 9] = np.nan
    with pytest.raises(NonFiniteDataError, match=r"y: 3 non-finite value\(s\)"):
        select_ar_order(y, 5)


def test_prepare_series_pads_for_the_fft(batch):
    x, mean, padded = prepare_series(batch, 5, 5, demean=True, difference=0)
    assert padded.shape[1] >= batch.shape[1] + 5 and (padded[:, batch.shape[1]:] == 0).all()
    assert np.shares_memory(x, padded)
    assert_close(x, batch - mean[:, None], tol=1e-14)
