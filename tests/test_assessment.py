"""assess_window and the window record (docs/formats.md#window-record) (to_dict / from_dict, JSON safety)."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.signal import lfilter

from cpa_stream.assess.assessment import AssessmentConfig, assess_window
from cpa_stream.errors import InvalidParameterError, PayloadError
from cpa_stream.assess.results import IndexEstimate, WindowAssessment

WINDOW_KEYS = {"start_s", "end_s", "n", "stationary", "order", "harris", "settling_time"}
HARRIS_KEYS = {"xi", "eta", "bias", "se", "ci"}
CI_KEYS = {"normal", "bc_normal", "percentile", "bc_percentile", "bootstrap_t"}


@pytest.fixture(scope="module")
def window():
    e = np.random.default_rng(21).standard_normal(900)
    return lfilter([1.0], [1.0, -0.85, 0.2], e)[300:]  # N = 600, ξ(b=3) ≈ 1.9


@pytest.fixture(scope="module")
def assessed(window):
    cfg = AssessmentConfig(reps=99, order=2, methods=tuple(CI_KEYS), nested_reps=10)
    return assess_window(window, delay_samples=3, config=cfg, seed=2, start_s=100.0, ts_s=0.5)


def test_window_fields(assessed):
    assert assessed.n == 600 and assessed.start_s == 100.0 and assessed.end_s == 100.0 + 600 * 0.5
    assert assessed.order == 2 and assessed.model == "ar(2)" and assessed.stationary
    assert set(assessed.harris) == {"xi", "eta"}
    xi, eta = assessed.harris["xi"], assessed.harris["eta"]
    assert eta.value == pytest.approx(1 / xi.value)
    assert xi.value > 1.0 and set(xi.ci) == CI_KEYS
    assert all(lo >= 1.0 and lo <= hi for lo, hi in xi.ci.values())
    assert all(hi <= 1.0 and lo <= hi for lo, hi in eta.ci.values())
    assert assessed.diagnostics["reps"] == 99 and assessed.diagnostics["nested_reps"] == 10


def test_intervals_cover_the_point_estimate(assessed):
    xi = assessed.harris["xi"]
    for name in ("normal", "percentile", "bc_percentile", "bootstrap_t"):
        lo, hi = xi.ci[name]
        assert lo <= xi.value <= hi, name


def test_to_dict_is_the_design_shape_and_json_safe(assessed):
    d = assessed.to_dict()
    assert WINDOW_KEYS <= set(d)
    assert HARRIS_KEYS <= set(d["harris"])
    assert set(d["harris"]["ci"]) == CI_KEYS
    assert all(isinstance(v, list) and len(v) == 2 for v in d["harris"]["ci"].values())
    assert {"bias", "se", "ci"} <= set(d["settling_time"])
    assert d["harris"]["xi"] == assessed.harris["xi"].value
    assert d["harris"]["se"] == assessed.harris["xi"].se
    text = json.dumps(d, allow_nan=False)  # raises on NaN / inf
    assert WindowAssessment.from_dict(json.loads(text)) == assessed


def test_nan_is_written_as_null_and_read_back():
    nan = float("nan")
    est = IndexEstimate(nan, nan, nan, False, nan, {"normal": (nan, math.inf)}, 0.95)
    good = IndexEstimate(1.5, 0.01, 0.1, True, 1.49, {"normal": (1.3, 1.7)}, 0.95)
    w = WindowAssessment(0.0, 10.0, 10, False, 3, "ar(3)", {"xi": good, "eta": good}, est, ("flag",), {"burn_in": 200})
    d = w.to_dict()
    assert d["settling_time"]["value"] is None and d["settling_time"]["ci"]["normal"] == [None, None]
    back = WindowAssessment.from_dict(json.loads(json.dumps(d, allow_nan=False)))
    assert math.isnan(back.settling_time.value) and back.flags == ("flag",)
    assert back.harris["xi"] == good


def test_from_dict_accepts_the_minimal_design_shape():
    minimal = {
        "start_s": 0, "end_s": 5, "n": 5, "stationary": True, "order": 2,
        "harris": {"xi": 1.4, "eta": 1 / 1.4, "bias": 0.0, "se": 0.1, "ci": {"percentile": [1.2, 1.6]}},
        "settling_time": {"value": 6, "bias": 0.1, "se": 0.5, "ci": {"percentile": [5, 8]}},
    }
    w = WindowAssessment.from_dict(minimal)
    assert w.model == "ar(2)" and w.harris["xi"].ci["percentile"] == (1.2, 1.6)
    assert w.harris["eta"].value == pytest.approx(1 / 1.4)


def test_from_dict_errors():
    with pytest.raises(PayloadError, match=r"window: missing key\(s\) \['harris', 'settling_time'\]"):
        WindowAssessment.from_dict({"start_s": 0, "end_s": 1, "n": 1, "stationary": True, "order": 1})
    with pytest.raises(PayloadError, match=r"window.harris: expected a JSON object, got list"):
        WindowAssessment.from_dict({"start_s": 0, "end_s": 1, "n": 1, "stationary": True, "order": 1, "harris": [], "settling_time": {}})
    with pytest.raises(PayloadError, match=r"index estimate: ci\['normal'\] must be \[lo, hi\], got \[1.0\]"):
        IndexEstimate.from_dict({"value": 1, "bias": 0, "se": 0, "ci": {"normal": [1.0]}})


def test_seed_reproduces_the_whole_record(window):
    cfg = AssessmentConfig(reps=49, order=2)
    a = assess_window(window, delay_samples=3, config=cfg, seed=9).to_dict()
    b = assess_window(window, delay_samples=3, config=cfg, seed=9).to_dict()
    assert a == b


def test_differenced_window_is_not_stationary(window):
    cfg = AssessmentConfig(reps=39, order=2, difference=1)
    w = assess_window(np.cumsum(window), delay_samples=3, config=cfg, seed=0)
    assert not w.stationary and w.n == 600
    assert assess_window(window, delay_samples=3, config=AssessmentConfig(reps=39, order=2), seed=0, stationary=False).stationary is False


def test_settling_time_rejection_is_flagged_not_dropped():
    # a pole at 0.999 keeps |ψ_i| > 0.3 far beyond 300 samples: τ_s is rejected, ξ still reported
    y = lfilter([1.0], [1.0, -0.999], np.random.default_rng(1).standard_normal(4000))
    w = assess_window(y, delay_samples=1, config=AssessmentConfig(reps=39, order=1, burn_in=500), seed=0)
    assert math.isnan(w.settling_time.value)
    assert any("settling_time rejected" in f for f in w.flags)
    assert w.to_dict()["settling_time"]["value"] is None
    assert math.isfinite(w.harris["xi"].value)


def test_errors(window):
    with pytest.raises(InvalidParameterError, match="ts_s: expected a sample time > 0 seconds, got 0"):
        assess_window(window, delay_samples=3, config=AssessmentConfig(reps=39, order=2), ts_s=0)
    with pytest.raises(InvalidParameterError, match=r"delay_samples \(Harris horizon b: samples of dead time \+ 1\) must be an integer >= 1"):
        assess_window(window, delay_samples=0, config=AssessmentConfig(reps=39, order=2))
