"""Streaming pipeline: alignment → windows (+ incremental AR) → stationarity → scheduled assessment.

Pure (no zenoh / mcap / rerun); adapters feed :class:`Pipeline` with ``(topic, samples)``.
The names below are loaded on first use, so that importing a light module of this
package (:mod:`.shutdown`, :mod:`.sharding`) does not load the numerical stack.
"""
from __future__ import annotations

import importlib

#: exported name -> the module that defines it
_EXPORTS = {
    "Pipeline": "cpa_stream.stream.engine",
    "LoopAligner": "cpa_stream.stream.alignment",
    "AlignedBlock": "cpa_stream.stream.alignment",
    "SlidingWindows": "cpa_stream.stream.window",
    "WindowSnapshot": "cpa_stream.stream.window",
    "AssessmentScheduler": "cpa_stream.stream.scheduler",
    "WindowResult": "cpa_stream.stream.records",
    "PipelineEvent": "cpa_stream.stream.records",
    "default_assess": "cpa_stream.stream.jobs",
    "window_seed": "cpa_stream.stream.jobs",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
