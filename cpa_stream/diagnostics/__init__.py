"""Loop diagnostics beside the Harris index (numerical core: arrays in, frozen results out, no I/O).

* :mod:`.validity` — is the window fit to assess (frozen tag, compression,
  saturation, spikes, time stamps)?
* :mod:`.oscillation` — regular oscillations and their period; plant-wide grouping.
* :mod:`.stiction` — valve stiction by independent methods.
* :mod:`.stiction_size` — the valve's (S, J) by a Hammerstein fit (Jelali 2008).
* :mod:`.deadtime` — dead time from OP→PV data; sensitivity of ξ to the horizon.
* :mod:`.diagnosis` — one ordered list of findings with recommendations per loop.

Methods and papers: ``docs/diagnostics.md``.
"""
from __future__ import annotations

from cpa_stream.diagnostics.deadtime import DeadTimeResult, HarrisSensitivity, estimate_dead_time, harris_sensitivity
from cpa_stream.diagnostics.diagnosis import DiagnosisItem, LoopDiagnosis, diagnose_loop, diagnose_plant, diagnose_window
from cpa_stream.diagnostics.oscillation import (HagglundResult, OscillationResult, PeriodGroup, detect_oscillation, detect_oscillations,
                          group_by_period, hagglund_oscillation)
from cpa_stream.diagnostics.stiction import MethodResult, StictionResult, detect_stiction
from cpa_stream.diagnostics.stiction_size import StictionSizeFit, fit_stiction_size
from cpa_stream.assess.validity import Finding, ValidityResult, check_validity

__all__ = [
    "check_validity", "ValidityResult", "Finding",
    "detect_oscillation", "detect_oscillations", "group_by_period", "hagglund_oscillation",
    "OscillationResult", "HagglundResult", "PeriodGroup",
    "detect_stiction", "StictionResult", "MethodResult", "fit_stiction_size", "StictionSizeFit",
    "estimate_dead_time", "harris_sensitivity", "DeadTimeResult", "HarrisSensitivity",
    "diagnose_loop", "diagnose_window", "diagnose_plant", "LoopDiagnosis", "DiagnosisItem",
]
