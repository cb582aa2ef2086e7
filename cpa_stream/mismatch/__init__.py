"""Model-plant mismatch detection: numerical core (docs/methods.md#mismatch-structure onwards).

Modules, one concept each:

* :mod:`.correlation` — FIR models by correlation analysis (Toeplitz, white-input
  shortcut, prewhitening) and their analytic covariance.
* :mod:`.sieve` — sieve bootstrap of FIR estimates (VAR on ``v̂``, joint row resampling).
* :mod:`.xcorr` — dither cross-correlations, portmanteau tests, flagged rows/columns/candidates.
* :mod:`.planner` — partial-control hold experiments (Results 3–4).
* :mod:`.closed_loop` — ``θ̂ = Π̂ Ω̂⁻¹`` from set-point dither, with its sieve bootstrap.
* :mod:`.siso` — gain from ``K_Π``, dead-time iteration, T3.14 model update, FOPDT time constant.

Pairs are 0-based ``(output, input)`` everywhere; thesis ``G21`` is ``(1, 0)``
(:func:`pair_label`).
"""
from __future__ import annotations

from cpa_stream.mismatch.closed_loop import (
    ClosedLoopThetaResult,
    closed_loop_theta,
    fir_matrix_inverse,
    fir_matrix_product,
)
from cpa_stream.mismatch.correlation import (
    FIREstimator,
    FIRFit,
    estimate_fir,
    fir_covariance,
    fir_response,
)
from cpa_stream.mismatch.planner import (
    CandidateState,
    HoldExperiment,
    apply_result,
    initial_state,
    plan_experiments,
)
from cpa_stream.mismatch.sieve import SieveFIRResult, sieve_bootstrap_fir
from cpa_stream.mismatch.siso import (
    DeadTimeResult,
    GainMismatchResult,
    ModelUpdateResult,
    TimeConstantResult,
    correct_time_constant,
    dead_time_from_data,
    estimate_gain_mismatch,
    gain_from_pi,
    iterate_dead_time,
    next_dead_time,
    update_model,
)
from cpa_stream.mismatch.xcorr import DitherXcorrResult, dither_xcorr, pair_label

__all__ = [
    "FIRFit", "FIREstimator", "estimate_fir", "fir_covariance", "fir_response",
    "SieveFIRResult", "sieve_bootstrap_fir",
    "DitherXcorrResult", "dither_xcorr", "pair_label",
    "HoldExperiment", "CandidateState", "initial_state", "plan_experiments", "apply_result",
    "ClosedLoopThetaResult", "closed_loop_theta", "fir_matrix_inverse", "fir_matrix_product",
    "GainMismatchResult", "gain_from_pi", "estimate_gain_mismatch", "DeadTimeResult", "next_dead_time",
    "iterate_dead_time", "dead_time_from_data", "ModelUpdateResult", "update_model",
    "TimeConstantResult", "correct_time_constant",
]
