"""θ̂ = Π̂ Ω̂⁻¹ on a 2×2 IMC loop written as LTI filters (diagonal model, G21 missing from the model)."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from cpa_stream.errors import InvalidParameterError
from cpa_stream.mismatch.closed_loop import closed_loop_theta, fir_matrix_inverse, fir_matrix_product

A, B, LAM = np.array([0.8, 0.7]), np.array([0.2, 0.3]), 0.6
TH21_NUM, TH21_DEN = [0, 0, 0.3], [1, -0.7]  # plant G21 = 0.3 z⁻²/(1 − 0.7 z⁻¹), gain 1; model Ĝ21 = 0


def _q(i, x):
    """IMC Q_ii = (1 − a z⁻¹)/b · (1 − λ)/(1 − λ z⁻¹): the inverse of b z⁻¹/(1 − a z⁻¹) without its delay."""
    return signal.lfilter(np.r_[1, -A[i]] * (1 - LAM) / B[i], [1, -LAM], x)


def imc_g21(rng, n, theta21=True):
    """With θ = [[0, 0], [θ21, 0]], (θQ)² = 0, so ε = (I − θQ)(θQ r + v) and u = Q(r − ε) are plain filters."""
    r = rng.standard_normal((2, n + 300))
    v = signal.lfilter([1], [1, -0.9], 0.3 * rng.standard_normal((2, n + 300)), axis=1)
    eps = v.copy()
    u1 = _q(0, r[0] - v[0])
    if theta21:
        eps[1] += signal.lfilter(TH21_NUM, TH21_DEN, u1)
    u = np.stack([u1, _q(1, r[1] - eps[1])])
    return eps[:, 300:], u[:, 300:], r[:, 300:]


def test_fir_matrix_inverse_and_product_are_exact():
    rng = np.random.default_rng(0)
    om = 0.1 * rng.standard_normal((3, 2, 2, 6))
    om[..., 0] += 2 * np.eye(2)
    w = fir_matrix_inverse(om, 12)
    ident = fir_matrix_product(om, w, 12)
    np.testing.assert_allclose(ident[..., 0], np.broadcast_to(np.eye(2), (3, 2, 2)), atol=1e-12)
    np.testing.assert_allclose(ident[..., 1:], 0, atol=1e-12)
    scalar = fir_matrix_product(np.array([[[1.0, 2.0]]]), np.array([[[3.0, 0.0, 1.0]]]), 4)
    assert scalar[0, 0].tolist() == list(np.convolve([1, 2], [3, 0, 1])[:4])


def test_theta_flags_only_g21_and_recovers_its_impulse_response_and_gain():
    rng = np.random.default_rng(1)
    eps, u, r = imc_g21(rng, 3000)
    res = closed_loop_theta(eps, u, r, 40, n_boot=300, seed=2)
    assert res.mismatched.tolist() == [[False, False], [True, False]]
    assert res.delay_samples[1, 0] == 2
    true = signal.lfilter(TH21_NUM, TH21_DEN, np.r_[1.0, np.zeros(39)])
    inside = (res.theta_lo[1, 0] <= true) & (true <= res.theta_hi[1, 0])
    assert inside.mean() > 0.85
    assert res.gain_lo[1, 0] < 1.0 < res.gain_hi[1, 0]
    for i, j in [(0, 0), (0, 1), (1, 1)]:
        assert res.gain_lo[i, j] < 0 < res.gain_hi[i, j]
    assert res.theta_star.shape == (300, 2, 2, 40)


def test_no_mismatch_gives_no_flag():
    rng = np.random.default_rng(3)
    eps, u, r = imc_g21(rng, 3000, theta21=False)
    res = closed_loop_theta(eps, u, r, 40, n_boot=200, seed=4)
    assert not res.mismatched.any()


def test_errors_name_the_parameter():
    rng = np.random.default_rng(5)
    eps, u, r = imc_g21(rng, 1000)
    with pytest.raises(InvalidParameterError, match=r"r: need one set-point per input to invert Ω̂ \(n_r == n_in = 2\), got 1"):
        closed_loop_theta(eps, u, r[:1], 20)
    om = np.zeros((1, 2, 2, 3))
    om[..., 1] = np.eye(2)
    with pytest.raises(InvalidParameterError, match="omega: the lag-0 coefficient r → u must be invertible"):
        fir_matrix_inverse(om, 5)
    with pytest.raises(InvalidParameterError, match="u: expected 1000 samples"):
        closed_loop_theta(eps, u[:, :900], r, 20)
