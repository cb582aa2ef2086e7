"""Frozen results of the mismatch workflow and their JSON form (docs/formats.md#mismatch-document)."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

__all__ = ["EFFECTS", "PairEvidence", "FindResult", "Effect", "Finding", "GapStats", "GapResult",
           "IterationResult", "WorkflowResult"]

EffectName = Literal["gain", "dead_time", "time_constant", "missing_interaction", "unmodelled_dynamics", "none"]
EFFECTS: tuple[str, ...] = ("gain", "dead_time", "time_constant", "missing_interaction", "unmodelled_dynamics", "none")


def _f(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _element_json(pm, i: int, j: int, e) -> dict:
    out = {"output": pm.outputs[i], "input": pm.inputs[j], "dead_time_s": e.dead_time_s}
    if e.is_lag_form:
        out.update(gain=e.gain, tau_s=list(e.tau_s), lead_s=list(e.lead_s))
    else:
        out.update(num=list(e.num), den=list(e.den))
    if e.theta_fir:
        out["theta_fir"] = list(e.theta_fir)
    return out


@dataclass(frozen=True)
class PairEvidence:
    """What the data say about one ``(output, input)`` pair.

    Attributes
    ----------
    i, j : int
        0-based output / input.
    dither : str
        The dither the correlation test used (``ud:<input>`` or ``rd:<output>``).
    q, p_value, p_adjusted : float
        Portmanteau statistic over lags ``0..max_lag``, its χ² p-value and the
        family-wise (Holm) adjusted p-value.
    max_lag : int
    lags_outside_band : tuple of int
        Lags whose raw correlation leaves ``±1.96/√N`` (display; the decision uses ``p_adjusted``).
    theta_gain, theta_gain_lo, theta_gain_hi : float
        ``Σ_k θ̂_ij(k)`` and its percentile interval.
    theta_delay : int
        First coefficient of ``θ̂_ij`` whose band excludes zero (−1: none).
    theta_significant : bool
        Some ``θ̂_ij`` band (Bonferroni over lags and pairs) excludes zero.
    """

    i: int
    j: int
    dither: str
    q: float
    p_value: float
    p_adjusted: float
    max_lag: int
    lags_outside_band: tuple[int, ...]
    theta_gain: float
    theta_gain_lo: float
    theta_gain_hi: float
    theta_delay: int
    theta_significant: bool

    def to_json(self) -> dict:
        return {"dither": self.dither, "statistic": _f(self.q), "p_value": _f(self.p_value),
                "p_adjusted": _f(self.p_adjusted), "max_lag": self.max_lag,
                "lags_outside_band": list(self.lags_outside_band),
                "theta_gain": _f(self.theta_gain), "theta_gain_ci": [_f(self.theta_gain_lo), _f(self.theta_gain_hi)],
                "theta_delay_samples": self.theta_delay, "theta_significant": self.theta_significant}


@dataclass(frozen=True)
class FindResult:
    """The *find* step on one data segment.

    Attributes
    ----------
    xcorr : DitherXcorrResult
    theta : ClosedLoopThetaResult
    evidence : dict of (i, j) -> PairEvidence
    mismatched : frozenset of (i, j)
        Pairs the data show to be wrong (flagged and explained only by them).
    ambiguous : frozenset of (i, j)
        Flagged candidates the data cannot attribute; see ``experiments``.
    experiments : tuple of str
        Hold-input experiments (planner, docs/methods.md#hold-experiments) that would resolve ``ambiguous``.
    """

    xcorr: Any
    theta: Any
    evidence: dict
    mismatched: frozenset
    ambiguous: frozenset
    experiments: tuple[str, ...]

    @property
    def any_significant(self) -> bool:
        return bool(self.xcorr.rows)


@dataclass(frozen=True)
class Effect:
    """One named effect with its estimate and interval.

    ``estimate`` is a ratio plant/model for ``gain`` and ``time_constant``,
    samples (plant − model) for ``dead_time``, the plant gain for
    ``missing_interaction`` and the gain of the additive term for
    ``unmodelled_dynamics``. ``direction`` says how the *model* is wrong:
    ``under`` (model value too small), ``over``, ``missing`` or ``additive``.
    """

    effect: str
    estimate: float
    ci: tuple[float, float]
    direction: str
    unit: str
    text: str

    def to_json(self) -> dict:
        return {"effect": self.effect, "estimate": _f(self.estimate), "ci": [_f(self.ci[0]), _f(self.ci[1])],
                "direction": self.direction, "unit": self.unit, "text": self.text}


@dataclass(frozen=True)
class Finding:
    """All that was found about one pair.

    Attributes
    ----------
    output, input : str
    i, j : int
    effects : tuple of Effect
        Empty with ``status="none"`` for a pair the data do not flag.
    status : {"mismatch", "ambiguous", "refused", "nonlinear", "none"}
        ``refused``: a correction was estimated but not written (``note`` says
        why); ``nonlinear``: the input's path is nonlinear (valve), no linear
        correction is attempted.
    evidence : PairEvidence
    note : str
    """

    output: str
    input: str
    i: int
    j: int
    effects: tuple[Effect, ...]
    status: str
    evidence: PairEvidence
    note: str = ""

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(e.effect for e in self.effects) or ("none",)

    def to_json(self) -> list[dict]:
        base = {"output": self.output, "input": self.input, "status": self.status, "evidence": self.evidence.to_json()}
        if self.note:
            base["note"] = self.note
        if not self.effects:
            return [{**base, "effect": "none", "estimate": None, "ci": [None, None], "direction": "none"}]
        return [{**base, **e.to_json()} for e in self.effects]


@dataclass(frozen=True)
class GapStats:
    """Prediction-error statistics of one model on one data segment.

    Attributes
    ----------
    eps_var : ndarray, shape (n_out,)
    q, p_adjusted : ndarray, shape (n_out, n_dither)
    flagged : frozenset of (i, j)
    theta_gain, theta_gain_lo, theta_gain_hi : ndarray, shape (n_out, n_in)
    theta_significant : ndarray of bool, shape (n_out, n_in)
    """

    eps_var: np.ndarray
    q: np.ndarray
    p_adjusted: np.ndarray
    flagged: frozenset
    theta_gain: np.ndarray
    theta_gain_lo: np.ndarray
    theta_gain_hi: np.ndarray
    theta_significant: np.ndarray

    def to_json(self, outputs, dithers, inputs) -> dict:
        return {
            "eps_var": {o: _f(v) for o, v in zip(outputs, self.eps_var)},
            "xcorr": [{"output": outputs[i], "dither": d, "statistic": _f(self.q[i, k]), "p_adjusted": _f(self.p_adjusted[i, k]),
                       "flagged": (i, k) in self.flagged} for i in range(len(outputs)) for k, d in enumerate(dithers)],
            "theta": [{"output": outputs[i], "input": inp, "gain": _f(self.theta_gain[i, j]),
                       "ci": [_f(self.theta_gain_lo[i, j]), _f(self.theta_gain_hi[i, j])],
                       "significant": bool(self.theta_significant[i, j])}
                      for i in range(len(outputs)) for j, inp in enumerate(inputs)],
        }


@dataclass(frozen=True)
class GapResult:
    """Before/after on the held-out data."""

    before: GapStats
    after: GapStats
    n_samples: int
    start_s: float
    end_s: float

    @property
    def variance_reduction(self) -> np.ndarray:
        """``1 − var_after/var_before`` per output."""
        return 1.0 - self.after.eps_var / self.before.eps_var

    @property
    def closed(self) -> bool:
        """The correlation test no longer rejects anywhere on the held-out data."""
        return not self.after.flagged


@dataclass(frozen=True)
class IterationResult:
    """One find → name → add round on the estimation data."""

    index: int
    find: FindResult
    findings: tuple[Finding, ...]
    model: Any  # ProcessModel after this round's corrections
    eps_var: np.ndarray


@dataclass(frozen=True)
class WorkflowResult:
    """Everything :func:`~cpa_stream.mismatch.workflow.run_workflow` found.

    Attributes
    ----------
    findings : tuple of Finding
        One per pair, effects combined over iterations and expressed against the original model.
    iterations : tuple of IterationResult
    original_model, corrected_model : ProcessModel
    gap : GapResult or None
        None when no data were held out.
    stopped : {"clean", "max_iter", "ambiguous", "no_change", "refused"}
    dithers : tuple of str
    refused : tuple of str
        Corrections that were estimated but not kept, each with the reason
        (a round that did not improve the estimation fit and the validation
        split, a remainder that did not improve the validation split, a
        held-out error that got worse).
    nonlinear : tuple of str
        Nonlinear findings ("nonlinear: valve dead band/stiction likely …") with their test.
    """

    findings: tuple[Finding, ...]
    iterations: tuple[IterationResult, ...]
    original_model: Any
    corrected_model: Any
    gap: GapResult | None
    stopped: str
    dithers: tuple[str, ...]
    refused: tuple[str, ...] = ()
    nonlinear: tuple[str, ...] = ()

    def named(self) -> dict:
        """``{(i, j): (effect, ...)}`` for the pairs with a named effect."""
        return {(f.i, f.j): f.names for f in self.findings if f.effects}

    def to_json(self) -> dict:
        from cpa_stream.config.model_file import dumps_model

        pm = self.original_model
        out = {"findings": [row for f in self.findings for row in f.to_json()],
               "iterations": [{"iteration": it.index, "findings": [row for f in it.findings if f.effects for row in f.to_json()],
                               "eps_var": {o: _f(v) for o, v in zip(pm.outputs, it.eps_var)},
                               "ambiguous": [list(p) for p in sorted(it.find.ambiguous)],
                               "experiments": list(it.find.experiments)} for it in self.iterations],
               "stopped": self.stopped, "refused": list(self.refused), "nonlinear": list(self.nonlinear),
               "corrected_model": {"toml": dumps_model(self.corrected_model),
                                   "elements": [_element_json(self.corrected_model, i, j, e)
                                                for (i, j), e in sorted(self.corrected_model.elements.items())]}}
        if self.gap is not None:
            g = self.gap
            out["gap"] = {"n_samples": g.n_samples, "start_s": g.start_s, "end_s": g.end_s,
                          "before": g.before.to_json(pm.outputs, self.dithers, pm.inputs),
                          "after": g.after.to_json(pm.outputs, self.dithers, pm.inputs),
                          "variance_reduction": {o: _f(v) for o, v in zip(pm.outputs, g.variance_reduction)},
                          "closed": g.closed}
        else:
            out["gap"] = {"before": None, "after": None}
        return out
