"""What the pipeline hands out: one :class:`WindowResult` per window, :class:`PipelineEvent` s for the rest."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from .stationarity import StationarityResult

__all__ = ["WindowResult", "PipelineEvent", "EventKind"]

EventKind = Literal[
    "unknown_topic", "bad_message", "late", "duplicate", "gap", "bad_samples", "resync",
    "incomplete_window", "coalesced", "assess_error", "non_stationary", "window_dropped",
]


def _num(x):
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


@dataclass(frozen=True)
class PipelineEvent:
    """Something the user should see (the ``events`` log, docs/formats.md#rerun-recording): a skip, a flag, an error.

    Attributes
    ----------
    kind : str
        One of :data:`EventKind`.
    loop : str or None
        The loop / group, None for bus-level events (unknown topic, bad message).
    message : str
        One human-readable line.
    data : dict
        Counts, window indices, the topic, ….
    """

    kind: str
    loop: str | None
    message: str
    data: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "loop": self.loop, "message": self.message, **self.data}


@dataclass(frozen=True, eq=False)
class WindowResult:
    """The outcome of one window of one loop or group.

    Attributes
    ----------
    loop : str
    kind : {"loop", "group"}
    window : int
        Window number ``w`` (covers grid ``[w·H, w·H + N)``).
    start_index, n : int
    start_s, end_s : float
    seed : int
        The bootstrap seed, from (base seed, loop, start index) only.
    complete : bool
        False when a required signal has gaps / bad / non-finite rows: then nothing
        was assessed and ``stationarity``, ``assessment`` are None.
    invalid : dict
        Per role, counts of invalid rows.
    stationarity : StationarityResult or None
    differenced : int
        Differences applied before the assessment.
    point : dict or None
        Incremental AR point estimate: ``order``, ``sigma2``, ``xi``, ``eta``.
    assessment : object or None
        What the ``assess`` callable returned (a ``WindowAssessment`` by default).
    xcorr : object or None
        ``DitherXcorrResult`` of ε against the dither(s), when configured.
    xcorr_inputs : tuple of str
        Roles of the dither rows of ``xcorr``.
    flags : tuple of str
    error : str or None
        Why the assessment failed, when it did.
    """

    loop: str
    kind: str
    window: int
    start_index: int
    n: int
    start_s: float
    end_s: float
    seed: int
    complete: bool
    invalid: dict[str, dict[str, int]] = field(default_factory=dict)
    stationarity: StationarityResult | None = None
    differenced: int = 0
    point: dict[str, Any] | None = None
    assessment: Any = None
    xcorr: Any = None
    xcorr_inputs: tuple[str, ...] = ()
    flags: tuple[str, ...] = ()
    error: str | None = None

    @property
    def stationary(self) -> bool | None:
        return None if self.stationarity is None else self.stationarity.stationary

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record; ``assessment`` is the window record when present (docs/formats.md#results-on-the-bus)."""
        out: dict[str, Any] = {
            "loop": self.loop, "kind": self.kind, "window": self.window, "start_index": self.start_index,
            "n": self.n, "start_s": self.start_s, "end_s": self.end_s, "seed": self.seed,
            "complete": self.complete, "invalid": self.invalid, "stationary": self.stationary,
            "stationarity": None if self.stationarity is None else self.stationarity.to_dict(),
            "differenced": self.differenced,
            "point": None if self.point is None else {k: _num(v) if k != "order" else v
                                                       for k, v in self.point.items()},
            "assessment": self.assessment.to_dict() if hasattr(self.assessment, "to_dict") else None,
            "flags": list(self.flags), "error": self.error,
        }
        if self.xcorr is not None:
            x = self.xcorr
            out["xcorr"] = {"inputs": list(self.xcorr_inputs), "band": _num(x.band),
                            "r": np.asarray(x.r).tolist(), "p_adjusted": np.asarray(x.p_adjusted).tolist(),
                            "flagged": np.asarray(x.flagged).tolist(), "max_lag": x.max_lag}
        return out
