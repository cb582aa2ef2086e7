"""The closed-loop engine against exact closed-loop algebra (reference A, C, D).

Definitions: docs/methods.md#worked-example, docs/methods.md#mismatch-structure,
docs/methods.md#hold-experiments.
"""
from __future__ import annotations

import numpy as np
import pytest

from cpa_stream.errors import UnstableModelError
from cpa_stream.sim.controllers import DMCController, pi_controller
from cpa_stream.sim.loop import ClosedLoop, closed_loop_radius, run_signals, simulate
from cpa_stream.sim.plant import DisturbanceModel, TFMatrix
from cpa_stream.sim.scenarios import get_scenario
from cpa_stream.sim.transfer import DiscreteTF, fopdt

PSI_REF = [1, 0.27, 0.1809, 0.121203, -0.61879399, -0.34571319, -0.21048547, -0.13443759]


def _impulse(n_ch, k, n, at=0):
    x = np.zeros((1, n_ch, n))
    x[0, k, at] = 1.0
    return x


def _zeros(n_ch, n):
    return np.zeros((1, n_ch, n))


@pytest.fixture(scope="module")
def harris():
    return get_scenario("harris-example").loop


@pytest.mark.parametrize("method", ["filter", "step"])
def test_harris_closed_loop_impulse_response_is_psi(harris, method):
    n = 40
    v = harris.disturbance.apply(_impulse(1, 0, n))        # a = unit impulse → y = ψ
    out = run_signals(harris, v, _zeros(1, n), _zeros(1, n), method=method)
    np.testing.assert_allclose(out["y"][0, 0, :8], PSI_REF, atol=5e-9)


def test_harris_output_variance_and_identified_psi(harris):
    res = simulate(harris, 2000, reps=200, seed=20061)
    # σ²_y = σ²_a Σψ² = 0.611455 (reference A); sd of this estimate ≈ 0.002
    assert res.y.var() == pytest.approx(0.611455, abs=0.01)
    # least squares of y_t on a_t..a_{t-9} recovers ψ (se ≈ 0.002 per coefficient)
    a, y = res.a[:, 0], res.y[:, 0]
    lags = np.stack([a[:, 10 - k : a.shape[1] - k] for k in range(10)], axis=-1).reshape(-1, 10)
    psi_hat = np.linalg.lstsq(lags, y[:, 10:].reshape(-1), rcond=None)[0]
    np.testing.assert_allclose(psi_hat[:8], PSI_REF, atol=0.01)


def test_seeded_runs_reproduce_and_seeds_differ(harris):
    r1, r2 = simulate(harris, 300, seed=7, reps=2), simulate(harris, 300, seed=7, reps=2)
    r3 = simulate(harris, 300, seed=8, reps=2)
    np.testing.assert_array_equal(r1.y, r2.y)
    assert not np.allclose(r1.y, r3.y)
    assert r1.burn_in_samples > 0 and r1.y.shape == (2, 1, 300)
    single = simulate(harris, 300, seed=7)
    assert single.y.shape == (1, 300) and single.reps is None


@pytest.mark.parametrize("name, method", [("harris-example", "filter"), ("higher-order-imc", "step"), ("shell-dmc", "step")])
def test_vectorised_reps_equal_individual_runs(name, method):
    loop = get_scenario(name, mismatch="shell-example-1" if name == "shell-dmc" else None).loop
    ny, nu, n = *loop.plant.shape, 150
    rng = np.random.default_rng(1)
    v, r, ud = rng.standard_normal((3, ny, n)), rng.standard_normal((3, ny, n)), rng.standard_normal((3, nu, n))
    batch = run_signals(loop, v, r, ud, method=method)
    for k in range(3):
        one = run_signals(loop, v[k : k + 1], r[k : k + 1], ud[k : k + 1], method=method)
        for s in ("y", "u", "eps"):
            np.testing.assert_allclose(batch[s][k], one[s][0], atol=1e-12, rtol=0)


def test_filter_and_step_paths_agree_on_a_pi_loop():
    g = TFMatrix.from_continuous([[fopdt(2.0, 10.0, 2.5)]], 1.0)
    loop = ClosedLoop(g, g, pi_controller(0.3, 8.0, 1.0), DisturbanceModel.diagonal([fopdt(1.0, 5.0)], 0.1, 1.0))
    rng = np.random.default_rng(2)
    v, r, ud = (rng.standard_normal((4, 1, 400)) for _ in range(3))
    f, s = run_signals(loop, v, r, ud, method="filter"), run_signals(loop, v, r, ud, method="step")
    for key in ("y", "u", "yhat", "eps"):
        np.testing.assert_allclose(f[key], s[key], atol=1e-9)


def test_pi_integral_action_tracks_a_setpoint_step():
    g = TFMatrix.from_continuous([[fopdt(2.0, 10.0, 2.5)]], 1.0)
    loop = ClosedLoop(g, g, pi_controller(0.3, 8.0, 1.0), DisturbanceModel.diagonal([fopdt(1.0, 5.0)], 0.0, 1.0))
    res = simulate(loop, 400, setpoint=1.5, seed=0)
    assert res.y[0, -1] == pytest.approx(1.5, abs=1e-6)
    assert res.u[0, -1] == pytest.approx(0.75, abs=1e-6)


# ---------------------------------------------------------------- IMC structure (docs/methods.md#mismatch-structure)
def _imc_pieces(loop):
    g, gm, q = loop.plant[0, 0], loop.model[0, 0], loop.controller.k[0, 0]
    theta = g - gm
    den = theta * q + 1                                     # (1 + θQ) = (dθdQ + nθnQ)/(dθdQ)
    eps_ud = DiscreteTF(np.convolve(theta.num, q.den), den.num, g.ts_s)        # θ/(1+θQ)
    eps_r = DiscreteTF((theta * q).num, den.num, g.ts_s)                       # θQ/(1+θQ)
    return eps_ud, eps_r


def test_imc_eps_responses_follow_spec_section5():
    loop = get_scenario("fopdt-imc", mismatch="G11:gain=1.4,dead_time_s=2").loop
    n = 300
    eps_ud, eps_r = _imc_pieces(loop)
    out = run_signals(loop, _zeros(1, n), _zeros(1, n), _impulse(1, 0, n))
    np.testing.assert_allclose(out["eps"][0, 0], eps_ud.impulse_response(n), atol=1e-10)
    out = run_signals(loop, _zeros(1, n), _impulse(1, 0, n), _zeros(1, n))
    np.testing.assert_allclose(out["eps"][0, 0], eps_r.impulse_response(n), atol=1e-10)
    # yhat is Ĝ u with the dither included: u = u_c + ud
    np.testing.assert_allclose(out["yhat"][0, 0], loop.model[0, 0].filter(out["u"][0, 0]), atol=1e-12)


def test_perfect_model_eps_ignores_dither_and_equals_disturbance():
    loop = get_scenario("fopdt-imc").loop
    n = 300
    out = run_signals(loop, _zeros(1, n), _zeros(1, n), _impulse(1, 0, n))
    assert np.max(np.abs(out["eps"])) < 1e-12      # θ = 0: eps/ud = 0
    res = get_scenario("fopdt-imc", input_dither_variance=1.0).simulate(400, seed=3)
    np.testing.assert_allclose(res.eps, res.v, atol=1e-10)


def test_reference_c_psi_eps_r_gain_and_delay():
    loop = get_scenario("higher-order-imc").loop
    n = 3000                                          # slowest closed-loop mode 0.98: settled to 1e-26
    step = run_signals(loop, _zeros(1, n), np.ones((1, 1, n)), _zeros(1, n))["eps"][0, 0]
    assert step[-1] == pytest.approx(1 - 1.3 / 1.0, abs=1e-9)             # K_Π = 1 − K_Ĝ/K_G = −0.300
    imp = run_signals(loop, _zeros(1, n), _impulse(1, 0, n), _zeros(1, n))["eps"][0, 0]
    assert np.all(imp[:5] == 0) and abs(imp[5]) > 1e-3                    # first coefficient at lag 5
    eps_ud, eps_r = _imc_pieces(loop)
    assert eps_r.delay_samples == 5
    np.testing.assert_allclose(imp[:400], eps_r.impulse_response(400), atol=1e-5)   # polynomial form ~1e-6


# ---------------------------------------------------------------- DMC (reference D)
@pytest.mark.parametrize("name", ["shell-dmc", "mimo-3x3"])
def test_dmc_with_perfect_model_gives_eps_equal_to_disturbance(name):
    res = get_scenario(name).simulate(400, seed=11, reps=2)
    assert np.std(res.ud) > 0.5
    np.testing.assert_allclose(res.eps, res.v, atol=1e-10, rtol=0)


def test_siso_dmc_perfect_model_and_tracking():
    g = TFMatrix.from_continuous([[fopdt(1.5, 8.0, 3.4)]], 1.0)
    loop = ClosedLoop(g, g, DMCController(30, 2), DisturbanceModel.diagonal([fopdt(1.0, 5.0)], 0.05, 1.0))
    res = simulate(loop, 300, seed=1, setpoint=np.r_[np.zeros(50), np.ones(250)])
    np.testing.assert_allclose(res.eps, res.v, atol=1e-10)
    quiet = simulate(ClosedLoop(g, g, DMCController(30, 2), DisturbanceModel.diagonal([fopdt(1.0, 5.0)], 0.0, 1.0)), 300, setpoint=2.0)
    assert quiet.y[0, -1] == pytest.approx(2.0, abs=1e-8)


def test_dmc_dither_enters_plant_not_prediction():
    """Example 1 (θ only in G21): ud2, ud3 leave eps untouched; ud1 reaches eps2 only."""
    loop = get_scenario("shell-dmc", mismatch="shell-example-1").loop
    n = 200
    for j in (1, 2):
        eps = run_signals(loop, _zeros(3, n), _zeros(3, n), _impulse(3, j, n))["eps"]
        assert np.max(np.abs(eps)) < 1e-12
    eps = run_signals(loop, _zeros(3, n), _zeros(3, n), _impulse(3, 0, n))["eps"][0]
    assert np.max(np.abs(eps[[0, 2]])) < 1e-12 and np.max(np.abs(eps[1])) > 0.1


def test_holding_the_mismatched_input_removes_the_mismatch_signal():
    sc = get_scenario("shell-dmc", mismatch="shell-example-1")
    res = sc.simulate(300, seed=5, hold=["u1"])                     # Result 3 (docs/methods.md#hold-experiments)
    assert res.held_inputs == ("u1",)
    assert np.all(res.u[0] == 0) and np.all(res.ud[0] == 0) and np.std(res.ud[1]) > 0.5
    np.testing.assert_allclose(res.eps, res.v, atol=1e-10)
    res = sc.simulate(300, seed=5, hold=["u2", "u3"])               # Result 4: only u1 moves
    np.testing.assert_allclose(res.eps[[0, 2]], res.v[[0, 2]], atol=1e-10)
    theta21 = res.plant[1, 0] - res.model[1, 0]
    # eps2 − v2 = θ21 u1 needs u1's whole history: keep the burn-in
    full = sc.simulate(300, seed=5, hold=["u2", "u3"], burn_in=0)
    np.testing.assert_allclose(full.eps[1] - full.v[1], theta21.filter(full.u[0]), atol=1e-9)


def test_example_2_as_printed_is_unstable_with_integral_action():
    sc = get_scenario("shell-dmc", mismatch="shell-example-2-as-printed")
    with pytest.raises(UnstableModelError, match=r"spectral radius 1\.01\d+ >= 1 with controller 'dmc'"):
        sc.simulate(100, seed=0)
    assert closed_loop_radius(get_scenario("shell-dmc", mismatch="shell-example-2").loop) < 1


@pytest.mark.parametrize("name", ["shell-dmc", "mimo-3x3"])
def test_mimo_dmc_tracks_setpoints_without_offset(name):
    sc = get_scenario(name, noise_variance=0.0, input_dither_variance=0.0)
    res = sc.simulate(300, setpoint=[1.0, -0.5, 0.2], seed=0)
    np.testing.assert_allclose(res.y[:, -1], [1.0, -0.5, 0.2], atol=1e-6)
    assert np.all(res.ud == 0) and np.all(res.v == 0)
