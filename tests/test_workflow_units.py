"""Workflow pieces on exact inputs: naming from a known θ, attribution with the planner, composition, errors."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from cpa_stream.errors import InsufficientDataError, InvalidParameterError, NonFiniteDataError
from cpa_stream.config.model_file import ElementSpec
from cpa_stream.mismatch.workflow import WorkflowData, fit_element, run_workflow
from cpa_stream.mismatch.workflow.cases import draw_case, mimo_model, siso_model
from cpa_stream.mismatch.workflow.correct import combine_findings
from cpa_stream.mismatch.workflow.data import check_split
from cpa_stream.mismatch.workflow.find import _attribute
from cpa_stream.mismatch.workflow.results import Effect, Finding, PairEvidence
from cpa_stream.mismatch.workflow.theta import estimate_theta

N_COEF = 60


def _theta_for(model, plant, i, j, rng, noise=0.002, b=200):
    """θ = G − Ĝ as impulse responses plus small replicate noise (a stand-in for the bootstrap)."""
    g = plant.tf_matrix()[i, j].impulse_response(N_COEF)
    gm = model.tf_matrix()[i, j].impulse_response(N_COEF) if (i, j) in model.elements else np.zeros(N_COEF)
    theta = g - gm
    return theta, theta[None] + noise * rng.standard_normal((b, N_COEF))


@pytest.mark.parametrize("change, effect, value", [
    ({"gain": 2.6}, "gain", 1.3),
    ({"dead_time_s": 5.0}, "dead_time", 3),
    ({"dead_time_s": 1.0}, "dead_time", -1),
    ({"tau_s": (16.0,)}, "time_constant", 2.0),
    ({"tau_s": (4.0,)}, "time_constant", 0.5),
])
def test_one_effect_is_named_alone_with_its_value(change, effect, value):
    model = siso_model()
    plant = model.with_element(0, 0, replace(model.elements[(0, 0)], **change))
    theta, star = _theta_for(model, plant, 0, 0, np.random.default_rng(0))
    fit = fit_element(model, 0, 0, theta, star)
    assert [e.effect for e in fit.effects] == [effect]
    e = fit.effects[0]
    assert e.estimate == pytest.approx(value, rel=0.03) and e.ci[0] <= value <= e.ci[1] + 0.03
    assert e.direction == ("under" if value > (0 if effect == "dead_time" else 1) else "over")
    np.testing.assert_allclose(fit.spec.discrete(1.0).impulse_response(N_COEF),
                               plant.tf_matrix()[0, 0].impulse_response(N_COEF), atol=0.01)


def test_gain_dead_time_and_time_constant_together():
    model = siso_model()
    plant = model.with_element(0, 0, ElementSpec(gain=1.4, tau_s=(14.0,), dead_time_s=5.0))
    theta, star = _theta_for(model, plant, 0, 0, np.random.default_rng(1))
    fit = fit_element(model, 0, 0, theta, star)
    got = {e.effect: e for e in fit.effects}
    assert set(got) == {"dead_time", "gain", "time_constant"}
    assert got["dead_time"].estimate == pytest.approx(3, abs=0.02) and got["gain"].estimate == pytest.approx(0.7, rel=0.02)
    assert got["time_constant"].estimate == pytest.approx(1.75, rel=0.03)
    import re

    assert re.fullmatch(r"gain of y←u is 0\.7\d*× the model's \[0\.6\d+, 0\.7\d+\]", got["gain"].text)


def test_missing_interaction_recovers_a_first_order_element():
    model = mimo_model().with_element(0, 1, None)
    plant = mimo_model()
    theta, star = _theta_for(model, plant, 0, 1, np.random.default_rng(2))
    fit = fit_element(model, 0, 1, theta, star)
    (e,) = fit.effects
    assert e.effect == "missing_interaction" and e.direction == "missing"
    assert e.estimate == pytest.approx(0.8, rel=0.03)
    assert fit.spec.dead_time_s == pytest.approx(3.0, abs=0.01) and fit.spec.tau_s[0] == pytest.approx(10.0, rel=0.05)


def test_dynamics_outside_the_family_get_an_additive_term():
    model = siso_model()
    # inverse response: no FOPDT fits it
    plant = model.with_element(0, 0, ElementSpec(num=(-8.0, 2.0), den=(16.0, 10.0, 1.0), dead_time_s=2.0))
    theta, star = _theta_for(model, plant, 0, 0, np.random.default_rng(3))
    fit = fit_element(model, 0, 0, theta, star)
    assert "unmodelled_dynamics" in [e.effect for e in fit.effects]
    np.testing.assert_allclose(fit.spec.discrete(1.0).impulse_response(N_COEF),
                               plant.tf_matrix()[0, 0].impulse_response(N_COEF), atol=1e-9)
    never = fit_element(model, 0, 0, theta, star, remainder="never")
    assert "unmodelled_dynamics" not in [e.effect for e in never.effects]


def test_noise_only_theta_names_nothing_and_says_so():
    model = siso_model()
    rng = np.random.default_rng(4)
    star = 0.01 * rng.standard_normal((300, N_COEF))
    fit = fit_element(model, 0, 0, np.zeros(N_COEF), star)
    assert fit.effects == () and fit.ambiguous and "no single parameter is" in fit.note


def test_attribution_needs_each_pairs_own_theta_and_plans_hold_experiments_for_open_rows():
    # issue 17: a flagged pair is "mismatched" only when its own θ̂ is significant (the old rule let the
    # flags force an attribution); a flagged row with nothing confirmed stays open, with experiments
    cand = frozenset({(0, 0), (0, 1), (1, 0), (1, 1)})
    mism, amb, exps = _attribute(cand, frozenset({(0, 0)}), 2, 2, "input", ("u1", "u2"))
    assert mism == {(0, 0)} and amb == {(1, 0), (1, 1)}
    assert exps and all(e.startswith("hold every input but u") and "excite ud:" in e for e in exps)
    mism, amb, exps = _attribute(cand, frozenset(), 2, 2, "input", ("u1", "u2"))
    assert not mism and amb == cand and exps and all("hold" in e and "excite" in e for e in exps)
    mism, amb, exps = _attribute(frozenset({(1, 0)}), frozenset({(1, 0)}), 2, 2, "input", ("u1", "u2"))
    assert mism == {(1, 0)} and not amb and exps == ()
    # set-point dither: a flagged row with nothing confirmed stays open
    mism, amb, exps = _attribute(frozenset({(0, 0), (0, 1)}), frozenset(), 2, 2, "setpoint", ("u1", "u2"))
    assert not mism and amb == {(0, 0), (0, 1)} and len(exps) == 2
    # SISO: no "hold every input but u" advice (there is nothing else to hold)
    mism, amb, exps = _attribute(frozenset({(0, 0)}), frozenset(), 1, 1, "setpoint", ("u",))
    assert amb == {(0, 0)} and len(exps) == 1 and "hold" not in exps[0] and "input dither on u" in exps[0]


def _ev(i, j):
    return PairEvidence(i, j, "ud:u", 1.0, 0.5, 0.5, 10, (), 0.0, 0.0, 0.0, -1, False)


def test_rounds_compose_against_the_original_model():
    pm = siso_model()
    r1 = (Finding("y", "u", 0, 0, (Effect("gain", 1.2, (1.1, 1.3), "under", "ratio", ""),
                                   Effect("dead_time", 2.0, (2.0, 2.0), "under", "samples", "")), "mismatch", _ev(0, 0)),)
    r2 = (Finding("y", "u", 0, 0, (Effect("gain", 1.05, (1.0, 1.1), "under", "ratio", ""),), "mismatch", _ev(0, 0)),)
    (f,) = combine_findings(pm, [r1, r2])
    got = {e.effect: e for e in f.effects}
    assert got["gain"].estimate == pytest.approx(1.26) and got["gain"].ci == pytest.approx((1.2, 1.32))
    assert got["dead_time"].estimate == 2.0 and [e.effect for e in f.effects] == ["dead_time", "gain"]


def test_estimate_theta_recovers_a_known_mismatch_with_covering_bands():
    rng = np.random.default_rng(5)
    d = rng.standard_normal((1, 4000))
    u = d + 0.5 * rng.standard_normal((1, 4000))   # u correlated with noise that is not dither
    true = np.r_[0, 0, 0.3, 0.2, 0.1]
    from scipy import signal

    eps = signal.lfilter(true, [1], u) + signal.lfilter([1], [1, -0.8], 0.3 * rng.standard_normal(4000))
    fit = estimate_theta(eps, u, d, 8, n_boot=200, seed=6)
    assert fit.delay_samples[0, 0] == 2 and fit.mismatched[0, 0]
    assert fit.gain_lo[0, 0] < 0.6 < fit.gain_hi[0, 0]
    inside = (fit.theta_lo[0, 0] <= np.r_[true, 0, 0, 0]) & (np.r_[true, 0, 0, 0] <= fit.theta_hi[0, 0])
    assert inside.sum() >= 7


def test_data_errors_name_the_parameter():
    y, u = np.zeros((1, 500)), np.ones((1, 500))
    with pytest.raises(InvalidParameterError, match="ud, rd: the workflow needs an input dither"):
        WorkflowData.from_arrays(y, u, ts_s=1.0)
    with pytest.raises(InvalidParameterError, match=r"ud: expected shape \(1, 500\), got \(2, 500\)"):
        WorkflowData.from_arrays(y, u, ud=np.ones((2, 500)), ts_s=1.0)
    bad = np.random.default_rng(0).standard_normal((1, 500))
    bad[0, 7] = np.nan
    with pytest.raises(NonFiniteDataError, match="ud: 1 non-finite value"):
        WorkflowData.from_arrays(y, u, ud=bad, ts_s=1.0)
    with pytest.raises(InvalidParameterError, match="ts_s: expected a sample time > 0"):
        WorkflowData.from_arrays(y, u, ud=u + bad * 0, ts_s=0.0)
    with pytest.raises(InvalidParameterError, match=r"y, u: expected \(n_out, N\) and \(n_in, N\) with the same N"):
        WorkflowData.from_arrays(y, np.ones((1, 400)), ts_s=1.0)
    with pytest.raises(InvalidParameterError, match=r"holdout: expected a fraction in \[0, 0.9\), got 0.95"):
        check_split(1000, 50, 0.95, 100)
    with pytest.raises(InsufficientDataError, match="50 warm-up and 712 held out leave 238 for estimation, but 300 are needed"):
        check_split(1000, 50, 0.75, 300)


def test_run_workflow_checks_model_against_data():
    case = draw_case(7, kind="none", n_samples=600)
    other = mimo_model() if case.model.shape == (1, 1) else siso_model()
    with pytest.raises(InvalidParameterError, match="data: the model has"):
        run_workflow(other, case.data)
    with pytest.raises(InvalidParameterError, match="max_iter: expected an integer >= 1, got 0"):
        run_workflow(case.model, case.data, max_iter=0)
    from dataclasses import replace

    with pytest.raises(InvalidParameterError, match="data: sample time 2.0 s differs from the model's ts_s = 1.0 s"):
        run_workflow(case.model, replace(case.data, ts_s=2.0))


def test_a_later_gain_round_refines_a_missing_interaction_instead_of_adding_an_effect():
    pm = mimo_model().with_element(0, 1, None)
    r1 = (Finding("y1", "u2", 0, 1, (Effect("missing_interaction", 0.7, (0.6, 0.8), "missing", "gain", ""),), "mismatch", _ev(0, 1)),)
    r2 = (Finding("y1", "u2", 0, 1, (Effect("gain", 1.1, (1.0, 1.2), "under", "ratio", ""),
                                     Effect("dead_time", 1.0, (1.0, 1.0), "under", "samples", "")), "mismatch", _ev(0, 1)),)
    (f,) = combine_findings(pm, [r1, r2])
    (e,) = f.effects
    assert e.effect == "missing_interaction" and e.estimate == pytest.approx(0.77) and e.ci == pytest.approx((0.7, 0.84))
    assert e.text.startswith("y1←u2 is zero in the model, but the plant has gain 0.77 [0.7, 0.84]")
