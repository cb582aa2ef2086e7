"""Indices of the exact worked example (docs/methods.md#worked-example)."""
from __future__ import annotations

import numpy as np
import pytest
from statsmodels.tsa.arima_process import arma_acovf

from cpa_stream.errors import InvalidParameterError
from cpa_stream.models.lagpoly import is_stable
from cpa_stream.assess.indices import (
    harris_index,
    impulse_response,
    settling_time,
    sum_psi_squared,
)


@pytest.fixture
def worked_example():
    ctrl_den = np.array([0.33, -0.1, 0.0, 0.0, -0.23])
    num = np.convolve([1, -0.4], ctrl_den)
    den = np.convolve([1, -0.67], ctrl_den) + np.r_[0, 0, 0, 0, 0.33 * 0.7, -0.33 * 0.47]
    return den / den[0], num / num[0]


def test_impulse_response_matches_reference(worked_example):
    ar, ma = worked_example
    ref = [1, 0.27, 0.1809, 0.121203, -0.61879399, -0.34571319, -0.21048547, -0.13443759]
    np.testing.assert_allclose(impulse_response(ar, ma, 8), ref, atol=5e-9)


def test_sum_psi_squared_is_exact(worked_example):
    ar, ma = worked_example
    assert sum_psi_squared(ar, ma) == pytest.approx(1.698485, abs=1e-6)
    assert sum_psi_squared(ar, ma) == pytest.approx(arma_acovf(ar, ma, 1)[0], rel=1e-12)


def test_harris_and_settling(worked_example):
    ar, ma = worked_example
    assert harris_index(ar, ma, delay_samples=4) == pytest.approx(1.516078, abs=1e-6)
    assert settling_time(ar, ma, threshold=0.3) == 6


def test_batched_equals_single(worked_example):
    ar, ma = worked_example
    ars = np.stack([ar, ar * np.r_[1, 0.9 ** np.arange(1, len(ar))]])
    mas = np.stack([ma, ma])
    xi = harris_index(ars, mas, delay_samples=4)
    assert xi.shape == (2,)
    assert xi[0] == pytest.approx(harris_index(ar, ma, 4))
    assert xi[1] == pytest.approx(harris_index(ars[1], ma, 4))


def test_pure_ar_closed_form():
    phi = 0.8
    assert sum_psi_squared([1, -phi]) == pytest.approx(1 / (1 - phi**2))
    assert harris_index([1, -phi], delay_samples=2) == pytest.approx(1 / (1 - phi**2) / (1 + phi**2))


def test_unstable_model_is_inf_and_flagged():
    assert not is_stable([1, -1.1])
    assert np.isinf(sum_psi_squared([1, -1.1]))
    assert settling_time([1, -1.1]) == -1


def test_settling_beyond_limit_is_flagged():
    # |ψ_i| = 0.999^i stays above 0.3 for ~1200 lags
    assert settling_time([1, -0.999], threshold=0.3) == -1


@pytest.mark.parametrize("bad", [0, -1, 2.5])
def test_delay_must_be_positive_integer(bad):
    with pytest.raises(InvalidParameterError, match="delay_samples"):
        harris_index([1, -0.5], delay_samples=bad)


def test_non_monic_polynomial_rejected():
    with pytest.raises(InvalidParameterError, match="lag-0 coefficient must be 1"):
        sum_psi_squared([2.0, -0.5])


def _random_stable(rng, bsz, p):
    roots = rng.uniform(0.1, 0.97, (bsz, p)) * np.exp(1j * rng.uniform(0, np.pi, (bsz, p)))
    roots[:, 1::2] = np.conj(roots[:, ::2][:, : roots[:, 1::2].shape[1]])  # conjugate pairs
    return np.real(np.array([np.poly(r) for r in roots]))


def test_reflection_stability_agrees_with_roots():
    rng = np.random.default_rng(1)
    polys = np.concatenate([_random_stable(rng, 50, 6), _random_stable(rng, 50, 6) * np.r_[1, 1.3 ** np.arange(1, 7)]])
    by_roots = np.array([np.abs(np.roots(a)).max() < 1 for a in polys])
    np.testing.assert_array_equal(is_stable(polys), by_roots)
    assert by_roots.any() and not by_roots.all()
    assert not is_stable([1, -0.95], margin=0.1) and is_stable([1, -0.85], margin=0.1)


def test_fused_indices_equal_separate_functions(worked_example):
    from cpa_stream.assess.indices import closed_loop_indices

    rng = np.random.default_rng(2)
    ar = _random_stable(rng, 40, 5)
    ma = np.concatenate([np.ones((40, 1)), rng.uniform(-0.5, 0.5, (40, 3))], axis=1)
    for m in (None, ma):
        res = closed_loop_indices(ar, m, delay_samples=3, threshold=0.2)
        np.testing.assert_allclose(res.xi, harris_index(ar, m, delay_samples=3), rtol=1e-12)
        np.testing.assert_array_equal(res.settling_time, settling_time(ar, m, threshold=0.2))
        # against a brute-force long truncation
        psi = impulse_response(ar, m, 3000)
        np.testing.assert_allclose(res.sum_psi_squared, np.sum(psi**2, axis=1), rtol=1e-10)
        last = np.array([np.nonzero(row**2 > 0.04)[0].max() + 1 if (row**2 > 0.04).any() else 0 for row in psi])
        np.testing.assert_array_equal(res.settling_time, np.where(last <= 300, last, -1))
    single = closed_loop_indices(*worked_example, delay_samples=4)
    assert float(single.xi) == pytest.approx(1.516078, abs=1e-6) and int(single.settling_time) == 6
