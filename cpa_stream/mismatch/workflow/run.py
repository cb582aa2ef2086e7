"""The whole mismatch workflow (docs/methods.md#mismatch-workflow): find → name → add on the estimation data, repeated; then shrink on held-out data.

Segments of the record: ``[warm-up | fit | validation | held out]``. ``θ̂`` and
every estimate come from the *fit* segment; the *validation* segment (the last
``validation`` fraction of the estimation data) decides whether a round and a
remainder are kept; the *held-out* segment decides whether the final model is
written.

Discipline (issue 17):

* Family-wise error ``1 − level`` over everything the run declares: ``α/50``
  goes to the valve-nonlinearity test (:mod:`.nonlinear`, on the fit and
  validation segments together, lags 0..20: a valve effect is large where it
  exists, so little of the budget is needed), the rest is spent over rounds
  (round ``r`` gets ``α_r = 0.8 α 2^{-r}``, so ``Σ α_r < 0.8 α`` however many
  rounds run); within a round half of ``α_r`` goes to the pair tests on
  ``θ̂`` (Bonferroni over lags and pairs) and half to the parameters and the
  remainder of the mismatched pairs (Bonferroni over them).
* A pair is corrected only when its own ``θ̂_ij`` is significant
  (:mod:`.find`); inputs with a nonlinear path are not corrected linearly.
* The remainder (``unmodelled_dynamics``) is added only when it is itself
  significant *and* lowers the validation prediction-error variance of its output.
* A round is kept only where it lowers the prediction-error variance of every
  output it changes on the fit segment *and* on the validation segment; the
  changes of an output that fails are refused (and said so).
* The final model is checked on the held-out segment against the original:
  an output whose held-out variance is not lower gets its original elements
  back, and the refusal is reported.
* Reported estimates are those of the final model against the original (the
  name step fits the plant's response, so rounds fold), with the intervals of
  the round that produced them.
"""
from __future__ import annotations

import math
from dataclasses import replace
from typing import Callable

import numpy as np

from cpa_stream.errors import InvalidParameterError
from cpa_stream.config.model_file import ProcessModel
from cpa_stream.mismatch.workflow.data import WorkflowData, check_split, prediction_error
from cpa_stream.mismatch.workflow.find import find_mismatch
from cpa_stream.mismatch.workflow.name import name_pair
from cpa_stream.mismatch.workflow.nonlinear import valve_nonlinearity
from cpa_stream.mismatch.workflow.results import Finding, IterationResult, WorkflowResult
from cpa_stream.mismatch.workflow.shrink import held_out_gap

__all__ = ["run_workflow", "auto_n_coef"]


def auto_n_coef(pm: ProcessModel, n_est: int) -> int:
    """Coefficients of ``θ̂``: the slowest model element's dead time + 6 × its time constants, in samples.

    Clamped to ``[10, n_est / (6·n_in)]`` so the FIR normal equations stay well posed.
    """
    slow = max((e.dead_time_s + 6.0 * (sum(e.tau_s) if e.is_lag_form else _den_tau(e.den))) for e in pm.elements.values())
    n = int(math.ceil(slow / pm.ts_s)) + 5
    return int(min(max(n, 10), max(n_est // (6 * len(pm.inputs)), 10)))


def _den_tau(den) -> float:
    den = np.asarray(den, float)
    return float(den[-2] / den[-1]) if den.size > 1 else 0.0  # Σ τ of Π(τs + 1)


def _check(pm: ProcessModel, data: WorkflowData) -> None:
    ny, nu = pm.shape
    if data.y.shape[0] != ny or data.u.shape[0] != nu:
        raise InvalidParameterError(f"data: the model has {ny} output(s) and {nu} input(s), the data {data.y.shape[0]} and {data.u.shape[0]}")
    if not math.isclose(pm.ts_s, data.ts_s, rel_tol=1e-6):
        raise InvalidParameterError(f"data: sample time {data.ts_s} s differs from the model's ts_s = {pm.ts_s} s")
    if data.dither_kind == "setpoint" and ny != nu:
        raise InvalidParameterError(f"rd: with set-point dither only, θ̂ = Π̂Ω̂⁻¹ needs as many outputs as inputs, got {ny}x{nu}")


def _var(pm: ProcessModel, data: WorkflowData, seg: slice) -> np.ndarray:
    return prediction_error(pm.tf_matrix(), data.y, data.u)[:, seg].var(axis=1)


def _apply(pm: ProcessModel, fits: dict) -> ProcessModel:
    out = pm
    for (i, j), fit in sorted(fits.items()):
        out = out.with_element(i, j, fit.spec)
    return out


class _Round:
    """One round's decisions (kept fits, refusals) against the current model."""

    def __init__(self, orig: ProcessModel, current: ProcessModel, data: WorkflowData, fit_seg: slice, val_seg: slice):
        self.orig, self.current, self.data, self.fit_seg, self.val_seg = orig, current, data, fit_seg, val_seg
        self.refused: list[str] = []

    def name(self, pairs, theta, alpha: float, level: float) -> dict:
        fits = {}
        for (i, j) in pairs:
            fits[(i, j)] = name_pair(self.current, i, j, theta, level=level, alpha=alpha, remainder="never",
                                     base=self.orig.elements.get((i, j)), base_missing=(i, j) not in self.orig.elements)
        return fits

    def remainders(self, fits: dict) -> dict:
        """Add each significant remainder that lowers its output's validation variance."""
        base_model = _apply(self.current, {p: f for p, f in fits.items() if f.effects})
        out = dict(fits)
        for p, f in sorted(fits.items()):
            if not f.remainder_fir:
                continue
            with_rem = f.with_remainder()
            v0 = _var(base_model, self.data, self.val_seg)[p[0]]
            v1 = _var(base_model.with_element(*p, with_rem.spec), self.data, self.val_seg)[p[0]]
            if v1 < v0:
                out[p] = with_rem
                base_model = base_model.with_element(*p, with_rem.spec)
            else:
                self.refused.append(f"{self.orig.label(*p)}: remainder (unmodelled_dynamics) refused: validation "
                                    f"variance {v1:.4g} against {v0:.4g} without it")
        return {p: f for p, f in out.items() if f.effects}

    def keep(self, fits: dict, it: int, refits=frozenset()) -> dict:
        """The fits of the outputs whose fit *and* validation variance both drop.

        A refit of an earlier correction that does not improve is simply not taken (the earlier fit stays);
        only new corrections count as refused."""
        kept = dict(fits)
        for seg_name, seg in (("estimation", self.fit_seg), ("validation", self.val_seg)):
            v0, v1 = _var(self.current, self.data, seg), _var(_apply(self.current, kept), self.data, seg)
            for i in sorted({p[0] for p in kept}):
                if not v1[i] < v0[i]:
                    for p in [p for p in kept if p[0] == i]:
                        if p in refits:
                            del kept[p]
                            continue
                        self.refused.append(f"{self.orig.label(*p)}: round {it} correction refused: {seg_name} variance of "
                                            f"{self.orig.outputs[i]} {v1[i]:.4g} against {v0[i]:.4g} before")
                        del kept[p]
        return kept


def _final_check(orig: ProcessModel, current: ProcessModel, data: WorkflowData, hold: slice, fits: dict):
    """Give every output whose held-out variance is not lower its original elements back.

    Returns ``(model, kept fits, {pair: (fit, reason)} of the corrections not written)``.
    """
    if hold.start >= data.n:
        return current, fits, {}
    v0, v1 = _var(orig, data, hold), _var(current, data, hold)
    out, kept, dropped = current, dict(fits), {}
    for i in range(len(orig.outputs)):
        changed = [p for p in kept if p[0] == i]
        if changed and not v1[i] < v0[i]:
            for p in changed:
                out = out.with_element(*p, orig.elements.get(p))
                dropped[p] = (kept.pop(p), f"{orig.label(*p)}: correction not written: held-out variance of "
                                           f"{orig.outputs[i]} {v1[i]:.4g} against {v0[i]:.4g} with the original model")
    return out, kept, dropped


def _findings(orig, first_find, last_find, fits: dict, refused_pairs: dict, nonlinear_cols, nl_text) -> tuple[Finding, ...]:
    out = []
    ny, nu = orig.shape
    for i in range(ny):
        for j in range(nu):
            p = (i, j)
            ev = first_find.evidence[p]
            if j in nonlinear_cols:
                out.append(Finding(orig.outputs[i], orig.inputs[j], i, j, (), "nonlinear", ev, nl_text[j]))
            elif p in fits:
                out.append(Finding(orig.outputs[i], orig.inputs[j], i, j, fits[p].effects, "mismatch", ev))
            elif p in refused_pairs:
                f, why = refused_pairs[p]
                out.append(Finding(orig.outputs[i], orig.inputs[j], i, j, f.effects, "refused", ev, why))
            elif last_find is not None and p in last_find.ambiguous:
                note = "flagged, but the data cannot attribute it; resolve with: " + " | ".join(last_find.experiments)
                out.append(Finding(orig.outputs[i], orig.inputs[j], i, j, (), "ambiguous", ev, note))
            else:
                out.append(Finding(orig.outputs[i], orig.inputs[j], i, j, (), "none", ev))
    return tuple(out)


def run_workflow(
    pm: ProcessModel, data: WorkflowData, *, holdout: float = 0.3, max_iter: int = 3, n_coef: int | None = None,
    max_lag: int | None = None, n_boot: int = 200, n_boot_gap: int = 100, level: float = 0.95, seed=None,
    progress: Callable[[str], None] | None = None, validation: float = 0.25,
) -> WorkflowResult:
    """Find, name and correct model-plant mismatch; show the gap on held-out data (docs/methods.md#mismatch-workflow; module docstring).

    Parameters
    ----------
    pm : ProcessModel
        The model the controller (simulation) uses.
    data : WorkflowData
        Measured closed-loop data with dither.
    holdout : float
        Fraction of the record (after the warm-up) kept for the before/after check and the write decision; 0: none.
    max_iter : int
        Rounds of find → name → add.
    n_coef : int, optional
        Coefficients of ``θ̂`` (default :func:`auto_n_coef`).
    max_lag : int, optional
        Lags of the portmanteau statistic (default ``min(n_coef, 50)``).
    n_boot, n_boot_gap : int
        Bootstrap replicates for estimation / for the held-out bands.
    level : float
        ``1 −`` the family-wise error of all decisions; level of every interval.
    seed : int or Generator, optional
    progress : callable, optional
        Called with a one-line message per step.
    validation : float
        Fraction of the estimation data (its end) that validates rounds and remainders.
    """
    _check(pm, data)
    if int(max_iter) != max_iter or max_iter < 1:
        raise InvalidParameterError(f"max_iter: expected an integer >= 1, got {max_iter!r}")
    if not 0 < validation < 0.6:
        raise InvalidParameterError(f"validation: expected a fraction in (0, 0.6), got {validation!r}")
    say = progress or (lambda _m: None)
    rng = np.random.default_rng(seed)
    n_est_guess = int(data.n * (1 - holdout) * (1 - validation))
    nc = auto_n_coef(pm, n_est_guess) if n_coef is None else int(n_coef)
    start, split = check_split(data.n, nc, holdout, need=max(int(8 * nc * len(pm.inputs) / (1 - validation)), 400))
    vsplit = split - int(round(validation * (split - start)))
    fit_seg, val_seg, hold_seg = slice(start, vsplit), slice(vsplit, split), slice(split, data.n)
    lag = min(nc, 50, (vsplit - start) // 10 - 1) if max_lag is None else int(max_lag)
    dither_names = tuple(f"ud:{x}" for x in pm.inputs) if data.dither_kind == "input" else tuple(f"rd:{x}" for x in pm.outputs)
    alpha = 1 - level
    ny, nu = pm.shape
    eps0 = data.eps - data.eps.mean(axis=1, keepdims=True) if data.eps is not None else None
    nonlinear_cols, nl_text = (), {}
    if data.dither_kind == "input":
        e = eps0 if eps0 is not None else prediction_error(pm.tf_matrix(), data.y, data.u)
        # the whole estimation segment and short lags: a valve effect acts within the first samples of
        # each move (and the χ² reference of the sign feature is closer over few lags)
        est = slice(start, split)
        nl = valve_nonlinearity(e[:, est], data.dither[:, est], max_lag=min(lag, 20), level=1 - alpha / 50)
        nonlinear_cols = nl.flagged_inputs
        nl_text = {j: nl.text(j, pm.inputs[j]) for j in nonlinear_cols}
        for j in nonlinear_cols:
            say(nl_text[j])
    current, iterations, stopped = pm, [], "max_iter"
    fits_final: dict = {}
    refused: list[str] = []
    refused_pairs: dict = {}
    first_find = last_find = None
    for it in range(1, int(max_iter) + 1):
        a_r = 0.8 * alpha * 2.0 ** -it
        eps = eps0 if (it == 1 and eps0 is not None) else prediction_error(current.tf_matrix(), data.y, data.u)
        say(f"iteration {it}: find on samples {start}..{vsplit} (θ̂ with {nc} coefficients, {n_boot} replicates, α = {a_r:.3g})")
        found = find_mismatch(eps[:, fit_seg], data.u[:, fit_seg], data.dither[:, fit_seg], kind=data.dither_kind, n_coef=nc,
                              max_lag=lag, dither_names=dither_names, inputs=pm.inputs, n_boot=n_boot, level=1 - a_r,
                              seed=rng, theta_alpha=a_r / 2 / (nc * ny * nu))
        first_find = first_find or found
        last_find = found
        new = {p for p in found.mismatched if p[1] not in nonlinear_cols} - set(fits_final)
        pairs = sorted(new | set(fits_final))   # earlier corrections are refitted: g̃ now has a smaller θ̂
        if not pairs:
            iterations.append(IterationResult(it, found, (), current, eps[:, fit_seg].var(axis=1)))
            stopped = "clean" if not found.any_significant else "ambiguous"
            break
        rnd = _Round(pm, current, data, fit_seg, val_seg)
        fits = rnd.name(pairs, found.theta, a_r / 2 / (4 * len(pairs)), level)
        fits = rnd.remainders(fits)
        kept = rnd.keep(fits, it, frozenset(fits_final))
        refused += rnd.refused
        for p, f in fits.items():
            if p not in kept and p not in fits_final:
                refused_pairs[p] = (f, next((r for r in rnd.refused if r.startswith(pm.label(*p))), "refused"))
        nxt = _apply(current, kept)
        findings = tuple(Finding(pm.outputs[i], pm.inputs[j], i, j, f.effects, "mismatch", found.evidence[(i, j)])
                         for (i, j), f in sorted(kept.items()))
        iterations.append(IterationResult(it, found, findings, nxt, eps[:, fit_seg].var(axis=1)))
        if kept:
            say(f"iteration {it}: " + "; ".join(e.text for f in kept.values() for e in f.effects))
        for p in kept:
            refused_pairs.pop(p, None)
        fits_final.update(kept)
        current = nxt
        if not new or not any(p in kept for p in new):
            # nothing new was found (or kept): the refit of the earlier corrections was the last step
            stopped = "clean" if not found.any_significant else ("refused" if new else "ambiguous")
            break
    current, fits_final, dropped = _final_check(pm, current, data, hold_seg, fits_final)
    refused += [why for _, why in dropped.values()]
    refused_pairs.update(dropped)
    gap = None
    if split < data.n:
        say(f"held-out check on samples {split}..{data.n}")
        n_hold = data.n - split
        gap = held_out_gap(data, pm.tf_matrix(), current.tf_matrix(), split, eps_before=eps0,
                           n_coef=min(nc, n_hold // (4 * len(pm.inputs))), max_lag=min(lag, n_hold // 10 - 1),
                           n_boot=n_boot_gap, level=level, seed=rng)
    findings = _findings(pm, first_find, last_find if stopped != "clean" else None, fits_final, refused_pairs,
                         nonlinear_cols, nl_text)
    explained = {i for i, _ in fits_final}     # a row with a correction is not left "ambiguous" for its other pairs
    findings = tuple(replace(f, status="none", note="") if f.status == "ambiguous" and f.i in explained else f
                     for f in findings)
    return WorkflowResult(findings=findings, iterations=tuple(iterations), original_model=pm, corrected_model=current,
                          gap=gap, stopped=stopped, dithers=dither_names, refused=tuple(refused),
                          nonlinear=tuple(nl_text[j] for j in nonlinear_cols))
