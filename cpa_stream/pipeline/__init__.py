"""Streaming pipeline: alignment → windows (+ incremental AR) → stationarity → scheduled assessment.

Pure (no zenoh / mcap / rerun); adapters feed :class:`Pipeline` with ``(topic, samples)``.
"""
from __future__ import annotations

from .alignment import AlignedBlock, LoopAligner
from .engine import Pipeline
from .incremental_ar import IncrementalAR, IncrementalARFit
from .jobs import default_assess, window_seed
from .records import PipelineEvent, WindowResult
from .scheduler import AssessmentScheduler
from .stationarity import StationarityResult, check_stationarity
from .window import SlidingWindows, WindowSnapshot

__all__ = [
    "Pipeline", "LoopAligner", "AlignedBlock", "SlidingWindows", "WindowSnapshot", "IncrementalAR",
    "IncrementalARFit", "AssessmentScheduler", "StationarityResult", "check_stationarity", "WindowResult",
    "PipelineEvent", "default_assess", "window_seed",
]
