"""Aggregation of Monte Carlo windows: coverage, its MC error, widths, estimates, on hand-made inputs."""
from __future__ import annotations

import math

import numpy as np
import pytest

from cpa_stream.errors import InsufficientDataError, InvalidParameterError
from cpa_stream.validation import WindowRecord, method_coverage, sampling_distribution


def test_coverage_counts_closed_intervals_and_mc_error():
    lo = np.array([0.0, 1.0, 1.5, 2.0, 0.0])
    hi = np.array([1.0, 2.0, 1.5, 3.0, 5.0])
    c = method_coverage(lo, hi, 1.5)  # covered: [1,2], [1.5,1.5] (closed), [0,5]; missed: [0,1], [2,3]
    assert c.coverage == pytest.approx(3 / 5)
    assert c.coverage_se == pytest.approx(math.sqrt(0.6 * 0.4 / 5))
    assert c.mean_width == pytest.approx(np.mean(hi - lo))
    assert (c.n, c.n_failed) == (5, 0)


def test_failed_windows_are_counted_not_covered_or_dropped_silently():
    c = method_coverage([0.0, np.nan, 0.0], [2.0, np.nan, 0.5], 1.0, bias=[0.1, 9.0, 0.3], se=[1.0, 9.0, 3.0])
    assert (c.n, c.n_failed, c.coverage) == (2, 1, 0.5)
    assert c.mean_bias_estimate == pytest.approx(0.2)  # the failed window's estimates are left out too
    assert c.mean_se_estimate == pytest.approx(2.0)
    assert c.to_dict()["n_failed"] == 1


def test_all_failed_gives_none_in_json():
    d = method_coverage([np.nan, np.nan], [np.nan, np.nan], 1.0).to_dict()
    assert d["coverage"] is None and d["mean_width"] is None and d["n_failed"] == 2


def test_per_window_targets_and_pseudo_target():
    lo, hi = np.array([1.0, 1.0, 1.2]), np.array([1.4, 1.6, 1.3])
    c = method_coverage(lo, hi, 1.5, pseudo_target=np.array([1.3, 1.3, 1.25]))
    assert c.coverage == pytest.approx(1 / 3) and c.coverage_pseudo_true == pytest.approx(1.0)
    c2 = method_coverage(lo, hi, np.array([1.2, 1.7, 1.25]))
    assert c2.coverage == pytest.approx(2 / 3)


def test_no_estimates_give_none():
    c = method_coverage([0.0], [1.0], 0.5)
    assert c.mean_bias_estimate is None and c.mean_se_estimate is None and c.coverage_pseudo_true is None


def test_sampling_distribution_matches_numpy_and_counts_invalid():
    rng = np.random.default_rng(0)
    x = rng.normal(1.5, 0.2, 401)
    d = sampling_distribution(np.r_[x, np.inf, np.nan], true_value=1.5)
    assert (d.n, d.n_invalid) == (401, 2)
    assert d.mean == pytest.approx(x.mean()) and d.var == pytest.approx(x.var(ddof=1))
    assert d.quantiles["0.5"] == pytest.approx(np.median(x))
    assert d.quantiles["0.025"] == pytest.approx(np.quantile(x, 0.025))
    assert d.bias == pytest.approx(x.mean() - 1.5)
    assert d.to_dict()["se"] == pytest.approx(x.std(ddof=1))


def test_errors_are_pinned():
    with pytest.raises(InvalidParameterError, match=r"lo, hi: expected equal shapes, got \(2,\) and \(3,\)"):
        method_coverage([0, 1], [1, 2, 3], 0.5)
    with pytest.raises(InvalidParameterError, match="expected lo <= hi in every window"):
        method_coverage([2.0], [1.0], 1.5)
    with pytest.raises(InvalidParameterError, match=r"bias/se: expected one value per window \(2\), got shape \(3,\)"):
        method_coverage([0, 0], [1, 1], 0.5, bias=[0, 0, 0])
    with pytest.raises(InsufficientDataError, match="estimates: need at least 2 finite estimates, got 1 of 2"):
        sampling_distribution([1.0, np.nan])


def test_window_record_round_trips_through_json_with_nan():
    rec = WindowRecord(
        index=3, order=7, estimate={"xi": 1.4, "settling_time": math.nan}, bias={"xi": 0.1, "settling_time": 0.0},
        se={"xi": 0.2, "settling_time": 1.0}, ci={"xi": {"normal": (1.0, 1.8), "delta": (math.nan, math.nan)},
                                                  "settling_time": {"normal": (4.0, 8.0)}},
        analytic_se={"delta": math.nan}, ci_by_b={99: {"normal": (1.1, 1.7)}}, n_invalid_replicates=2,
    )
    import json

    back = WindowRecord.from_dict(json.loads(json.dumps(rec.to_dict(), allow_nan=False)))
    assert back.index == 3 and back.order == 7 and back.ci_by_b[99]["normal"] == (1.1, 1.7)
    assert math.isnan(back.ci["xi"]["delta"][0]) and math.isnan(back.estimate["settling_time"])
    assert back.ci["settling_time"] == rec.ci["settling_time"] and back.n_invalid_replicates == 2
