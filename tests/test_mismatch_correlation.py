"""FIR by correlation analysis: exact algebra, reference B variances, analytic comparator, errors."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from cpa_stream.errors import InsufficientDataError, InvalidParameterError, NonFiniteDataError
from cpa_stream.mismatch.correlation import FIREstimator, cross_covariance, estimate_fir, fir_covariance

# reference B (examples.md): G = 0.09516 z^-5/(1 - 0.9048 z^-1), v = (1 - 0.4z^-1)/(1 - 0.6z^-1) a, a ~ N(0, 0.1)
G_NUM, G_DEN = np.r_[np.zeros(5), 0.09516], [1.0, -0.9048]
MC_TOEPLITZ_SD = {500: 0.237, 1000: 0.146}
MC_WHITE_SD = {500: 0.403, 1000: 0.314}


def reference_b(rng, n, reps=None):
    shape = (n + 300,) if reps is None else (reps, n + 300)
    u = rng.standard_normal(shape)
    a = rng.normal(0.0, np.sqrt(0.1), shape)
    y = signal.lfilter(G_NUM, G_DEN, u, axis=-1) + signal.lfilter([1, -0.4], [1, -0.6], a, axis=-1)
    return y[..., 300:], u[..., 300:]


def test_cross_covariance_matches_direct_sum():
    rng = np.random.default_rng(0)
    x, z = rng.standard_normal((2, 200)), rng.standard_normal((3, 200))
    c = cross_covariance(x, z, np.array([-2, 0, 3]))
    assert c[1, 2, 2] == pytest.approx(np.sum(x[1, 3:] * z[2, :-3]) / 200)
    assert c[0, 1, 0] == pytest.approx(np.sum(x[0, :-2] * z[1, 2:]) / 200)


def test_mimo_toeplitz_recovers_noise_free_system():
    rng = np.random.default_rng(1)
    u = signal.lfilter([1], [1, -0.5], rng.standard_normal((2, 4000)), axis=1)  # coloured inputs
    g_true = np.zeros((2, 2, 8))
    g_true[0, 0, 1:4] = [0.5, 0.3, 0.1]
    g_true[1, 0, 2] = -0.7
    g_true[1, 1, 0:2] = [0.2, 0.4]
    y = np.stack([sum(signal.lfilter(g_true[i, j], [1], u[j]) for j in range(2)) for i in range(2)])
    fit = estimate_fir(y, u, 8)
    assert fit.g.shape == (2, 2, 8)
    np.testing.assert_allclose(fit.g, g_true, atol=0.02)  # biased covariances: edge effects of order n_coef/N
    np.testing.assert_allclose(fit.gain, g_true.sum(axis=-1), atol=0.05)
    assert np.std(fit.resid) < 0.05 * np.std(y)


def test_white_shortcut_is_biased_for_coloured_input_but_prewhitening_is_not():
    rng = np.random.default_rng(2)
    u = signal.lfilter([1], [1, -0.8], rng.standard_normal(6000))
    y = signal.lfilter([0, 1.0], [1], u) + 0.1 * rng.standard_normal(6000)
    white = estimate_fir(y, u, 5, method="white").g[0, 0]
    pre = estimate_fir(y, u, 5, method="prewhiten").g[0, 0]
    assert white[2] == pytest.approx(0.8, abs=0.05)  # leakage c_uu(1)/c_uu(0) into lag 2
    np.testing.assert_allclose(pre, [0, 1, 0, 0, 0], atol=0.05)


def test_batched_solve_equals_one_fit_per_row():
    rng = np.random.default_rng(3)
    y, u = reference_b(rng, 500)
    est = FIREstimator(u, 20)
    ys = y + rng.standard_normal((4, 500))
    batch = est.solve(ys)
    for b in range(4):
        np.testing.assert_allclose(batch[b, 0], estimate_fir(ys[b], u, 20).g[0, 0], rtol=1e-8, atol=1e-10)


def _mc_gain_sd(n, method, reps=200, seed=10):
    rng = np.random.default_rng(seed)
    y, u = reference_b(rng, n, reps)
    gains = np.array([FIREstimator(u[k], 81, method).solve(y[k]).sum() for k in range(reps)])
    return gains.std(ddof=1)


@pytest.mark.slow
def test_toeplitz_variance_below_white_shortcut_monte_carlo():
    """Reference B at N = 500, 200 repetitions: Toeplitz s.d. ≈ 0.237 < shortcut ≈ 0.403."""
    sd_t, sd_w = _mc_gain_sd(500, "toeplitz"), _mc_gain_sd(500, "white")
    assert sd_t < 0.75 * sd_w
    assert sd_t == pytest.approx(MC_TOEPLITZ_SD[500], rel=0.25)  # 200-rep MC: s.d. of an s.d. ≈ 5%
    assert sd_w == pytest.approx(MC_WHITE_SD[500], rel=0.25)


def test_analytic_toeplitz_variance_matches_monte_carlo_with_the_input_fixed():
    """The sandwich is conditional on u: compare with a 300-rep MC over v only, N = 500 (one batched solve)."""
    rng = np.random.default_rng(520)
    for _ in range(2):
        y, u = reference_b(rng, 500)
        fit = estimate_fir(y, u, 81)
        analytic = np.sqrt(fir_covariance(y, u, fit)[0].sum())
        v = signal.lfilter([1, -0.4], [1, -0.6], rng.normal(0.0, np.sqrt(0.1), (300, 800)), axis=-1)[:, 300:]
        mc = FIREstimator(u, 81).solve(signal.lfilter(G_NUM, G_DEN, u) + v).sum(axis=(-1, -2)).std(ddof=1)
        assert analytic == pytest.approx(mc, rel=0.25)


def test_analytic_toeplitz_variance_near_unconditional_truth_at_n_1000():
    """At N = 1000 (n_coef/N = 0.08) the conditional s.e. is close to the 4000-rep MC truth 0.146."""
    rng = np.random.default_rng(1020)
    ses = []
    for _ in range(3):
        y, u = reference_b(rng, 1000)
        ses.append(np.sqrt(fir_covariance(y, u, estimate_fir(y, u, 81))[0].sum()))
    assert MC_TOEPLITZ_SD[1000] / 1.5 < np.median(ses) < 1.5 * MC_TOEPLITZ_SD[1000], ses


def test_analytic_white_variance_is_of_the_right_size():
    """The shortcut's comparator is noisy (a long-run variance over 2·81 lags): check the median of 5 windows."""
    rng = np.random.default_rng(7)
    ses = []
    for _ in range(5):
        y, u = reference_b(rng, 1000)
        ses.append(np.sqrt(fir_covariance(y, u, estimate_fir(y, u, 81, method="white"))[0].sum()))
    assert MC_WHITE_SD[1000] / 2 < np.median(ses) < 2 * MC_WHITE_SD[1000]


def test_errors_name_the_parameter():
    u = np.random.default_rng(0).standard_normal(400)
    with pytest.raises(InvalidParameterError, match="method must be one of"):
        estimate_fir(u, u, 5, method="ls")
    with pytest.raises(InvalidParameterError, match="n_coef must be an integer >= 1, got 0"):
        estimate_fir(u, u, 0)
    with pytest.raises(InsufficientDataError, match="u: 400 samples, but 1 input"):
        estimate_fir(u, u, 200)
    with pytest.raises(InvalidParameterError, match="method='prewhiten' needs one input, got 2"):
        estimate_fir(u, np.stack([u, u[::-1]]), 5, method="prewhiten")
    with pytest.raises(InvalidParameterError, match="y: expected 400 samples"):
        estimate_fir(u[:300], u, 5)
    bad = u.copy()
    bad[3] = np.nan
    with pytest.raises(NonFiniteDataError, match="u: 1 non-finite"):
        estimate_fir(u, bad, 5)
    with pytest.raises(InvalidParameterError, match="y: expected shape"):
        estimate_fir(np.zeros((2, 2, 400)), u, 5)
    two = np.stack([u, np.roll(u, 7)])
    with pytest.raises(InvalidParameterError, match="fir_covariance: method 'white' is supported for one input, got 2"):
        fir_covariance(u, two, estimate_fir(u, two, 5, method="white"))
