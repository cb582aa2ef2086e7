"""Monte Carlo validation of the interval methods (docs/methods.md#monte-carlo-validation): pure numerical core, no I/O.

* :mod:`.truth` — exact ξ, τ_s of a scenario and the AR(p) pseudo-true values;
* :mod:`.aggregate` — sampling distribution and per-method coverage summaries;
* :mod:`.windows` — one Monte Carlo window's bootstrap and analytic intervals;
* :mod:`.coverage` — the coverage study (chunked, resumable through a caller's store);
* :mod:`.order` — the model-order study (fixed vs AIC order, ARMA).

``cpa-stream validate coverage|order`` (:mod:`cpa_stream.cli.validate`) is the
command line; ``benchmarks/validation_full.py`` runs the full study behind
``docs/validation.md``.
"""
from __future__ import annotations

from cpa_stream.validation.aggregate import (
    MethodCoverage,
    SamplingDistribution,
    method_coverage,
    sampling_distribution,
)
from cpa_stream.validation.coverage import (
    ChunkStore,
    CoverageAtN,
    CoverageStudyConfig,
    CoverageStudyResult,
    coverage_study,
    simulate_windows,
    summarise_windows,
)
from cpa_stream.validation.order import OrderAtN, OrderStudyResult, order_study
from cpa_stream.validation.truth import ScenarioTruth, closed_loop_polynomials, scenario_truth
from cpa_stream.validation.windows import (
    ANALYTIC_METHODS,
    BOOTSTRAP_METHODS,
    WindowRecord,
    assess_mc_window,
)

__all__ = [
    "MethodCoverage", "SamplingDistribution", "method_coverage", "sampling_distribution",
    "ChunkStore", "CoverageAtN", "CoverageStudyConfig", "CoverageStudyResult", "coverage_study",
    "simulate_windows", "summarise_windows", "OrderAtN", "OrderStudyResult", "order_study",
    "ScenarioTruth", "closed_loop_polynomials", "scenario_truth",
    "ANALYTIC_METHODS", "BOOTSTRAP_METHODS", "WindowRecord", "assess_mc_window",
]
