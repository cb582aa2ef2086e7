"""Streaming pipeline: alignment → windows (+ incremental AR) → stationarity → scheduled assessment.

Pure (no zenoh / mcap / rerun); adapters feed :class:`Pipeline` with ``(topic, samples)``.
"""
from __future__ import annotations

from cpa_stream.stream.alignment import AlignedBlock, LoopAligner
from cpa_stream.stream.engine import Pipeline
from cpa_stream.models.incremental_ar import IncrementalAR, IncrementalARFit
from cpa_stream.stream.jobs import default_assess, window_seed
from cpa_stream.stream.records import PipelineEvent, WindowResult
from cpa_stream.stream.scheduler import AssessmentScheduler
from cpa_stream.assess.stationarity import StationarityResult, check_stationarity
from cpa_stream.stream.window import SlidingWindows, WindowSnapshot

__all__ = [
    "Pipeline", "LoopAligner", "AlignedBlock", "SlidingWindows", "WindowSnapshot", "IncrementalAR",
    "IncrementalARFit", "AssessmentScheduler", "StationarityResult", "check_stationarity", "WindowResult",
    "PipelineEvent", "default_assess", "window_seed",
]
