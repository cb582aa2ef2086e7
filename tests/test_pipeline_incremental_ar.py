"""Incremental AR equals the batch LS fit (cpa_stream.models.ar.fit_ar) on every prefix and every window."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import lfilter
from statsmodels.tsa.ar_model import ar_select_order

from cpa_stream.models.ar import fit_ar
from cpa_stream.errors import ConstantDataError, InsufficientDataError, InvalidParameterError, NonFiniteDataError
from cpa_stream.models.incremental_ar import IncrementalAR


def _series(n, seed=0, offset=0.0):
    rng = np.random.default_rng(seed)
    return offset + lfilter([1.0, -0.4], [1.0, -1.2, 0.5], rng.standard_normal(n))


def _assert_same(inc, batch, tol=1e-9):
    np.testing.assert_allclose(inc.ar, batch.ar[0], rtol=0, atol=tol)
    assert inc.sigma2 == pytest.approx(batch.sigma2[0], rel=tol)
    assert inc.mean == pytest.approx(batch.mean[0], rel=0, abs=tol * max(1.0, abs(batch.mean[0])))
    assert inc.nobs == batch.nobs


@pytest.mark.slow
def test_every_prefix_equals_batch():
    y = _series(140, seed=1)
    est = IncrementalAR(max_order=4)
    for n, x in enumerate(y, start=1):
        est.update(x)
        if n >= 4 + 4 + 2:
            for p in (1, 2, 4):
                _assert_same(est.get(p, hold_back=4), fit_ar(y[:n], p, hold_back=4))
                _assert_same(est.get(p), fit_ar(y[:n], p))


@pytest.mark.parametrize("block, length", [pytest.param(1, 900, id="scalar", marks=pytest.mark.slow),
                                           pytest.param(7, 3000, id="block7", marks=pytest.mark.slow),
                                           pytest.param(250, 3000, id="block250")])
def test_every_window_equals_batch(block, length):
    y = _series(length, seed=2, offset=500.0)     # an offset: the shift keeps the sums well conditioned
    n_win = 400
    est = IncrementalAR(max_order=6, window=n_win)
    checked = 0
    for i in range(0, y.size, block):
        est.update(y[i : i + block])
        hi = min(i + block, y.size)
        w = y[max(0, hi - n_win) : hi]
        assert est.n == w.size and np.array_equal(est.values(), w)
        if w.size == n_win:
            _assert_same(est.get(3, hold_back=6), fit_ar(w, 3, hold_back=6))
            _assert_same(est.get(3), fit_ar(w, 3))
            _assert_same(est.get(), fit_ar(w, 6))
            checked += 1
    assert checked >= (y.size - n_win) // block


def test_explicit_revert_slides_like_window():
    y = _series(600, seed=3)
    est = IncrementalAR(max_order=3)
    est.update(y[:300])
    for i in range(300, 600, 50):
        est.update(y[i : i + 50])
        est.revert(y[i - 300 : i - 250])
        _assert_same(est.get(2, hold_back=3), fit_ar(y[i - 250 : i + 50], 2, hold_back=3))
        _assert_same(est.get(2), fit_ar(y[i - 250 : i + 50], 2))


def test_aic_selects_same_order_as_statsmodels():
    y = _series(1000, seed=4)
    est = IncrementalAR(max_order=10, window=1000)
    est.update(y)
    ref = ar_select_order(y - y.mean(), maxlag=10, ic="aic", trend="n")
    sel = est.get("aic")
    assert sel.order == max(ref.ar_lags) and sel.hold_back == sel.order
    _assert_same(sel, fit_ar(y, sel.order))
    assert est.get("aic", hold_back=10).hold_back == 10


@pytest.mark.slow
def test_long_stream_does_not_drift():
    # 10^6 samples in hops of 250 with an offset; after periodic recompute the fit still equals batch
    rng = np.random.default_rng(5)
    y = 1e3 + lfilter([1.0], [1.0, -0.8], rng.standard_normal(1_000_000))
    est = IncrementalAR(max_order=5, window=1000)
    for i in range(0, y.size, 250):
        est.update(y[i : i + 250])
    _assert_same(est.get(5), fit_ar(y[-1000:], 5), tol=1e-9)
    # without recomputation the sums are still close (documents the size of the drift it prevents)
    raw = IncrementalAR(max_order=5, window=1000, recompute_every=10**9)
    for i in range(0, 200_000, 250):
        raw.update(y[i : i + 250])
    np.testing.assert_allclose(raw.get(5).ar, fit_ar(y[199_000:200_000], 5).ar[0], atol=1e-6)


def test_missing_values_block_fit_until_they_leave():
    y = _series(300, seed=6)
    est = IncrementalAR(max_order=2, window=100)
    est.update(y[:150])
    est.update(np.nan)
    with pytest.raises(NonFiniteDataError, match=r"window: 1 missing/non-finite sample\(s\); no fit until they leave"):
        est.get(2)
    est.update(y[151:251])                       # the NaN has slid out
    assert est.n_missing == 0
    _assert_same(est.get(2), fit_ar(y[151:251], 2))


def test_nan_before_any_finite_value():
    est = IncrementalAR(max_order=1, window=20)
    est.update([np.nan, np.inf])
    y = _series(40, seed=7)
    est.update(y)
    _assert_same(est.get(1), fit_ar(y[-20:], 1))


def test_reset_forgets():
    est = IncrementalAR(max_order=2)
    est.update(_series(50))
    est.reset()
    assert est.n == 0 and est.n_missing == 0 and not est.lag_sums.any()


@pytest.mark.parametrize(
    "make, call, exc, match",
    [
        (lambda: None, lambda e: IncrementalAR(0), InvalidParameterError, r"max_order must be an integer >= 1, got 0"),
        (lambda: None, lambda e: IncrementalAR(5, window=11), InvalidParameterError,
         r"window must be >= 2\*max_order \+ 2 = 12, got 11"),
        (lambda: IncrementalAR(2), lambda e: e.update(np.zeros((2, 2))), InvalidParameterError,
         r"x: expected a scalar or 1-D block, got shape \(2, 2\)"),
        (lambda: IncrementalAR(2), lambda e: e.revert([1.0]), InvalidParameterError,
         r"revert: 1 value\(s\) asked, but the window holds 0"),
        (lambda: _filled(), lambda e: e.revert([123.0]), InvalidParameterError,
         r"revert: x must equal the oldest values of the window \(in order\)"),
        (lambda: _filled(), lambda e: e.get(3), InvalidParameterError, r"order must be 'aic' or an integer in 1..2, got 3"),
        (lambda: _filled(), lambda e: e.get(2, hold_back=1), InvalidParameterError, r"hold_back must be in 2..2, got 1"),
        (lambda: _filled(), lambda e: e.get("aic", hold_back=1), InvalidParameterError,
         r"hold_back: order='aic' compares orders on hold_back = max_order \(2\), got 1"),
        (lambda: _filled(), lambda e: e.get("bic"), InvalidParameterError, r"order must be 'aic' or an integer in 1..2, got 'bic'"),
        (lambda: _filled(5), lambda e: e.get(2), InsufficientDataError,
         r"window: 5 samples, but at least 6 are needed \(hold_back 2 \+ order 2 \+ 2\)"),
        (lambda: _const(), lambda e: e.get(1), ConstantDataError, r"window: constant \(zero variance\)"),
        (lambda: _alternating(), lambda e: e.get(2), ConstantDataError,
         r"window: singular lag matrix \(constant or degenerate data\)"),
    ],
)
def test_errors(make, call, exc, match):
    with pytest.raises(exc, match=match):
        call(make())


def _filled(n=50):
    e = IncrementalAR(2)
    e.update(_series(n))
    return e


def _const():
    e = IncrementalAR(1)
    e.update(np.full(30, 3.0))
    return e


def _alternating():
    e = IncrementalAR(2)
    e.update(np.tile([1.0, -1.0], 20))
    return e


def test_aic_from_one_factor_selects_what_comparing_every_solved_order_selects():
    """``get("aic")`` ranks the orders by one Cholesky factor; the fit is the chosen order's own solve, so the
    result is what the one-solve-per-order comparison gave whenever both choose the same order (always here)."""
    rng = np.random.default_rng(5)
    for case in range(60):
        pole = [0.0, 0.5, 0.95, -0.7][case % 4]
        y = lfilter([1.0, 0.4 * (case % 3)], [1.0, -pole], rng.standard_normal(400)) + 1e3 * (case % 5 == 0)
        est = IncrementalAR(max_order=12, window=300)
        est.update(y)
        mom, m = est._moments_checked(12, 12)
        old = min((est._solve(mom, m, p, 12) for p in range(1, 13)), key=lambda f: f.aic)
        new = est.get("aic", hold_back=12)
        assert new.order == old.order and new.ar.tobytes() == old.ar.tobytes() and new.aic == old.aic
