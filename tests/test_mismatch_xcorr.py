"""Dither cross-correlations: family-wise false alarms under coloured disturbances, localisation, errors."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import signal, stats

from cpa_stream.errors import InsufficientDataError, InvalidParameterError
from cpa_stream.mismatch.xcorr import dither_xcorr, pair_label

N_SEEDS = 100


def _no_mismatch(rng, n=2000):
    """eps = v (θ = 0): strongly coloured ARMA(2,1) disturbance on 3 outputs; white dither on 3 inputs."""
    ud = rng.standard_normal((3, n))
    eps = signal.lfilter([1, 0.5], [1, -1.7, 0.75], 0.3 * rng.standard_normal((3, n)), axis=1)
    return eps, ud


def _false_alarm_rate(prewhiten, seed=5):
    rng = np.random.default_rng(seed)
    return np.mean([dither_xcorr(*_no_mismatch(rng), 50, prewhiten=prewhiten).flagged.any() for _ in range(N_SEEDS)])


@pytest.mark.slow
def test_family_wise_false_alarm_rate_at_or_below_nominal_with_coloured_disturbance():
    """100 seeded windows, 9 pairs each, L = 50, FWER 5% (Holm). Tolerance: binomial 3σ above 5% is 0.115."""
    assert _false_alarm_rate("both") <= 0.10


def test_raw_chi2_reference_over_rejects_when_eps_is_coloured():
    """The same data without prewhitening: lags of r are correlated (Bartlett) and χ²_{L+1} is wrong."""
    assert _false_alarm_rate("none") > 0.3


def test_portmanteau_statistic_is_n_times_sum_of_squares_when_not_prewhitened():
    rng = np.random.default_rng(1)
    eps, ud = rng.standard_normal((2, 1000)), rng.standard_normal((2, 1000))
    res = dither_xcorr(eps, ud, 20, prewhiten="none")
    np.testing.assert_allclose(res.q, 1000 * (res.r**2).sum(axis=-1))
    np.testing.assert_allclose(res.p_value, stats.chi2.sf(res.q, 21))
    assert res.band == pytest.approx(1.959964 / np.sqrt(1000), rel=1e-5)
    e0 = eps[0] - eps[0].mean()
    d1 = ud[1] - ud[1].mean()
    assert res.r[0, 1, 3] == pytest.approx(np.sum(e0[3:] * d1[:-3]) / 1000 / (e0.std() * d1.std()))


def _mismatch_g21_g22(rng, n=2000):
    """ε = (I+θQ)⁻¹θ u_d + v with θ21, θ22 ≠ 0 and a diagonal Q: rows 2 and columns 1, 2 carry the effect."""
    eps, ud = _no_mismatch(rng, n)
    th21 = signal.lfilter([0, 0, 0.15], [1, -0.8], ud[0])
    th22 = signal.lfilter([0, 0.1], [1, -0.7], ud[1])
    eps[1] += th21 + th22
    return eps, ud


def test_localises_row_2_and_columns_1_2():
    rng = np.random.default_rng(2)
    res = dither_xcorr(*_mismatch_g21_g22(rng), 50)
    assert res.rows == (1,) and res.columns == (0, 1)
    assert res.labels() == ["G21", "G22"]
    assert res.candidates == frozenset({(1, 0), (1, 1)})
    assert pair_label(2, 0) == "G31"


@pytest.mark.parametrize("method", ["holm", "bonferroni"])
def test_adjusted_p_values_equal_statsmodels(method):
    from statsmodels.stats.multitest import multipletests

    from cpa_stream.mismatch.xcorr import _adjust

    p = np.random.default_rng(4).uniform(0, 0.2, (3, 4)) ** 2
    p[0, 0] = p[1, 1]  # a tie
    np.testing.assert_allclose(_adjust(p, method).ravel(), multipletests(p.ravel(), method=method)[1], rtol=1e-12)


def test_holm_is_never_less_powerful_than_bonferroni():
    rng = np.random.default_rng(3)
    eps, ud = _mismatch_g21_g22(rng, 600)
    holm = dither_xcorr(eps, ud, 30, correction="holm")
    bonf = dither_xcorr(eps, ud, 30, correction="bonferroni")
    assert np.all(holm.p_adjusted <= bonf.p_adjusted + 1e-15)
    np.testing.assert_allclose(bonf.p_adjusted, np.minimum(9 * bonf.p_value, 1))


def test_constant_dither_column_is_left_out_of_the_family():
    rng = np.random.default_rng(6)
    eps, ud = _mismatch_g21_g22(rng)
    ud[2] = 0.0  # input 3 held: no dither
    res = dither_xcorr(eps, ud, 50)
    assert np.isnan(res.q[:, 2]).all() and not res.flagged[:, 2].any()
    full = dither_xcorr(eps, ud[:2], 50)
    np.testing.assert_allclose(res.p_adjusted[:, :2], full.p_adjusted)  # family of 6 pairs, not 9
    assert res.labels() == ["G21", "G22"]


def test_errors_name_the_parameter():
    rng = np.random.default_rng(0)
    eps, ud = rng.standard_normal((2, 500)), rng.standard_normal((2, 500))
    with pytest.raises(InvalidParameterError, match="correction must be 'holm' or 'bonferroni', got 'fdr'"):
        dither_xcorr(eps, ud, 10, correction="fdr")
    with pytest.raises(InvalidParameterError, match="prewhiten must be 'both', 'eps' or 'none', got True"):
        dither_xcorr(eps, ud, 10, prewhiten=True)
    with pytest.raises(InvalidParameterError, match=r"max_lag must be an integer in \[0, N/10\) = \[0, 50\), got 60"):
        dither_xcorr(eps, ud, 60)
    with pytest.raises(InvalidParameterError, match=r"level must be in \(0.5, 1\), got 0.05"):
        dither_xcorr(eps, ud, 10, level=0.05)
    with pytest.raises(InsufficientDataError, match="ud/eps: every dither is constant"):
        dither_xcorr(eps, np.zeros_like(ud), 10)
    with pytest.raises(InvalidParameterError, match="eps: expected 500 samples"):
        dither_xcorr(eps[:, :400], ud, 10)
