"""ADF + KPSS decision rule per window."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.signal import lfilter

from cpa_stream.errors import InvalidParameterError
from cpa_stream.assess.stationarity import check_stationarity


def test_white_noise_is_stationary_and_random_walk_is_unit_root():
    rng = np.random.default_rng(0)
    s = check_stationarity(rng.standard_normal(1000))
    assert (s.verdict, s.stationary, s.difference) == ("stationary", True, False)
    assert s.adf_pvalue < 0.05 and s.kpss_pvalue > 0.05 and 0 <= s.adf_lags <= math.ceil(12 * (1000 / 100) ** 0.25)
    r = check_stationarity(np.cumsum(rng.standard_normal(1000)))
    assert (r.verdict, r.stationary, r.difference) == ("unit_root", False, True)


@pytest.mark.parametrize("kind", ["level_shift", "mild_trend"])
def test_level_shift_or_mild_trend_is_conflict_not_differenced(kind):
    rng = np.random.default_rng(1)
    y = lfilter([1], [1, -0.3], rng.standard_normal(1000))
    y += np.r_[np.zeros(500), np.ones(500)] if kind == "level_shift" else 0.001 * np.arange(1000)
    s = check_stationarity(y)
    assert s.verdict == "conflict" and not s.stationary and not s.difference


def test_strong_trend_reads_as_unit_root():
    # ADF with a constant only cannot tell a steep trend from a unit root (documented)
    rng = np.random.default_rng(1)
    y = 0.005 * np.arange(1000) + lfilter([1], [1, -0.3], rng.standard_normal(1000))
    assert check_stationarity(y).verdict == "unit_root"


def test_short_near_unit_root_is_inconclusive():
    rng = np.random.default_rng(4)
    hits = {check_stationarity(lfilter([1], [1, -0.95], rng.standard_normal(60))).verdict for _ in range(30)}
    assert "inconclusive" in hits                         # low power at N = 60: neither test rejects


def test_fraction_flagged_on_stationary_ar_is_near_nominal():
    rng = np.random.default_rng(2)
    verdicts = [check_stationarity(lfilter([1], [1, -0.5], rng.standard_normal(500))).stationary for _ in range(60)]
    assert np.mean(verdicts) > 0.8


@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(y=np.zeros(100), alpha=0.2), r"alpha: expected a level in \[0.01, 0.1\] \(the KPSS table\), got 0.2"),
        (dict(y=np.zeros(10)), r"y: expected >= 20 finite samples in 1-D, got shape \(10,\)"),
        (dict(y=np.r_[np.zeros(30), np.nan]), r"got shape \(31,\) with non-finite values"),
    ],
)
def test_errors(kw, match):
    y = kw.pop("y")
    with pytest.raises(InvalidParameterError, match=match):
        check_stationarity(y, **kw)


@pytest.mark.parametrize("y, match", [
    (np.full(500, 7.0), r"constant signal \(dead tag\?\): all 500 samples equal 7"),
    (np.repeat(np.random.default_rng(0).standard_normal(10), 50), r"constant signal \(dead tag\?\): frozen, 98.2%"),
], ids=["constant", "frozen"])
def test_a_dead_tag_is_named_before_statsmodels_sees_it(y, match):
    from cpa_stream.errors import ConstantDataError

    with pytest.raises(ConstantDataError, match=match):
        check_stationarity(y)


def test_ar1_phi_08_at_n2000_is_not_flagged():
    # issue 15: the old rule (fixed ADF lag, Bartlett KPSS) flagged 3 of 5 such windows
    rng = np.random.default_rng(7)
    flags = [check_stationarity(lfilter([1], [1, -0.8], rng.standard_normal(2200))[200:]).stationary for _ in range(20)]
    assert sum(not f for f in flags) <= 2


def test_prewhitened_kpss_is_near_nominal_on_white_noise_and_rejects_a_step():
    from cpa_stream.assess.stationarity import prewhitened_kpss

    rng = np.random.default_rng(8)
    stat, p, order = prewhitened_kpss(rng.standard_normal(1000))
    assert p > 0.05 and 0 <= order <= 20
    steps = [lfilter([1], [1, -0.5], rng.standard_normal(1000)) + 2.0 * (np.arange(1000) >= 500) for _ in range(20)]
    assert np.mean([prewhitened_kpss(y)[1] <= 0.025 for y in steps]) >= 0.4   # 0.6 measured: prewhitening costs power
