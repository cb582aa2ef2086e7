"""What the pipeline hands out, and the one window record every output shares.

:class:`WindowResult` is the typed outcome of one window, :class:`PipelineEvent`
the rest. :func:`window_record` turns a result into *the* window record of
``assess``/``replay``/``watch`` JSON, the results bus and the Rerun recording, so
they cannot drift apart; :func:`loop_record` groups a loop's records. A window
that was not assessed (gaps, bad samples, a failed fit) keeps its place with
``harris`` and ``settling_time`` null and the reason in ``flags``: marked, never faked.
JSON has no NaN or infinity: :func:`json_safe` writes them as null, in this one place.
"""
from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from cpa_stream.assess.stationarity import StationarityResult

__all__ = ["WindowResult", "PipelineEvent", "EventKind", "window_record", "loop_record", "refusal", "json_safe"]

EventKind = Literal[
    "unknown_topic", "bad_message", "late", "duplicate", "gap", "bad_samples", "resync",
    "incomplete_window", "coalesced", "assess_error", "non_stationary", "window_dropped",
]


def json_safe(x: Any) -> Any:
    """A JSON-safe copy: NaN / ±inf → None, numpy scalars and arrays → Python (nested).

    Examples
    --------
    >>> json_safe({"xi": np.float64("nan"), "ci": np.array([1.0, np.inf]), "n": np.int64(3)})
    {'xi': None, 'ci': [1.0, None], 'n': 3}
    """
    if isinstance(x, Mapping):
        return {str(k): json_safe(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [json_safe(v) for v in x]
    if isinstance(x, np.ndarray):
        return json_safe(x.tolist())
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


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
    assessed_on : {"pv", "error"} or None
        The signal the indices were computed on (the PV ``y`` or the control error ``r − y``).
    service_factor : float or None
        Share of the window's samples in a controlling mode (when the loop has a ``mode`` signal).
    diagnosis : dict or None
        The window's diagnosis (:meth:`cpa_stream.diagnostics.diagnosis.LoopDiagnosis.to_dict`).
    receive_time_ns : int or None
        Wall-clock receive time (ns since the Unix epoch) of the message that completed the
        window, where the source has one (a live bus, a recorded log); not part of the window
        record, which depends on the data only.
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
    assessed_on: str | None = None
    service_factor: float | None = None
    diagnosis: dict[str, Any] | None = None
    receive_time_ns: int | None = None

    @property
    def refusal(self) -> str | None:
        """Why a complete window has no assessment (a failed fit, a dead tag, manual mode …), or None."""
        return refusal({"complete": self.complete, "error": self.error, "flags": list(self.flags),
                        "harris": None if self.assessment is None else True})

    @property
    def stationary(self) -> bool | None:
        return None if self.stationarity is None else self.stationarity.stationary

    def to_dict(self, *, assessment: bool = True) -> dict[str, Any]:
        """JSON-ready facts of the result; ``assessment`` its own record when present (``assessment=False``
        leaves it None, for a caller that already encoded it with :func:`window_record`)."""
        out: dict[str, Any] = {
            "loop": self.loop, "kind": self.kind, "window": self.window, "start_index": self.start_index,
            "n": self.n, "start_s": self.start_s, "end_s": self.end_s, "seed": self.seed,
            "complete": self.complete, "invalid": self.invalid, "stationary": self.stationary,
            "stationarity": None if self.stationarity is None else self.stationarity.to_dict(),
            "differenced": self.differenced,
            "point": None if self.point is None else {k: _num(v) if k != "order" else v
                                                       for k, v in self.point.items()},
            "assessment": self.assessment.to_dict() if assessment and hasattr(self.assessment, "to_dict") else None,
            "flags": list(self.flags), "error": self.error, "assessed_on": self.assessed_on,
            "service_factor": self.service_factor, "diagnosis": self.diagnosis,
        }
        if self.xcorr is not None:
            x = self.xcorr
            out["xcorr"] = {"inputs": list(self.xcorr_inputs), "band": _num(x.band),
                            "r": np.asarray(x.r).tolist(), "p_adjusted": np.asarray(x.p_adjusted).tolist(),
                            "flagged": np.asarray(x.flagged).tolist(), "max_lag": x.max_lag}
        return out


def window_record(result: WindowResult) -> dict[str, Any]:
    """The window record of one result (``docs/formats.md#window-record``).

    The assessment's own record (``harris``, ``settling_time``, ``order``, ``model``, …)
    with the pipeline's facts: ``window``, ``start_index``, ``start_s``, ``end_s``,
    ``n``, ``complete``, ``seed``, ``stationary``, the online ``point`` estimate, ``error``,
    and the pipeline's flags before the assessment's (a failure adds ``not assessed: …``).
    A record carries one ξ: the assessment's; the online point estimate's ξ and η
    appear only in a window that has no assessment.

    Examples
    --------
    >>> r = WindowResult(loop="L", kind="loop", window=0, start_index=0, n=10, start_s=0.0, end_s=9.0,
    ...                  seed=1, complete=False, flags=("incomplete window (y: 2 gap): not assessed",))
    >>> rec = window_record(r)
    >>> rec["harris"] is None, rec["flags"]
    (True, ['incomplete window (y: 2 gap): not assessed'])
    """
    assessed = result.assessment.to_dict() if hasattr(result.assessment, "to_dict") else None
    rec: dict[str, Any] = {
        "start_s": result.start_s, "end_s": result.end_s, "n": result.n, "stationary": result.stationary,
        "order": None if result.point is None else result.point.get("order"), "harris": None, "settling_time": None,
    }
    if assessed is not None:
        rec.update(assessed)
        rec["start_s"], rec["end_s"], rec["n"] = result.start_s, result.end_s, result.n
        if result.stationary is not None:
            rec["stationary"] = result.stationary
    flags = list(result.flags) + [f for f in (assessed or {}).get("flags", []) if f not in result.flags]
    if result.error:
        flags.append(f"not assessed: {result.error}")
    point = None if result.point is None else {
        k: (int(v) if k == "order" and v is not None else v) for k, v in result.point.items()
        if assessed is None or k not in ("xi", "eta")}   # one ξ per record: the assessment's, when there is one
    rec.update(flags=flags, window=result.window, start_index=result.start_index, complete=result.complete,
               seed=result.seed, point=point, error=result.error, assessed_on=result.assessed_on,
               service_factor=result.service_factor, diagnosis=result.diagnosis)
    return json_safe(rec)


def loop_record(loop: str, results: Iterable[WindowResult]) -> dict[str, Any]:
    """``{"loop": loop, "windows": [window record, …]}`` in window order."""
    return {"loop": loop, "windows": [window_record(r) for r in sorted(results, key=lambda r: r.window)]}



def refusal(rec: Mapping[str, Any]) -> str | None:
    """Why a complete window record has no assessment: its error, or its ``not assessed: …`` flag; else None.

    >>> refusal({"complete": True, "harris": None, "error": None, "flags": ["not assessed: constant signal (dead tag?)"]})
    'not assessed: constant signal (dead tag?)'
    >>> refusal({"complete": False, "harris": None, "flags": ["incomplete window (y: 2 gap): not assessed"]}) is None
    True
    """
    if not rec.get("complete", True) or rec.get("harris"):
        return None
    if rec.get("error"):
        return str(rec["error"])
    return next((f for f in rec.get("flags") or () if str(f).startswith("not assessed:")), None)
