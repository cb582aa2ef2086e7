"""*Add*: put the named effects into the model, and express several rounds against the original (docs/methods.md#add-step).

A round's effects are estimated against *that round's* model. Over rounds they
compose: gain and time-constant ratios multiply, dead-time shifts add, an
additive term accumulates. :func:`combine_findings` reports each pair once, as
the final corrected model against the original, with the interval of the last
round that named the effect mapped onto the original's scale (conditional on
the earlier rounds' corrections, which the later round's data took as given).
"""
from __future__ import annotations

from cpa_stream.config.model_file import ProcessModel
from cpa_stream.mismatch.workflow.results import Effect, Finding
from cpa_stream.mismatch.workflow.name import _text

__all__ = ["correct_model", "combine_findings"]


def correct_model(pm: ProcessModel, fits: dict) -> ProcessModel:
    """A copy of ``pm`` with each ``(i, j) -> ElementFit`` of ``fits`` that named an effect applied."""
    out = pm
    for (i, j), fit in sorted(fits.items()):
        if fit.effects:
            out = out.with_element(i, j, fit.spec)
    return out


def _compose(prev: Effect, new: Effect, label: str) -> Effect:
    if new.effect in ("gain", "time_constant"):
        f = prev.estimate
        est, ci = f * new.estimate, (f * new.ci[0], f * new.ci[1])
    elif new.effect == "dead_time":
        f = prev.estimate
        est, ci = f + new.estimate, (f + new.ci[0], f + new.ci[1])
    elif new.effect == "unmodelled_dynamics":
        f = prev.estimate
        est, ci = f + new.estimate, (f + new.ci[0], f + new.ci[1])
    else:  # a missing interaction found again: the last estimate is the plant's
        return new
    null = 0.0 if new.effect in ("dead_time", "unmodelled_dynamics") else 1.0
    direction = new.direction if new.effect == "unmodelled_dynamics" else ("under" if est > null else "over")
    return Effect(new.effect, est, ci, direction, new.unit, _text(label, new.effect, est, *ci))


def _scale_missing(prev: Effect, gain: Effect, label: str) -> Effect:
    est, ci = prev.estimate * gain.estimate, (prev.estimate * gain.ci[0], prev.estimate * gain.ci[1])
    return Effect(prev.effect, est, ci, prev.direction, prev.unit, _text(label, prev.effect, est, *ci))


def combine_findings(pm: ProcessModel, rounds: list[tuple[Finding, ...]]) -> tuple[Finding, ...]:
    """One :class:`Finding` per pair: evidence of the first round, effects composed over all rounds."""
    if not rounds:
        return ()
    first = {(f.i, f.j): f for f in rounds[0]}
    effects: dict = {}
    status: dict = {p: f.status for p, f in first.items()}
    notes: dict = {p: f.note for p, f in first.items()}
    for findings in rounds:
        for f in findings:
            p = (f.i, f.j)
            if f.status == "ambiguous" and status.get(p) != "mismatch":
                status[p], notes[p] = "ambiguous", f.note
            for e in f.effects:
                have = effects.setdefault(p, {})
                status[p] = "mismatch"
                if "missing_interaction" in have and e.effect in ("gain", "dead_time", "time_constant"):
                    # refining an element the model lacked: only its gain is reported (against zero)
                    if e.effect == "gain":
                        have["missing_interaction"] = _scale_missing(have["missing_interaction"], e, pm.label(*p))
                    continue
                have[e.effect] = _compose(have[e.effect], e, pm.label(*p)) if e.effect in have else e
    out = []
    for p, f in sorted(first.items()):
        eff = tuple(effects.get(p, {}).values())
        order = {name: k for k, name in enumerate(("missing_interaction", "dead_time", "gain", "time_constant", "unmodelled_dynamics"))}
        eff = tuple(sorted(eff, key=lambda e: order[e.effect]))
        out.append(Finding(f.output, f.input, f.i, f.j, eff, status[p], f.evidence, notes[p]))
    return tuple(out)
