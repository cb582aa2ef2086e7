"""Kilian's bias-corrected bootstrap-after-bootstrap."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import lfilter

from cpa_stream.assess.assessment import assess_window
from cpa_stream.assess.bias_corrected import bootstrap_replicates, kilian_bootstrap, stationarity_corrected
from cpa_stream.assess.bootstrap import AssessmentConfig, residual_bootstrap
from cpa_stream.errors import InvalidParameterError, UnstableModelError
from cpa_stream.models.lagpoly import is_stable


def test_stationarity_correction_shrinks_only_as_far_as_needed():
    ar = np.array([[1.0, -0.5], [1.0, -0.9], [1.0, -1.2]])
    bias = np.array([0.0, 0.2])
    out, delta = stationarity_corrected(ar, bias)
    assert delta[0] == 1.0 and out[0, 1] == pytest.approx(-0.7)
    assert 0.0 < delta[1] < 1.0 and bool(is_stable(out[1]))
    assert np.isnan(delta[2]) and np.array_equal(out[2], ar[2])       # unstable even at delta = 0: left as is


def test_kilian_removes_most_of_the_ar_bias_on_a_slow_loop():
    phi, n = 0.95, 200
    rng = np.random.default_rng(3)
    y = lfilter([1.0], [1.0, -phi], rng.standard_normal((12, n + 400)), axis=1)[:, 400:]
    cfg = AssessmentConfig(reps=199, order=1)
    plain = np.array([-residual_bootstrap(r, delay_samples=2, config=cfg, seed=1).ar[1] for r in y])
    corrected = np.array([-kilian_bootstrap(r, delay_samples=2, config=cfg, seed=1).ar[1] for r in y])
    assert abs(corrected.mean() - phi) < 0.6 * abs(plain.mean() - phi)


def test_kilian_replicates_are_corrected_and_centred_near_the_corrected_estimate():
    rng = np.random.default_rng(4)
    y = lfilter([1.0], [1.0, -0.9], rng.standard_normal(700))[200:]
    res = kilian_bootstrap(y, delay_samples=2, config=AssessmentConfig(reps=199, order=1), seed=2)
    xi = res.replicates["xi"][np.isfinite(res.replicates["xi"])]
    assert res.model == "ar(1)" and xi.size >= 190
    assert np.median(xi) == pytest.approx(res.estimate["xi"], rel=0.1)
    assert any("Kilian" in f for f in res.flags)


def test_the_route_is_chosen_by_the_config_and_recorded():
    y = lfilter([1.0], [1.0, -0.6], np.random.default_rng(5).standard_normal(400))
    cfg = AssessmentConfig(reps=99, order=1, bias_correction="kilian", methods=("percentile", "basic_log"))
    w = assess_window(y, delay_samples=2, config=cfg, seed=0)
    d = w.to_dict()
    assert d["diagnostics"]["bias_correction"] == "kilian" and d["harris"]["method"] == "basic_log"
    assert bootstrap_replicates(y, delay_samples=2, config=cfg, seed=0).estimate == \
        kilian_bootstrap(y, delay_samples=2, config=cfg, seed=0).estimate


def test_errors():
    with pytest.raises(InvalidParameterError, match="bias_correction: 'kilian' needs the AR route"):
        AssessmentConfig(bias_correction="kilian", model="arma")
    with pytest.raises(InvalidParameterError, match=r"bias_correction: expected one of \['none', 'kilian'\]"):
        AssessmentConfig(bias_correction="yes")
    with pytest.raises(UnstableModelError, match="root on or outside the unit circle"):
        kilian_bootstrap(np.cumsum(np.ones(300)) ** 2, delay_samples=1, config=AssessmentConfig(reps=39, order=1))
