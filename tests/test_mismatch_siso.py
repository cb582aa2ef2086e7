"""SISO mismatch on FOPDT IMC loops written as LTI filters: gain, dead time, model update, time constant."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from scipy import signal

from cpa_stream.errors import InvalidParameterError
from cpa_stream.mismatch.sieve import sieve_bootstrap_fir
from cpa_stream.mismatch.siso import (
    correct_time_constant, dead_time_from_data, estimate_gain_mismatch, fopdt_impulse, gain_from_pi,
    iterate_dead_time, next_dead_time, update_model,
)

LAM, TS = 0.7, 1.0


def fopdt(k, tau, b):
    a = np.exp(-TS / tau)
    return np.r_[np.zeros(b), k * (1 - a)], np.r_[1.0, -a]


def _poly_sub(p, q):
    n = max(len(p), len(q))
    return np.r_[p, np.zeros(n - len(p))] - np.r_[q, np.zeros(n - len(q))]


def _pad(p, n):
    return np.r_[p, np.zeros(n - len(p))]


def imc_loop(rng, n, plant, model, *, rd=True):
    """SISO IMC, Q = inverse of the model without its delay, filter λ; returns dict of signals and Q."""
    (bg, ag), (bm, am) = plant, model
    b = int(np.flatnonzero(bm)[0])
    qn, qd = np.asarray(am) * (1 - LAM) / bm[b], np.r_[1.0, -LAM]
    n_th = _poly_sub(np.convolve(bg, am), np.convolve(bm, ag))
    num, den = np.convolve(n_th, qn), np.convolve(np.convolve(ag, am), qd)  # θQ = num/den
    m = max(len(num), len(den))
    num, den = _pad(num, m), _pad(den, m)
    ex = rng.standard_normal(n + 500)
    v = signal.lfilter([1], [1, -0.9], 0.1 * rng.standard_normal(n + 500))
    if rd:  # ε = (θQ r + v)/(1 + θQ)
        eps = signal.lfilter(num, den + num, ex) + signal.lfilter(den, den + num, v)
        u = signal.lfilter(qn, qd, ex - eps)
    else:  # input dither: ε = (θ u_d + v)/(1 + θQ), θ/(1+θQ) = n_th·qd/(den + num)
        eps = signal.lfilter(_pad(np.convolve(n_th, qd), m), den + num, ex) + signal.lfilter(den, den + num, v)
        u = -signal.lfilter(qn, qd, eps) + ex
    y = eps + signal.lfilter(bm, am, u)
    cut = slice(500, None)
    return SimpleNamespace(ex=ex[cut], eps=eps[cut], u=u[cut], y=y[cut], qn=qn, qd=qd, num=num, den=den)


@pytest.mark.parametrize("k_plant, direction", [(1.5, "under"), (0.7, "over")])
def test_plant_gain_from_k_pi_setpoint_dither(k_plant, direction):
    rng = np.random.default_rng(int(k_plant * 10))
    lp = imc_loop(rng, 3000, fopdt(k_plant, 15, 3), fopdt(1.0, 15, 3))
    res, pi = estimate_gain_mismatch(lp.eps, lp.ex, 1.0, 60, n_boot=300, seed=1)
    assert res.k_pi_lo < 1 - 1 / k_plant < res.k_pi_hi
    assert res.plant_gain_lo < k_plant < res.plant_gain_hi
    assert res.direction == direction and res.ratio == pytest.approx(res.plant_gain)
    assert pi.g_star.shape == (300, 1, 1, 60)


def test_plant_gain_from_input_dither():
    rng = np.random.default_rng(3)
    lp = imc_loop(rng, 3000, fopdt(1.5, 15, 3), fopdt(1.0, 15, 3), rd=False)
    res, _ = estimate_gain_mismatch(lp.eps, lp.ex, 1.0, 60, dither="input", n_boot=300, seed=1)
    assert res.k_pi_lo < 1.0 - 1.0 / 1.5 < res.k_pi_hi  # K_{ε/ud} = K_Ĝ − K_Ĝ²/K_G
    assert res.plant_gain_lo < 1.5 < res.plant_gain_hi and res.direction == "under"


def test_gain_from_pi_maps_replicates_not_a_delta_guess():
    star = np.array([-0.5, -0.3, -0.1] * 40)
    res = gain_from_pi(-0.3, star, 1.3)
    assert res.plant_gain == pytest.approx(1.0)
    assert res.plant_gain_lo == pytest.approx(1.3 / 1.5) and res.plant_gain_hi == pytest.approx(1.3 / 1.1)
    assert gain_from_pi(0.0, star + 0.3, 1.3).direction == "none"


def test_dead_time_decision_logic():
    assert next_dead_time(5, 5) == (False, 6)
    assert next_dead_time(9, 7) == (True, 7)
    assert next_dead_time(7, -1) == (True, 7)
    true_d = 11
    fake = lambda d: SimpleNamespace(delay_samples=np.array([[min(d, true_d)]]),  # noqa: E731
                                     delay_lo=np.array([[true_d - 1]]), delay_hi=np.array([[true_d]]))
    res = iterate_dead_time(fake, 5, max_delay=30)
    assert (res.delay_samples, res.stopped) == (11, "stopped_following")
    assert [t for t, _ in res.trials] == list(range(5, 13))


@pytest.mark.parametrize("plant_b, start", [(7, 4), (3, 6)])
def test_dead_time_iteration_from_data_ends_at_the_true_delay(plant_b, start):
    rng = np.random.default_rng(plant_b)
    model_b = start
    lp = imc_loop(rng, 2000, fopdt(1.0, 10, plant_b), fopdt(1.0, 10, model_b))
    bm, am = fopdt(1.0, 10, 0)
    res = dead_time_from_data(lp.y, lp.u, lp.ex, bm, am, start, 40, n_boot=200, seed=1)
    assert res.delay_samples == plant_b
    assert res.delay_lo <= plant_b <= res.delay_hi
    assert res.stopped == ("insignificant" if plant_b > start else "stopped_following")


def test_model_update_t3_14_is_exact_on_noise_free_pi():
    (bg, ag), (bm, am) = fopdt(1.4, 8, 4), fopdt(1.0, 12, 3)
    lp = imc_loop(np.random.default_rng(0), 600, (bg, ag), (bm, am))
    imp = np.r_[1.0, np.zeros(199)]
    pi = signal.lfilter(lp.num, lp.den + lp.num, imp)
    upd = update_model(signal.lfilter(bm, am, imp), pi, lp.qn, lp.qd)
    np.testing.assert_allclose(upd.g, signal.lfilter(bg, ag, imp), atol=1e-9)
    assert upd.gain == pytest.approx(1.4, rel=1e-6)


@pytest.mark.parametrize("tau_true, direction", [(10.0, "over"), (20.0, "under")])
def test_fopdt_time_constant_correction_covers_the_truth(tau_true, direction):
    rng = np.random.default_rng(int(tau_true))
    lp = imc_loop(rng, 2000, fopdt(1.0, tau_true, 3), fopdt(1.0, 15.0, 3))
    pi = sieve_bootstrap_fir(lp.eps, lp.ex, 60, n_boot=300, seed=1)
    res = correct_time_constant(pi.fit.g[0, 0], 1.0, 15.0, 3, TS, lp.qn, lp.qd, pi_star=pi.g_star[:, 0, 0])
    assert res.tau_lo_s < tau_true < res.tau_hi_s
    assert res.direction == direction
    assert res.ratio == pytest.approx(res.tau_s / 15.0)


def test_fopdt_impulse_is_the_zoh_discretisation():
    g = fopdt_impulse(2.0, 5.0, 3, 1.0, 30)
    assert np.all(g[:3] == 0) and g[3] == pytest.approx(2 * (1 - np.exp(-0.2)))
    assert g.sum() == pytest.approx(2 * (1 - np.exp(-0.2 * 27)))


def test_errors_name_the_parameter():
    with pytest.raises(InvalidParameterError, match="dither must be 'setpoint' or 'input', got 'ud'"):
        gain_from_pi(0.1, np.zeros(30), 1.0, dither="ud")
    with pytest.raises(InvalidParameterError, match="model_gain must be finite and non-zero, got 0"):
        gain_from_pi(0.1, np.zeros(30), 0)
    with pytest.raises(InvalidParameterError, match=r"start_delay must be an integer in \[1, max_delay=10\], got 0"):
        iterate_dead_time(lambda d: None, 0, max_delay=10)
    with pytest.raises(InvalidParameterError, match="q_num: the lag-0 coefficient of Q must be non-zero"):
        update_model(np.zeros(5), np.zeros(5), [0.0, 1.0], [1.0])
    with pytest.raises(InvalidParameterError, match="model_tau_s and ts_s must be > 0, got -1"):
        correct_time_constant(np.zeros(10), 1.0, -1, 2, 1.0, [1.0], [1.0])
