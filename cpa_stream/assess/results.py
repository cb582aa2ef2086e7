"""Result records of one assessment window and their JSON form (docs/formats.md#window-record).

:class:`IndexEstimate` holds one index with its bootstrap summary;
:class:`WindowAssessment` one window. ``to_dict()`` gives exactly the
``assess`` window shape, plus optional extra keys (``model``, ``flags``,
``diagnostics``, and per index ``value``, ``level``, ``bias_negligible``,
``bias_corrected``; η's own summary under ``harris.eta_estimate``).

JSON safety: a NaN or infinite number (an interval that could not be formed, an
index of an unstable model) is written as ``null``; ``from_dict`` reads ``null``
back as NaN, so ``from_dict(to_dict(w)) == w`` up to NaN identity.

Examples
--------
>>> est = IndexEstimate(1.5, 0.01, 0.05, True, 1.49, {"normal": (1.4, 1.6)}, 0.95)
>>> est.to_dict()["ci"]
{'normal': [1.4, 1.6]}
>>> IndexEstimate.from_dict(est.to_dict()) == est
True
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from cpa_stream.assess.recommended import recommended_method
from cpa_stream.errors import PayloadError

__all__ = ["IndexEstimate", "WindowAssessment", "json_number"]


def json_number(x: float | int | None) -> float | int | None:
    """``x`` as a JSON-safe number: NaN / ±inf / None become ``None``."""
    if x is None:
        return None
    if isinstance(x, bool):
        return x
    if isinstance(x, int):
        return x
    x = float(x)
    return x if math.isfinite(x) else None


def _num(x) -> float:
    return math.nan if x is None else float(x)


def _require(d: dict, keys: tuple[str, ...], where: str) -> None:
    if not isinstance(d, dict):
        raise PayloadError(f"{where}: expected a JSON object, got {type(d).__name__}")
    missing = [k for k in keys if k not in d]
    if missing:
        raise PayloadError(f"{where}: missing key(s) {missing}; present: {sorted(d)}")


def _same(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or a == b


@dataclass(frozen=True, eq=False)
class IndexEstimate:
    """One index with its bootstrap summary (docs/methods.md#bias-and-standard-error).

    Attributes
    ----------
    value : float
        Point estimate ``Φ̂`` from the window's fitted model.
    bias : float
        ``mean(Φ̂*) − Φ̂`` (T2.13).
    se : float
        Sample standard deviation of ``Φ̂*`` (T2.15).
    bias_negligible : bool
        ``|bias| < 0.25 se``.
    bias_corrected : float
        ``2Φ̂ − mean(Φ̂*)`` (T2.14).
    ci : dict[str, tuple[float, float]]
        Interval ``(lo, hi)`` per method name (see :mod:`cpa_stream.assess.intervals`).
    level : float
        Confidence level ``1 − α``.
    """

    value: float
    bias: float
    se: float
    bias_negligible: bool
    bias_corrected: float
    ci: dict[str, tuple[float, float]]
    level: float

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, IndexEstimate):
            return NotImplemented
        nums = ("value", "bias", "se", "bias_corrected", "level")
        if not all(_same(getattr(self, k), getattr(other, k)) for k in nums):
            return False
        if self.bias_negligible != other.bias_negligible or set(self.ci) != set(other.ci):
            return False
        return all(_same(a, b) for m in self.ci for a, b in zip(self.ci[m], other.ci[m]))

    def to_dict(self) -> dict[str, Any]:
        """JSON-safe dict: ``value, bias, se, ci, level, bias_negligible, bias_corrected``."""
        return {
            "value": json_number(self.value),
            "bias": json_number(self.bias),
            "se": json_number(self.se),
            "ci": {m: [json_number(lo), json_number(hi)] for m, (lo, hi) in self.ci.items()},
            "level": json_number(self.level),
            "bias_negligible": bool(self.bias_negligible),
            "bias_corrected": json_number(self.bias_corrected),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any], *, value_key: str = "value") -> IndexEstimate:
        """Inverse of :meth:`to_dict`; optional keys missing from ``d`` read as NaN / False."""
        _require(d, (value_key, "bias", "se", "ci"), "index estimate")
        ci = {}
        for m, pair in d["ci"].items():
            if not (isinstance(pair, (list, tuple)) and len(pair) == 2):
                raise PayloadError(f"index estimate: ci[{m!r}] must be [lo, hi], got {pair!r}")
            ci[m] = (_num(pair[0]), _num(pair[1]))
        return cls(
            value=_num(d[value_key]),
            bias=_num(d["bias"]),
            se=_num(d["se"]),
            bias_negligible=bool(d.get("bias_negligible", False)),
            bias_corrected=_num(d.get("bias_corrected")),
            ci=ci,
            level=_num(d.get("level")),
        )


@dataclass(frozen=True, eq=False)
class WindowAssessment:
    """The assessment of one window (``windows[i]`` of docs/formats.md#loop-record).

    Attributes
    ----------
    start_s, end_s : float
        Plant time of the first sample and one past the last (``start_s + n·ts_s``).
    n : int
        Samples in the window.
    stationary : bool
        Whether the window was assessed as stationary (no differencing asked, fit stable).
    order : int
        Selected model order (AR ``p``; for ARMA the AR part ``p``).
    model : str
        Model class the intervals are conditional on: ``"ar(p)"`` or ``"arma(p,q)"``.
    harris : dict[str, IndexEstimate]
        ``{"xi": …, "eta": …}``.
    settling_time : IndexEstimate
        ``τ_s`` in samples (0-based lag, docs/methods.md#settling-time).
    flags : tuple[str, ...]
        Human-readable warnings (unstable refits, τ_s rejected, …).
    diagnostics : dict[str, Any]
        Counts and settings (``reps``, ``burn_in``, ``draw``, ``n_invalid_*``).
    """

    start_s: float
    end_s: float
    n: int
    stationary: bool
    order: int
    model: str
    harris: dict[str, IndexEstimate]
    settling_time: IndexEstimate
    flags: tuple[str, ...] = ()
    diagnostics: dict[str, Any] = field(default_factory=dict)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, WindowAssessment):
            return NotImplemented
        return (
            _same(self.start_s, other.start_s)
            and _same(self.end_s, other.end_s)
            and (self.n, self.stationary, self.order, self.model) == (other.n, other.stationary, other.order, other.model)
            and set(self.harris) == set(other.harris)
            and all(self.harris[k] == other.harris[k] for k in self.harris)
            and self.settling_time == other.settling_time
            and tuple(self.flags) == tuple(other.flags)
            and self.diagnostics == other.diagnostics
        )

    def to_dict(self) -> dict[str, Any]:
        """The window record (docs/formats.md#window-record; JSON-safe; NaN written as ``null``)."""
        xi, eta = self.harris["xi"], self.harris["eta"]
        xd = xi.to_dict()
        harris = {"xi": xd.pop("value"), "eta": json_number(eta.value), "bias": xd.pop("bias"), "se": xd.pop("se"), "ci": xd.pop("ci")}
        harris.update(xd)
        harris["eta_estimate"] = eta.to_dict()
        harris["method"] = recommended_method(xi.ci, "xi")
        settling = self.settling_time.to_dict()
        settling["method"] = recommended_method(self.settling_time.ci, "settling_time")
        return {
            "start_s": json_number(self.start_s),
            "end_s": json_number(self.end_s),
            "n": int(self.n),
            "stationary": bool(self.stationary),
            "order": int(self.order),
            "harris": harris,
            "settling_time": settling,
            "model": self.model,
            "flags": list(self.flags),
            "diagnostics": {k: json_number(v) if isinstance(v, float) else v for k, v in self.diagnostics.items()},
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> WindowAssessment:
        """Inverse of :meth:`to_dict`; accepts the minimal shape of docs/formats.md#index-estimate too."""
        _require(d, ("start_s", "end_s", "n", "stationary", "order", "harris", "settling_time"), "window")
        h = d["harris"]
        _require(h, ("xi", "eta", "bias", "se", "ci"), "window.harris")
        xi = IndexEstimate.from_dict(h, value_key="xi")
        if "eta_estimate" in h:
            eta = IndexEstimate.from_dict(h["eta_estimate"])
        else:
            eta = IndexEstimate(_num(h["eta"]), math.nan, math.nan, False, math.nan, {}, xi.level)
        order = int(d["order"])
        return cls(
            start_s=_num(d["start_s"]),
            end_s=_num(d["end_s"]),
            n=int(d["n"]),
            stationary=bool(d["stationary"]),
            order=order,
            model=str(d.get("model", f"ar({order})")),
            harris={"xi": xi, "eta": eta},
            settling_time=IndexEstimate.from_dict(d["settling_time"]),
            flags=tuple(d.get("flags", ())),
            diagnostics=dict(d.get("diagnostics", {})),
        )
