"""The model-plant mismatch workflow (docs/methods.md#mismatch-workflow): find → name → add → show the gap shrink.

Pure numerical core (arrays and model files in, frozen results out). Modules:

* :mod:`.data` — measured signals, ``eps = y − Ĝu``, the estimation / held-out split;
* :mod:`.theta` — ``θ̂ = Π̂Ω̂⁻¹`` (instrumental-variable form) with a block bootstrap of the whole closed loop;
* :mod:`.find` — dither correlations (rows) + ``θ̂`` bands (pairs) → mismatched / ambiguous pairs, hold experiments;
* :mod:`.name` — the fixed effect vocabulary, estimates with intervals (:mod:`.element_fit`: continuous
  gain / time constant / fractional dead time on the exact discretisation);
* :mod:`.nonlinear` — valve dead band / stiction as a finding of its own;
* :mod:`.correct` — the corrected model, effects composed over rounds;
* :mod:`.shrink` — before/after on held-out data;
* :mod:`.run` — the loop; :mod:`.results` — result types;
* :mod:`.loop`, :mod:`.cases` — simulating model files, hidden-effect test cases;
* :mod:`.panel` — the hidden-effect panel on its own sample-by-sample simulator (valves, dither-seeing DMC).
"""
from __future__ import annotations

from cpa_stream.mismatch.workflow.data import WorkflowData, prediction_error
from cpa_stream.mismatch.workflow.find import find_mismatch
from cpa_stream.mismatch.workflow.name import ElementFit, fit_element, name_pair
from cpa_stream.mismatch.workflow.results import (
    EFFECTS,
    Effect,
    Finding,
    FindResult,
    GapResult,
    GapStats,
    IterationResult,
    PairEvidence,
    WorkflowResult,
)
from cpa_stream.mismatch.workflow.run import auto_n_coef, run_workflow
from cpa_stream.mismatch.workflow.theta import ThetaFit, estimate_theta

__all__ = [
    "WorkflowData", "prediction_error", "find_mismatch", "ElementFit", "fit_element", "name_pair",
    "EFFECTS", "Effect", "Finding", "FindResult", "GapResult", "GapStats", "IterationResult", "PairEvidence",
    "WorkflowResult", "auto_n_coef", "run_workflow", "ThetaFit", "estimate_theta",
]
