"""``AssessmentConfig.arma_refit_iter``: a cap on the ARMA replicate refits (docs/validation.md#arma-replicate-refits)."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import lfilter

from cpa_stream.assess import bootstrap as bs
from cpa_stream.assess.bootstrap import AssessmentConfig
from cpa_stream.errors import InvalidParameterError


def _window(seed: int = 5, n: int = 300) -> np.ndarray:
    return lfilter([1.0, -0.3], [1.0, -1.0, 0.03], np.random.default_rng(seed).standard_normal(n + 800))[800:]


def test_arma_replicate_refits_can_be_capped():
    """``arma_refit_iter`` caps the replicates' refits only: the window's own fit, hence ξ̂, is unchanged."""
    y = _window(n=300)
    base = AssessmentConfig(reps=39, model="arma", arma_order=(2, 1), methods=("percentile",))
    a = bs.residual_bootstrap(y, delay_samples=2, config=base, seed=3)
    b = bs.residual_bootstrap(y, delay_samples=2, config=AssessmentConfig(
        reps=39, model="arma", arma_order=(2, 1), methods=("percentile",), arma_refit_iter=1), seed=3)
    assert a.estimate == b.estimate
    assert not np.array_equal(a.replicates["xi"], b.replicates["xi"])
    with pytest.raises(InvalidParameterError, match="arma_refit_iter"):
        AssessmentConfig(arma_refit_iter=0)


def test_the_default_caps_the_replicate_refits_and_none_runs_them_out():
    """The default is ``ARMA_REFIT_ITER`` (a k-step bootstrap); ``None`` iterates each refit to convergence.
    At N = 1000 both replicate sets lie close: the capped steps start from the window's own fit."""
    y = _window(n=1000)
    kw = dict(reps=39, model="arma", arma_order=(2, 1), methods=("percentile",))
    assert AssessmentConfig().arma_refit_iter == bs.ARMA_REFIT_ITER == 5
    capped = bs.residual_bootstrap(y, delay_samples=2, config=AssessmentConfig(**kw), seed=3)
    full = bs.residual_bootstrap(y, delay_samples=2, config=AssessmentConfig(**kw, arma_refit_iter=None), seed=3)
    five = bs.residual_bootstrap(y, delay_samples=2, config=AssessmentConfig(**kw, arma_refit_iter=5), seed=3)
    np.testing.assert_array_equal(capped.replicates["xi"], five.replicates["xi"])
    np.testing.assert_allclose(capped.replicates["xi"], full.replicates["xi"], rtol=0.02)
    assert not np.array_equal(capped.replicates["xi"], full.replicates["xi"])
