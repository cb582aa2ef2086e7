"""Sieve bootstrap of FIR estimates: reference B standard errors, delay, MIMO rows, VAR helper, errors."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from cpa_stream.errors import InsufficientDataError, InvalidParameterError
from cpa_stream.mismatch._var import fit_var, simulate_var
from cpa_stream.mismatch.correlation import FIREstimator, estimate_fir
from cpa_stream.mismatch.sieve import sieve_bootstrap_fir, solve_resampled_input

from test_mismatch_correlation import G_DEN, G_NUM, MC_TOEPLITZ_SD, reference_b


@pytest.mark.slow
@pytest.mark.parametrize("n", [500, 1000])
def test_gain_se_within_factor_1_5_of_monte_carlo_truth(n):
    """Reference B (MC truth 0.237 / 0.146, 4000 reps); three independent windows each."""
    rng = np.random.default_rng(100 + n)
    for k in range(3):
        y, u = reference_b(rng, n)
        res = sieve_bootstrap_fir(y, u, 81, n_boot=300, input_resampling="sieve", seed=k)
        se = float(res.gain_se[0, 0])
        assert MC_TOEPLITZ_SD[n] / 1.5 < se < 1.5 * MC_TOEPLITZ_SD[n], (k, se)
        assert res.gain_lo[0, 0] < 0.99958 < res.gain_hi[0, 0] or abs(res.gain[0, 0] - 1) > 2 * se


def test_conditional_se_matches_monte_carlo_with_the_input_fixed_and_delay_of_reference_b():
    """With u fixed the s.e. is the conditional one: compare with a 300-rep MC over v only (one solve)."""
    rng = np.random.default_rng(7)
    y, u = reference_b(rng, 1000)
    res = sieve_bootstrap_fir(y, u, 81, n_boot=400, seed=3)
    a = rng.normal(0.0, np.sqrt(0.1), (300, 1300))
    v = signal.lfilter([1, -0.4], [1, -0.6], a, axis=-1)[:, 300:]
    mc = FIREstimator(u, 81).solve(signal.lfilter(G_NUM, G_DEN, u) + v).sum(axis=(-1, -2))
    assert res.gain_se[0, 0] == pytest.approx(mc.std(ddof=1), rel=0.3)
    assert res.delay_samples[0, 0] == 5  # first non-zero coefficient of G at lag 5
    assert res.delay_lo[0, 0] <= 5 <= res.delay_hi[0, 0]
    assert res.g_star.shape == (400, 1, 1, 81)
    # bands: percentile band brackets the estimate, normal band is ĝ ± 1.96 se
    assert np.all(res.g_lo <= res.fit.g) and np.all(res.fit.g <= res.g_hi)
    np.testing.assert_allclose(res.g_hi_normal - res.fit.g, 1.959964 * res.g_se, rtol=1e-5)


def test_replicates_are_reproducible_and_depend_on_seed():
    rng = np.random.default_rng(8)
    y, u = reference_b(rng, 500)
    a = sieve_bootstrap_fir(y, u, 30, n_boot=50, seed=1)
    b = sieve_bootstrap_fir(y, u, 30, n_boot=50, seed=1)
    c = sieve_bootstrap_fir(y, u, 30, n_boot=50, seed=2)
    np.testing.assert_array_equal(a.g_star, b.g_star)
    assert not np.allclose(a.g_star, c.g_star)


def test_mimo_sieve_resamples_rows_jointly_and_flags_the_right_models():
    """Two outputs with strongly correlated disturbances; only G11 and G21 are non-zero."""
    rng = np.random.default_rng(9)
    n = 2000
    u = rng.standard_normal((2, n))
    a = rng.standard_normal(n)
    noise = np.stack([a, 0.9 * a + 0.3 * rng.standard_normal(n)]) * 0.3
    v = signal.lfilter([1], [1, -0.7], noise, axis=1)
    y = v + np.stack([signal.lfilter([0, 0.5], [1, -0.5], u[0]), signal.lfilter([0, 0, 0.4], [1, -0.6], u[0])])
    res = sieve_bootstrap_fir(y, u, 25, n_boot=300, seed=4)
    assert res.g_star.shape == (300, 2, 2, 25)
    # joint resampling keeps the cross-output correlation of the gain errors
    err = res.g_star.sum(axis=-1)[:, :, 1]
    assert np.corrcoef(err[:, 0], err[:, 1])[0, 1] > 0.6
    assert res.delay_samples.tolist() == [[1, -1], [2, -1]]
    assert res.gain_lo[0, 0] < 1.0 < res.gain_hi[0, 0] and res.gain_lo[1, 0] < 1.0 < res.gain_hi[1, 0]
    assert res.gain_lo[0, 1] < 0 < res.gain_hi[0, 1]


def test_batched_resampled_input_solver_matches_single_fits():
    rng = np.random.default_rng(10)
    u = rng.standard_normal((3, 2, 600))
    y = rng.standard_normal((3, 1, 600))
    sol = solve_resampled_input(y, u, 6, "toeplitz")
    for b in range(3):
        np.testing.assert_allclose(sol[b], estimate_fir(y[b], u[b], 6).g, rtol=1e-8, atol=1e-10)
    white = solve_resampled_input(y, u, 6, "white")
    np.testing.assert_allclose(white[1], estimate_fir(y[1], u[1], 6, method="white").g, rtol=1e-8, atol=1e-10)


def test_var_helper_recovers_coefficients_and_simulates_like_a_recursion():
    rng = np.random.default_rng(11)
    a_true = np.array([[0.5, 0.2], [-0.3, 0.4]])
    x = np.zeros((5000, 2))
    e = rng.standard_normal((5000, 2))
    for t in range(1, 5000):
        x[t] = a_true @ x[t - 1] + e[t]
    fit = fit_var(x.T, max_order=6)
    assert fit.order == 1
    np.testing.assert_allclose(fit.coefs[0], a_true, atol=0.05)
    sim = simulate_var(fit.coefs, e[None, :200])
    ref = np.zeros((200, 2))
    for t in range(200):
        ref[t] = e[t] + (fit.coefs[0] @ ref[t - 1] if t else 0)
    np.testing.assert_allclose(sim[0], ref, atol=1e-12)
    two = fit_var(x.T, order=2)
    sim2 = simulate_var(two.coefs, e[None, :50])
    ref2 = np.zeros((50, 2))
    for t in range(50):
        ref2[t] = e[t] + sum(two.coefs[i] @ ref2[t - 1 - i] for i in range(2) if t - 1 - i >= 0)
    np.testing.assert_allclose(sim2[0], ref2, atol=1e-12)


def test_errors_name_the_parameter():
    rng = np.random.default_rng(0)
    y, u = reference_b(rng, 500)
    with pytest.raises(InvalidParameterError, match="n_boot must be an integer >= 20, got 5"):
        sieve_bootstrap_fir(y, u, 10, n_boot=5)
    with pytest.raises(InvalidParameterError, match=r"level must be in \(0.5, 1\), got 95"):
        sieve_bootstrap_fir(y, u, 10, level=95)
    with pytest.raises(InvalidParameterError, match="burn_in must be an integer >= 0, got -1"):
        sieve_bootstrap_fir(y, u, 10, burn_in=-1)
    with pytest.raises(InvalidParameterError, match="input_resampling must be 'fixed' or 'sieve'"):
        sieve_bootstrap_fir(y, u, 10, input_resampling="sieve", method="prewhiten")
    with pytest.raises(InvalidParameterError, match="order must be 'aic' or an integer >= 0, got -2"):
        fit_var(y[None], order=-2)
    with pytest.raises(InsufficientDataError, match="VAR: 50 samples of 1 channel"):
        fit_var(y[None, :50], max_order=20)
