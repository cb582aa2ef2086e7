"""Thesis mismatch examples on the closed-loop simulator (reference C and D): end-to-end, seeded."""
from __future__ import annotations

import numpy as np
import pytest

from cpa_stream.mismatch.planner import apply_result, initial_state, plan_experiments
from cpa_stream.mismatch.siso import dead_time_from_data, estimate_gain_mismatch
from cpa_stream.mismatch.xcorr import dither_xcorr

pytestmark = pytest.mark.slow   # system test: closed-loop simulations and identification experiments

sim = pytest.importorskip("cpa_stream.sim.scenarios")


def _flags(res, level=0.95):
    return dither_xcorr(res.eps, res.ud, 50, level=level)


def test_shell_example_1_flags_only_row_2_and_column_1():
    """Reference D example 1 (G21 → 6.1e^{-21s}/(45s+1)), N = 2000, input dither var 1."""
    sc = sim.get_scenario("shell-dmc", mismatch="shell-example-1")
    for seed in (1, 2, 3):
        x = _flags(sc.simulate(2000, seed=seed))
        assert x.rows == (1,) and x.columns == (0,), seed
        assert x.labels() == ["G21"]


def test_shell_example_2_candidates_and_the_planned_hold_experiments_resolve_them():
    """Example 2 (G31 gain 5.0): candidates {G21, G22, G31, G32}; the plan's hold runs identify {G21, G22, G31}.

    Hold experiments are confirmatory, so they are judged at family-wise level 1 %.
    One experiment cannot do it: 7 hypotheses survive the first run and any single
    experiment has at most 4 outcomes (see test_mismatch_planner.py).
    """
    sc = sim.get_scenario("shell-dmc", mismatch="shell-example-2")
    x = _flags(sc.simulate(2000, seed=11))
    assert x.labels() == ["G21", "G22", "G31", "G32"]
    state = initial_state(x.candidates, 3, 3)
    plan = plan_experiments(state)
    assert len(plan) == 2
    for k, exp in enumerate(plan):
        hold = [sc.loop.plant.input_names[j] for j in sorted(exp.held)]
        res = sc.simulate(2000, seed=20 + k, hold=hold)
        obs = _flags(res, level=0.99)
        state = apply_result(state, exp, {tuple(p) for p in np.argwhere(obs.flagged)})
    assert state.resolved
    assert sorted(state.mismatched) == [(1, 0), (1, 1), (2, 0)]  # G21, G22, G31


@pytest.fixture(scope="module")
def reference_c():
    return sim.get_scenario("higher-order-imc")


def test_reference_c_k_pi_and_plant_gain_noise_free(reference_c):
    """With the disturbance switched off the FIR algebra is exact: K_Π = −0.300, K_G = 1.3/1.3 = 1.0."""
    sc = sim.get_scenario("higher-order-imc", noise_variance=1e-12)
    res = sc.simulate(20000, seed=1)
    gm, _ = estimate_gain_mismatch(res.eps[0], res.rd[0], 1.3, 300, n_boot=50, seed=2)
    assert gm.k_pi == pytest.approx(-0.300, abs=0.01)
    assert gm.plant_gain == pytest.approx(1.0, abs=0.015)


def test_reference_c_k_pi_with_disturbance_interval_covers_truth(reference_c):
    """N = 20000 (Π needs ~300 lags to settle; s.e. of K_Π ≈ 0.09 at this noise)."""
    res = reference_c.simulate(20000, seed=3)
    gm, pi = estimate_gain_mismatch(res.eps[0], res.rd[0], 1.3, 300, n_boot=200, seed=2)
    assert pi.delay_samples[0, 0] == 5  # first non-zero coefficient of ψ_εr: model dead time 4 samples + 1 (ZOH)
    assert gm.k_pi_lo < -0.300 < gm.k_pi_hi and gm.k_pi_hi < 0
    assert gm.plant_gain_lo < 1.0 < gm.plant_gain_hi
    assert gm.direction == "over"  # model gain 1.3 over-estimates the plant's 1.0
    assert abs(gm.k_pi + 0.300) < 0.15 and abs(gm.plant_gain - 1.0) < 0.1


def test_reference_c_dead_time_iteration_ends_at_the_true_delay(reference_c):
    """Plant dead time 8 s = 16 samples → b = 17; the model starts at b = 5."""
    res = reference_c.simulate(10000, seed=7)
    model = reference_c.loop.model[0, 0]
    b_model = int(np.flatnonzero(model.num)[0])
    assert b_model == 5
    dt = dead_time_from_data(res.y[0], res.u[0], res.rd[0], model.num[b_model:], model.den, b_model, 120,
                             n_boot=100, seed=1)
    assert dt.delay_samples == 17
    assert dt.delay_lo <= 17 <= dt.delay_hi
    assert dt.trials[0] == (5, 5) and dt.stopped == "stopped_following"


@pytest.mark.parametrize("preset, expected", [("shell-example-2", [(1, 0), (1, 1), (2, 0)]), (None, [])])
def test_shell_set_point_dither_theta_bands_flag_exactly_the_mismatched_models(preset, expected):
    """Reference D example 3 (§4.3): θ̂ = Π̂ Ω̂⁻¹ from set-point dither, N = 3000, 80 coefficients."""
    from cpa_stream.mismatch.closed_loop import closed_loop_theta

    sc = sim.get_scenario("shell-dmc", mismatch=preset, setpoint_dither_variance=1.0, input_dither_variance=0.0)
    res = sc.simulate(3000, seed=1)
    th = closed_loop_theta(res.eps, res.u, res.rd, 80, n_boot=300, seed=1)
    assert sorted(map(tuple, np.argwhere(th.mismatched).tolist())) == expected
    # the size stays uncertain at N = 3000: a 40-run MC gave gain s.d. 0.30–0.70 and mean bootstrap s.e. 0.39–0.64
    assert np.all((th.gain_se > 0.2) & (th.gain_se < 1.0))
    if preset:  # the gain errors are correlated across pairs; this window sits ~2.6 s.e. high on G31
        true_gain = {(1, 0): 6.1 - 5.39, (1, 1): 6.1 - 5.72, (2, 0): 5.0 - 4.38}
        for (i, j), k in true_gain.items():
            assert abs(th.gain[i, j] - k) < 3 * th.gain_se[i, j]
