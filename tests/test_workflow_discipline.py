"""Issue 17: continuous dead time, intervals with the closed loop's variation, attribution and write discipline.

Data come from the panel's own sample-by-sample simulator
(:mod:`cpa_stream.mismatch.workflow.panel`), not from the engine the workflow's
conventions were written against. Seeds 0 and 1 were fixed before looking at
results; the rates are what ``benchmarks/workflow_sweep.py`` measures.
"""
from __future__ import annotations

import numpy as np
import pytest

from cpa_stream.config.model_file import ElementSpec
from cpa_stream.mismatch.workflow import run_workflow
from cpa_stream.mismatch.workflow.data import prediction_error
from cpa_stream.mismatch.workflow.element_fit import element_response, fit_family
from cpa_stream.mismatch.workflow.nonlinear import valve_nonlinearity
from cpa_stream.mismatch.workflow.panel import backlash, panel_case
from cpa_stream.mismatch.workflow.run import _final_check
from cpa_stream.mismatch.workflow.theta import estimate_theta

pytestmark = pytest.mark.slow   # whole mismatch workflows on simulated closed loops (statistical)


@pytest.fixture(scope="module")
def runs():
    cache = {}

    def get(name, seed):
        if (name, seed) not in cache:
            case = panel_case(name, seed)
            cache[(name, seed)] = (case, run_workflow(case.model, case.data, seed=seed, n_boot=200))
        return cache[(name, seed)]

    return get


def test_a_sub_sample_dead_time_is_fitted_continuously_with_intervals_that_do_not_collapse():
    base = ElementSpec(gain=5.39, tau_s=(50.0,), dead_time_s=18.0)
    g0 = element_response(ElementSpec(gain=6.1, tau_s=(45.0,), dead_time_s=21.0), 1.0, 1.0, 21.0, 10.0, 40)
    rng = np.random.default_rng(0)
    g = g0 + 0.01 * rng.standard_normal(40)
    fit = fit_family(base, g, g[None] + 0.01 * rng.standard_normal((200, 40)), 10.0)
    truth = {"gain": 6.1 / 5.39, "time_constant": 0.9, "dead_time": 0.3}
    for name, value in truth.items():
        lo, hi = fit.interval(name)
        assert lo <= value <= hi and hi - lo > 1e-3, (name, lo, hi)
    assert fit.value["dead_time"] == pytest.approx(0.3, abs=0.05)
    assert fit.crit > 1.96   # simultaneous over the three parameters


def test_the_block_bootstrap_spread_matches_the_monte_carlo_spread_of_theta():
    # Monte Carlo over whole closed-loop records (new dither, new disturbance) of a large missing interaction
    # under a DMC that sees its dither: the case where the disturbance-only bootstrap was 2.5-3x too narrow
    gains, ses = [], []
    for seed in range(12):
        case = panel_case("shell-dmcd-g13", 100 + seed, n_samples=1500, n_test=10)
        d = case.data
        eps = prediction_error(case.model.tf_matrix(), d.y, d.u)
        th = estimate_theta(eps[:, 50:], d.u[:, 50:], d.ud[:, 50:], 40, n_boot=100, seed=seed)
        gains.append(th.gain[0, 2])
        ses.append(th.gain_se[0, 2])
    sd, se = np.std(gains, ddof=1), np.mean(ses)
    assert 0.6 < se / sd < 1.7, (se, sd)
    assert abs(np.mean(gains) - 5.88) < 3 * sd / np.sqrt(len(gains)) + 0.05


@pytest.mark.parametrize("seed", [0, 1])
def test_shell_g21_fractional_dead_time_is_named_on_its_own_pair_with_covering_intervals(runs, seed):
    case, res = runs("shell-dmcd-ex1", seed)
    named = {(f.i, f.j): {e.effect: e for e in f.effects} for f in res.findings if f.status == "mismatch"}
    assert set(named) == {(1, 0)}   # the dither-seeing DMC flags no other pair
    got = named[(1, 0)]
    assert set(got) == {"gain", "time_constant", "dead_time"}
    for t in case.truth:
        lo, hi = got[t.effect].ci
        assert lo <= t.value <= hi and got[t.effect].direction == t.direction
    # the reported estimates are the written model's, against the original
    el = res.corrected_model.elements[(1, 0)]
    assert el.gain / 5.39 == pytest.approx(got["gain"].estimate)
    assert (el.dead_time_s - 18.0) / 10.0 == pytest.approx(got["dead_time"].estimate)


def test_a_missing_interaction_is_reported_from_the_final_model_with_its_interval(runs):
    case, res = runs("shell-dmcd-g13", 1)
    (f,) = [f for f in res.findings if f.status == "mismatch"]
    (e,) = f.effects
    assert (f.i, f.j) == (0, 2) and e.effect == "missing_interaction"
    assert e.estimate == pytest.approx(res.corrected_model.elements[(0, 2)].gain)
    assert e.ci[0] <= 5.88 <= e.ci[1] and e.ci[1] - e.ci[0] < 1.0
    assert all(g.status in ("none", "mismatch") for g in res.findings)


@pytest.mark.parametrize("name", ["siso-backlash-0.5", "siso-stiction-0.4"])
def test_a_valve_nonlinearity_is_its_own_finding_and_is_not_corrected_linearly(runs, name):
    case, res = runs(name, 0)
    (f,) = res.findings
    assert f.status == "nonlinear" and f.effects == () and f.note.startswith("nonlinear: valve dead band/stiction likely")
    assert "Q = " in f.note and "adjusted p" in f.note
    assert res.corrected_model == case.model and res.nonlinear == (f.note,)
    assert res.to_json()["nonlinear"] == [f.note]


def test_the_nonlinearity_test_stays_quiet_on_linear_mismatch_and_a_dither_seeing_dmc():
    for name in ("siso-gain-1.25", "siso-tau-0.7", "siso-dmcd-gain-1.25", "shell-dmcd-ex1"):
        case = panel_case(name, 0, n_test=10)
        d = case.data
        eps = prediction_error(case.model.tf_matrix(), d.y, d.u)
        assert valve_nonlinearity(eps[:, 60:], d.ud[:, 60:], max_lag=20, level=0.99).flagged_inputs == (), name


def test_backlash_is_a_dead_band():
    b = backlash(0.4)
    out = [b(x) for x in (0.0, 0.1, 0.3, 0.1, -0.2, 0.0)]
    assert out == pytest.approx([0.0, 0.0, 0.1, 0.1, 0.0, 0.0])


@pytest.mark.parametrize("name", ["siso-none", "siso-disturbance", "shell-dmcd-none"])
def test_no_mismatch_no_finding_no_correction(runs, name):
    case, res = runs(name, 0)
    assert all(f.status == "none" for f in res.findings) and res.corrected_model == case.model
    assert res.stopped == "clean" and res.refused == () and res.nonlinear == ()


def test_a_correction_that_makes_held_out_error_worse_is_not_written_and_the_report_says_why():
    case = panel_case("siso-gain-1.25", 0, n_test=10)
    wrong = case.model.with_element(0, 0, ElementSpec(gain=2.0 * 0.7, tau_s=(8.0,), dead_time_s=2.0))
    fits = {(0, 0): object()}
    model, kept, dropped = _final_check(case.model, wrong, case.data, slice(2000, None), fits)
    assert model == case.model and kept == {} and set(dropped) == {(0, 0)}
    assert "correction not written: held-out variance of y" in dropped[(0, 0)][1]


def test_corrections_lower_the_test_record_error_and_remainders_need_a_validation_gain(runs):
    for name in ("siso-gain-1.25", "siso-tau-0.7", "siso-lag2"):
        case, res = runs(name, 0)
        t = case.test
        v0 = prediction_error(case.model.tf_matrix(), t.y, t.u).var(axis=1)
        v1 = prediction_error(res.corrected_model.tf_matrix(), t.y, t.u).var(axis=1)
        assert np.all(v1 < v0), (name, v0, v1)
        if name != "siso-lag2":   # a correct family leaves no significant remainder to add
            assert not any(e.effect == "unmodelled_dynamics" for f in res.findings for e in f.effects)
