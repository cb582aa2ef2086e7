"""ACF zero-crossing oscillation test (Thornhill et al. 2003), Hägglund's detector, period grouping."""
from __future__ import annotations

import numpy as np
import pytest

from cpa_stream.diagnostics.oscillation import (autocorrelation, detect_oscillation, detect_oscillations,
                                                group_by_period, hagglund_oscillation, zero_crossings)
from cpa_stream.errors import InsufficientDataError, InvalidParameterError


@pytest.mark.parametrize("period", [8.0, 23.5, 60.0, 137.0])
def test_pure_sinusoid_period_exact(period):
    t = np.arange(3000)
    res = detect_oscillation(np.sin(2 * np.pi * t / period + 0.3), ts_s=10.0)
    assert res.oscillating
    assert res.period_samples == pytest.approx(period, rel=5e-3)
    assert res.period_s == pytest.approx(10 * period, rel=5e-3)
    assert res.regularity > 10


def test_sinusoid_acf_is_cosine():
    t = np.arange(4000)
    acf = autocorrelation(np.sin(2 * np.pi * t / 40), 40)[0]
    # biased ACF of a sinusoid: (1 − k/N) cos(2πk/P)
    np.testing.assert_allclose(acf, (1 - np.arange(41) / 4000) * np.cos(2 * np.pi * np.arange(41) / 40), atol=2e-3)


def test_zero_crossings_interpolated():
    assert zero_crossings(np.array([2.0, 1.0, -1.0, -3.0, 1.0])).tolist() == [1.5, 3.75]


@pytest.mark.parametrize("seed", range(5))
def test_white_noise_and_ar1_do_not_oscillate(seed):
    from scipy.signal import lfilter
    e = np.random.default_rng(seed).standard_normal(2000)
    assert not detect_oscillation(e).oscillating
    assert not detect_oscillation(lfilter([1], [1, -0.9], e)).oscillating
    assert not detect_oscillation(np.cumsum(e)).oscillating


def test_noisy_square_wave_detected():
    rng = np.random.default_rng(2)
    t = np.arange(2000)
    x = np.sign(np.sin(2 * np.pi * t / 50)) + 0.7 * rng.standard_normal(2000)
    res = detect_oscillation(x)
    assert res.oscillating and res.period_samples == pytest.approx(50, rel=0.05)


def test_batch_equals_rows():
    rng = np.random.default_rng(3)
    t = np.arange(1000)
    y = np.vstack([np.sin(2 * np.pi * t / 30) + 0.5 * rng.standard_normal(1000), rng.standard_normal(1000)])
    batch = detect_oscillations(y)
    assert [r.to_dict() for r in batch] == [detect_oscillation(row).to_dict() for row in y]
    assert [r.oscillating for r in batch] == [True, False]


def test_band_isolates_one_of_two_oscillations():
    t = np.arange(4000)
    y = np.sin(2 * np.pi * t / 20) + np.sin(2 * np.pi * t / 200)
    slow = detect_oscillation(y, band=(0.0, 0.02))
    fast = detect_oscillation(y, band=(0.03, 0.08))
    assert slow.period_samples == pytest.approx(200, rel=0.02)
    assert fast.period_samples == pytest.approx(20, rel=0.02)


def test_constant_and_short_inputs():
    assert detect_oscillation(np.ones(200)).reason == "constant signal"
    with pytest.raises(InsufficientDataError, match="needs at least 64"):
        detect_oscillation(np.zeros(10))
    with pytest.raises(InvalidParameterError, match="NaN"):
        detect_oscillation(np.r_[np.zeros(100), np.nan])


def test_hagglund_counts_half_cycles():
    t = np.arange(2000)
    e = np.sin(2 * np.pi * t / 100)                       # 40 half-cycles, IAE ≈ 100/π each
    res = hagglund_oscillation(e, ts_s=1.0, ultimate_period_s=100.0, amplitude=0.5)
    assert res.iae_limit == pytest.approx(50 / np.pi)
    assert res.n_loads == 38                              # 40 half-cycles, the first and last never counted
    assert res.oscillating
    quiet = hagglund_oscillation(0.01 * e, ts_s=1.0, ultimate_period_s=100.0, amplitude=0.5)
    assert quiet.n_loads == 0 and not quiet.oscillating


def test_group_by_period():
    periods = {"A": 100.0, "B": 108.0, "C": 112.0, "D": 300.0, "E": 310.0, "F": None, "G": float("nan"), "H": 50.0}
    groups = group_by_period(periods, rel_tol=0.1)
    assert [g.names for g in groups] == [("A", "B"), ("D", "E")]
    assert groups[1].period_s == pytest.approx(305.0)
    assert [g.names for g in group_by_period(periods, min_size=1)] == [("H",), ("A", "B"), ("C",), ("D", "E")]
