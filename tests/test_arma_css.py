"""The compiled CSS refinement (cpa_stream.models.arma_css) against the numpy reference (arma.refine on css_objective).

The two run the same Levenberg–Marquardt iteration, so on well-conditioned fits they
agree to rounding. On the over-parameterised ARMA(5, 5) a row whose iteration is cut
by ``max_iter`` (or crawls along a flat valley) may end at another point of the valley
after rounding-level differences: the objective then agrees to ~1e-4 and ξ to ~1e-4
relative; the median row agrees to ~1e-12.
"""
from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import lfilter

from cpa_stream.models.lagpoly import step_up
from cpa_stream.models import arma as arma_mod
from cpa_stream.models.arma import fit_arma
from cpa_stream.models.arma_css import _CHUNK, _block_pass, refine_css
from cpa_stream.assess.indices import harris_index


def _series(ar, ma, rows, n, seed):
    e = np.random.default_rng(seed).standard_normal((rows, n + 300))
    y = lfilter(ma, ar, e, axis=1)[:, 300:]
    return y - y.mean(axis=1, keepdims=True)


def _reference(x, h, p, q, theta, max_iter=50, tol=1e-8):
    return arma_mod.refine(arma_mod.css_objective(x, h, p), theta.copy(), p, max_iter, tol)


@pytest.mark.parametrize(("p", "q", "h"), [(5, 5, 5), (2, 1, 2), (0, 2, 0), (3, 0, 3), (1, 3, 1), (4, 2, 9)],
                         ids=["arma55", "arma21", "ma2", "ar3", "arma13", "arma42-h9"])
def test_block_pass_equals_the_numpy_pass(p, q, h):
    """Residuals, J Jᵀ (assembled from lag products) and J a at random stationary, invertible θ."""
    rng = np.random.default_rng(p * 10 + q)
    x = rng.standard_normal((7, 300))
    x -= x.mean(axis=1, keepdims=True)
    kap = np.c_[rng.uniform(-0.9, 0.9, (7, p)), rng.uniform(-0.999, 0.999, (7, q))]
    theta = np.c_[step_up(kap[:, :p])[:, 1:], step_up(kap[:, p:])[:, 1:]]
    r0, g0, d0 = arma_mod.css_objective(x, h, p)(np.arange(7), *arma_mod._split(theta, p))
    ring = 1 << max(q, 1).bit_length()
    ssr, gram, grad, resid = np.empty(7), np.empty((7, p + q, p + q)), np.empty((7, p + q)), np.empty((7, 300 - h))
    _block_pass(np.ascontiguousarray(x.T), h, p, q, np.arange(7), theta, ssr, gram, grad, resid, True,
                np.empty((300, _CHUNK)), np.empty((4, ring, _CHUNK)))
    np.testing.assert_allclose(resid, r0, rtol=0, atol=1e-12 * np.abs(r0).max())
    np.testing.assert_allclose(ssr, np.sum(r0**2, axis=1), rtol=1e-13)
    np.testing.assert_allclose(gram, g0, rtol=0, atol=1e-13 * np.abs(g0).max())
    np.testing.assert_allclose(grad, d0, rtol=0, atol=1e-13 * np.abs(d0).max())


@pytest.mark.parametrize(("ar", "ma"), [([1, -0.6], [1, 0.4]), ([1, -1.0, 0.5], [1, -0.3]), ([1], [1, 0.5, -0.3])],
                         ids=["arma11", "arma21", "ma2"])
def test_well_conditioned_fits_equal_the_reference(ar, ma):
    p, q = len(ar) - 1, len(ma) - 1
    x = _series(ar, ma, 40, 500, seed=1)
    theta0 = arma_mod._start_params(x, p, q, None)
    th, resid, conv, n_iter = refine_css(x, p, p, q, theta0, 50, 1e-8, arma_mod._kappa_bound(p, p + q))
    th0, resid0, conv0, n_iter0 = _reference(x, p, p, q, theta0)
    np.testing.assert_allclose(th, th0, atol=1e-10)
    np.testing.assert_allclose(resid, resid0, atol=1e-9)
    np.testing.assert_array_equal(conv, conv0)
    assert n_iter == n_iter0


@pytest.mark.slow   # a thousand ARMA(5,5) refits and the numpy reference
def test_bootstrap_refits_of_the_worked_example_match_the_reference():
    """Warm-started ARMA(5,5) refits of replicates, as the bootstrap runs them: same objective and ξ."""
    ctrl_den = np.array([0.33, -0.1, 0.0, 0.0, -0.23])
    num = np.convolve([1, -0.4], ctrl_den)
    den = np.convolve([1, -0.67], ctrl_den) + np.r_[0, 0, 0, 0, 0.33 * 0.7, -0.33 * 0.47]
    a = np.random.default_rng(40).normal(0.0, 0.6, (30, 1500))
    y = lfilter(num / num[0], den / den[0], a, axis=1)[:, 500:]
    x = y - y.mean(axis=1, keepdims=True)
    point = fit_arma(y[0], 5, 5)
    theta0 = arma_mod._start_params(x, 5, 5, point)
    th, resid, conv, _ = refine_css(x, 5, 5, 5, theta0, 50, 1e-8, arma_mod._kappa_bound(5, 10))
    th0, resid0, conv0, _ = _reference(x, 5, 5, 5, theta0)
    s, s0 = np.sum(resid**2, axis=1), np.sum(resid0**2, axis=1)
    xi = harris_index(*arma_mod._split(th, 5), 4)
    xi0 = harris_index(*arma_mod._split(th0, 5), 4)
    assert np.median(np.abs(s / s0 - 1)) < 1e-10 and np.abs(s / s0 - 1).max() < 1e-3
    assert np.median(np.abs(xi / xi0 - 1)) < 1e-8 and np.abs(xi / xi0 - 1).max() < 1e-3
    assert abs(conv.mean() - conv0.mean()) <= 0.05


def test_fit_arma_uses_the_compiled_refinement():
    x = _series([1, -0.6], [1, 0.4], 3, 400, seed=2)
    fit = fit_arma(x, 1, 1, demean=False)
    theta0 = arma_mod._start_params(x, 1, 1, None)
    th, resid, _, _ = refine_css(x, 1, 1, 1, theta0, 50, 1e-8, arma_mod._kappa_bound(1, 2))
    np.testing.assert_array_equal(fit.resid, resid)
    np.testing.assert_array_equal(np.c_[fit.ar[:, 1:], fit.ma[:, 1:]], th)
