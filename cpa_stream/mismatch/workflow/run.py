"""The whole mismatch workflow (docs/methods.md#mismatch-workflow): find → name → add on the estimation data, repeated; then shrink on held-out data."""
from __future__ import annotations

import math
from typing import Callable

import numpy as np

from cpa_stream.errors import InvalidParameterError
from cpa_stream.config.model_file import ProcessModel
from cpa_stream.mismatch.workflow.correct import combine_findings, correct_model
from cpa_stream.mismatch.workflow.data import WorkflowData, check_split, prediction_error
from cpa_stream.mismatch.xcorr import dither_xcorr
from cpa_stream.mismatch.workflow.find import find_mismatch
from cpa_stream.mismatch.workflow.name import name_pair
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


def _round_findings(pm, found, fits) -> tuple[Finding, ...]:
    out = []
    for (i, j), ev in sorted(found.evidence.items()):
        if (i, j) in fits:
            fit = fits[(i, j)]
            status = "ambiguous" if fit.ambiguous else "mismatch"
            out.append(Finding(pm.outputs[i], pm.inputs[j], i, j, fit.effects, status, ev, fit.note))
        elif (i, j) in found.ambiguous:
            note = "flagged, but the data cannot attribute it; resolve with: " + " | ".join(found.experiments)
            out.append(Finding(pm.outputs[i], pm.inputs[j], i, j, (), "ambiguous", ev, note))
        else:
            out.append(Finding(pm.outputs[i], pm.inputs[j], i, j, (), "none", ev))
    return tuple(out)


ORDER = ("dead_time", "gain", "time_constant")


def _clears(pm: ProcessModel, fits: dict, pair, data: WorkflowData, est: slice, lag: int, level: float) -> bool:
    """Does correcting every pair by ``fits`` leave ``pair`` (its row, for set-point dither) unflagged on the estimation data?"""
    trial = pm
    for (i, j), f in fits.items():  # every parametric point estimate, named or not
        trial = trial.with_element(i, j, f.spec)
    x = dither_xcorr(prediction_error(trial.tf_matrix(), data.y, data.u)[:, est], data.dither[:, est], lag, level=level)
    i, j = pair
    return not (x.flagged[i, j] if data.dither_kind == "input" else x.flagged[i].any())


def _name_all(pm: ProcessModel, found, data: WorkflowData, est: slice, lag: int, level: float) -> dict:
    """Name every mismatched pair: the smallest sufficient set of effects, then the remainder if needed.

    The bootstrap intervals propose the candidate effects (those whose interval
    excludes the null); the calibrated portmanteau test of ``eps`` recomputed
    with the correction decides how many are needed: subsets are tried by size,
    in the order dead time → gain → time constant, and the first one whose
    correction clears the pair's correlation on the estimation data is kept.
    If none does, all candidates are kept and the additive remainder is added
    (``unmodelled_dynamics``).
    """
    from itertools import combinations

    fits = {p: name_pair(pm, *p, found.theta, level=level, remainder="never") for p in sorted(found.mismatched)}
    for p in list(fits):
        cand = tuple(e.effect for e in fits[p].effects)
        chosen = None
        for size in range(1, len(cand)):
            for sub in combinations([e for e in ORDER if e in cand], size):
                trial = name_pair(pm, *p, found.theta, level=level, remainder="never", only=sub)
                if _clears(pm, {**fits, p: trial}, p, data, est, lag, level):
                    chosen = trial
                    break
            if chosen is not None:
                break
        if chosen is not None:
            fits[p] = chosen
        elif not _clears(pm, fits, p, data, est, lag, level):
            fits[p] = name_pair(pm, *p, found.theta, level=level, remainder="always")
    return fits


def _check(pm: ProcessModel, data: WorkflowData) -> None:
    ny, nu = pm.shape
    if data.y.shape[0] != ny or data.u.shape[0] != nu:
        raise InvalidParameterError(f"data: the model has {ny} output(s) and {nu} input(s), the data {data.y.shape[0]} and {data.u.shape[0]}")
    if not math.isclose(pm.ts_s, data.ts_s, rel_tol=1e-6):
        raise InvalidParameterError(f"data: sample time {data.ts_s} s differs from the model's ts_s = {pm.ts_s} s")
    if data.dither_kind == "setpoint" and ny != nu:
        raise InvalidParameterError(f"rd: with set-point dither only, θ̂ = Π̂Ω̂⁻¹ needs as many outputs as inputs, got {ny}x{nu}")


def run_workflow(
    pm: ProcessModel, data: WorkflowData, *, holdout: float = 0.3, max_iter: int = 3, n_coef: int | None = None,
    max_lag: int | None = None, n_boot: int = 200, n_boot_gap: int = 100, level: float = 0.95, seed=None,
    progress: Callable[[str], None] | None = None,
) -> WorkflowResult:
    """Find, name and correct model-plant mismatch; show the gap on held-out data (docs/methods.md#mismatch-workflow).

    Parameters
    ----------
    pm : ProcessModel
        The model the controller (simulation) uses.
    data : WorkflowData
        Measured closed-loop data with dither.
    holdout : float
        Fraction of the record (after the warm-up) kept for the before/after check; 0: none.
    max_iter : int
        Rounds of find → name → add.
    n_coef : int, optional
        Coefficients of ``θ̂`` (default :func:`auto_n_coef`).
    max_lag : int, optional
        Lags of the portmanteau statistic (default ``min(n_coef, 50)``).
    n_boot, n_boot_gap : int
        Sieve-bootstrap replicates for estimation / for the held-out bands.
    level : float
        Family-wise level of every decision and level of every interval.
    seed : int or Generator, optional
    progress : callable, optional
        Called with a one-line message per step.
    """
    _check(pm, data)
    if int(max_iter) != max_iter or max_iter < 1:
        raise InvalidParameterError(f"max_iter: expected an integer >= 1, got {max_iter!r}")
    say = progress or (lambda _m: None)
    rng = np.random.default_rng(seed)
    n_est_guess = int(data.n * (1 - holdout))
    nc = auto_n_coef(pm, n_est_guess) if n_coef is None else int(n_coef)
    start, split = check_split(data.n, nc, holdout, need=max(8 * nc * len(pm.inputs), 300))
    lag = min(nc, 50, (split - start) // 10 - 1) if max_lag is None else int(max_lag)
    dither_names = tuple(f"ud:{x}" for x in pm.inputs) if data.dither_kind == "input" else tuple(f"rd:{x}" for x in pm.outputs)
    est = slice(start, split)
    current, iterations, rounds, stopped = pm, [], [], "max_iter"
    eps0 = data.eps - data.eps.mean(axis=1, keepdims=True) if data.eps is not None else None
    for it in range(1, int(max_iter) + 1):
        eps = eps0 if (it == 1 and eps0 is not None) else prediction_error(current.tf_matrix(), data.y, data.u)
        say(f"iteration {it}: find on samples {start}..{split} (θ̂ with {nc} coefficients, {n_boot} replicates)")
        found = find_mismatch(eps[:, est], data.u[:, est], data.dither[:, est], kind=data.dither_kind, n_coef=nc,
                              max_lag=lag, dither_names=dither_names, inputs=pm.inputs, n_boot=n_boot, level=level, seed=rng)
        fits = _name_all(current, found, data, est, lag, level)
        findings = _round_findings(current, found, fits)
        nxt = correct_model(current, fits)
        iterations.append(IterationResult(it, found, findings, nxt, eps[:, est].var(axis=1)))
        rounds.append(findings)
        if not found.any_significant:
            stopped = "clean"
            break
        if not any(f.effects for f in fits.values()):
            stopped = "ambiguous" if (found.ambiguous or fits) else "no_change"
            break
        say(f"iteration {it}: " + "; ".join(e.text for f in findings for e in f.effects))
        current = nxt
    gap = None
    if split < data.n:
        say(f"held-out check on samples {split}..{data.n}")
        n_hold = data.n - split
        gap = held_out_gap(data, pm.tf_matrix(), current.tf_matrix(), split, eps_before=eps0,
                           n_coef=min(nc, n_hold // (4 * len(pm.inputs))), max_lag=min(lag, n_hold // 10 - 1),
                           n_boot=n_boot_gap, level=level, seed=rng)
    return WorkflowResult(findings=combine_findings(pm, rounds), iterations=tuple(iterations), original_model=pm,
                          corrected_model=current, gap=gap, stopped=stopped, dithers=dither_names)
