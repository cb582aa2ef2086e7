"""ZOH discretisation with exact dead time, TF algebra and TF matrices (cpa_stream.sim)."""
from __future__ import annotations

import numpy as np
import pytest

from cpa_stream.sim.plant import TFMatrix
from cpa_stream.sim.transfer import ContinuousTF, DiscreteTF, discretise, fopdt, lags


def _fopdt_step(k, tau, theta, t):
    """Hand-computed continuous step response, sampled (the ZOH is exact for a step)."""
    return np.where(t > theta, k * (1 - np.exp(-(t - theta) / tau)), 0.0)


@pytest.mark.parametrize(
    "theta, ts, first",
    [(27.0, 10.0, 3), (18.0, 10.0, 2), (20.0, 10.0, 3), (0.0, 10.0, 1), (14.0, 10.0, 2), (2.5, 1.0, 3)],
    ids=["27s-frac", "18s-frac", "20s-integer", "no-delay", "14s-frac", "2.5s-frac"],
)
def test_fopdt_step_response_exact_dead_time(theta, ts, first):
    g = discretise(fopdt(4.05, 50.0, theta), ts)
    t = np.arange(12) * ts
    np.testing.assert_allclose(g.step_response(12), _fopdt_step(4.05, 50.0, theta, t), atol=1e-12)
    assert g.delay_samples == first
    assert g.gain == pytest.approx(4.05, rel=1e-12)


def test_fractional_step_by_hand():
    # 27 s at Ts = 10 s: y_3 = K(1 − e^{−3/50}), y_4 = K(1 − e^{−13/50})
    g = discretise(fopdt(4.05, 50.0, 27.0), 10.0)
    s = g.step_response(5)
    assert s[:3].tolist() == [0.0, 0.0, 0.0]
    assert s[3] == pytest.approx(4.05 * (1 - np.exp(-3 / 50)), abs=1e-13)
    assert s[4] == pytest.approx(4.05 * (1 - np.exp(-13 / 50)), abs=1e-13)


def test_second_order_with_lead_and_fractional_delay():
    # (2s+1)e^{-1.3s}/((6s+1)(3s+1)): partial fractions by hand
    g = discretise(lags(1.5, (6.0, 3.0), (2.0,), 1.3), 0.5)
    t = np.arange(60) * 0.5 - 1.3
    # step of (2s+1)/((6s+1)(3s+1)) = 1 − (4/3) e^{−t/6} + (1/3) e^{−t/3}
    ref = np.where(t > 0, 1.5 * (1 - 4 / 3 * np.exp(-t / 6) + 1 / 3 * np.exp(-t / 3)), 0.0)
    np.testing.assert_allclose(g.step_response(60), ref, atol=1e-12)
    assert g.delay_samples == 3   # 1.3 s = 2.6 samples → first response at k = 3


def test_biproper_continuous_keeps_direct_term():
    q = discretise(ContinuousTF((10.0, 1.0), (5.0, 1.0)), 1.0)   # (10s+1)/(5s+1)
    assert q.num[0] == pytest.approx(2.0)      # high-frequency gain τ/λ
    assert q.gain == pytest.approx(1.0)


def test_discrete_algebra_and_responses():
    g = DiscreteTF(np.r_[0, 0.5], np.r_[1, -0.5])
    h = g * 2 + g                                   # 3 g
    np.testing.assert_allclose(h.impulse_response(6), 3 * g.impulse_response(6), atol=1e-14)
    np.testing.assert_allclose((h - g).step_response(6), 2 * g.step_response(6), atol=1e-14)
    assert g.delayed(3).delay_samples == 4 and g.delayed(3).delayed(-3).delay_samples == 1
    assert (g - g).is_zero and g.gain == pytest.approx(1.0)
    a, b, c, d = g.delayed(2).to_ss()
    x, y = np.zeros(a.shape[0]), []
    for k in range(8):   # unit impulse through the realisation
        u = 1.0 if k == 0 else 0.0
        y.append((c @ x + d[:, 0] * u).item())
        x = a @ x + b[:, 0] * u
    np.testing.assert_allclose(y, g.delayed(2).impulse_response(8), atol=1e-14)


def test_tfmatrix_apply_and_realisation_agree():
    g = TFMatrix.from_continuous([[fopdt(2.0, 10.0, 3.0), None], [fopdt(1.0, 5.0, 1.5), fopdt(-1.0, 4.0, 0.0)]], 1.0)
    assert g.delay_samples().tolist() == [[4, -1], [2, 1]]   # 1.5 s → d=1, f=0.5 → b=2
    np.testing.assert_allclose(g.gain(), [[2.0, 0.0], [1.0, -1.0]], atol=1e-12)
    u = np.random.default_rng(0).standard_normal((2, 50))
    ss, x, ys = g.to_ss(), np.zeros(g.to_ss().n_states), []
    for k in range(50):
        ys.append(ss.c @ x + ss.d @ u[:, k])
        x = ss.a @ x + ss.b @ u[:, k]
    np.testing.assert_allclose(np.array(ys).T, g.apply(u), atol=1e-12)
    s = g.step_response(30)
    np.testing.assert_allclose(s[:, 0, 0], _fopdt_step(2.0, 10.0, 3.0, np.arange(30.0)), atol=1e-12)


def test_underdamped_second_order_step_by_hand():
    from cpa_stream.sim.transfer import second_order

    k, tau, zeta, theta = 1.7, 4.0, 0.3, 2.25
    g = discretise(second_order(k, tau, zeta, theta), 1.0)
    t = np.arange(40.0) - theta
    wd = np.sqrt(1 - zeta**2) / tau
    ref = k * (1 - np.exp(-zeta * t / tau) * (np.cos(wd * t) + zeta / np.sqrt(1 - zeta**2) * np.sin(wd * t)))
    np.testing.assert_allclose(g.step_response(40), np.where(t > 0, ref, 0.0), atol=1e-12)


@pytest.mark.parametrize("theta, delay", [(0.0, 0), (3.0, 3), (2.5, 3)])
def test_static_gain_has_no_states(theta, delay):
    # scipy's tf2ss realises a constant with one state (A = B = C = 0); kept, its ZOH
    # pole at z = 1 made every pure-gain IMC loop "unstable" (spectral radius 1)
    g = discretise(lags(2.0, (), (), theta), 1.0)
    assert g.den.tolist() == [1.0] and g.delay_samples == delay and g.gain == pytest.approx(2.0)
    assert TFMatrix.siso(g, 1.0).to_ss().n_states == delay


def test_pure_gain_dead_time_imc_loop_follows_its_filter():
    from cpa_stream.sim.controllers import imc_invert
    from cpa_stream.sim.loop import ClosedLoop, closed_loop_radius, run_signals
    from cpa_stream.sim.plant import DisturbanceModel

    model = lags(2.0, (), (), 3.0)
    g = TFMatrix.siso(discretise(model, 1.0), 1.0)
    white = DisturbanceModel.diagonal([DiscreteTF(np.ones(1), np.ones(1), 1.0)], 1.0, 1.0)
    loop = ClosedLoop(g, g, imc_invert(model, lambda_s=5.0, ts_s=1.0), white)
    assert closed_loop_radius(loop) < 1
    n = 40
    r, zeros = np.ones((1, 1, n)), np.zeros((1, 1, n))
    y = run_signals(loop, zeros, r, zeros)["y"][0, 0]
    # perfect model: y = e^{-3s}/(5s + 1) r, the filter λ = 5 s (not Q = 1/K, which ignored λ)
    t = np.arange(n) - 3.0
    np.testing.assert_allclose(y, np.where(t > 0, 1 - np.exp(-t / 5.0), 0.0), atol=1e-12)
