"""*Find*: where model and measurement disagree, per ``(output, input)`` pair, with the evidence (docs/methods.md#find-step).

Two tests, each with a stated family-wise level ``1 − level``:

1. The decision: dither cross-correlations of ``eps`` with every dither and
   their portmanteau statistics, Holm-corrected over all pairs
   (:func:`~cpa_stream.mismatch.xcorr.dither_xcorr`). Only pairs in flagged
   rows × flagged columns (input dither) or in flagged rows (set-point dither)
   can be mismatched.
2. The attribution: ``θ̂ = Π̂ Ω̂⁻¹`` with the dither as the instrument and
   disturbance-sieve bootstrap bands (:func:`~cpa_stream.mismatch.workflow.theta.estimate_theta`;
   same estimator as :func:`~cpa_stream.mismatch.closed_loop.closed_loop_theta`, different bootstrap).
   With an input dither the instrument is ``u_d`` itself: ``u = Ω u_d + …``
   with ``Ω₀ = I`` (the controller sees a dither only through the plant), and
   ``eps = θ u + v`` gives ``Π = θ Ω`` exactly as for set-point dither.

A candidate whose ``θ̂`` band excludes zero is *mismatched*. Candidates the
bands cannot separate are *ambiguous*: the hold-experiment planner (docs/methods.md#hold-experiments,
Results 3–4) is asked for the fewest experiments that would settle them, given
what ``θ̂`` already confirmed. Nothing is guessed.
"""
from __future__ import annotations

import numpy as np

from cpa_stream.mismatch.planner import (
    MAX_CANDIDATES,
    CandidateState,
    initial_state,
    plan_experiments,
)
from cpa_stream.mismatch.xcorr import dither_xcorr
from cpa_stream.mismatch.workflow.theta import estimate_theta
from cpa_stream.mismatch.workflow.results import FindResult, PairEvidence

__all__ = ["find_mismatch"]


def _evidence(x, th, kind: str, names: tuple, inputs: tuple) -> dict:
    ny, nu = th.theta.shape[:2]
    out = {}
    for i in range(ny):
        for j in range(nu):
            k = j if kind == "input" else i  # set-point dither: the row's own dither carries the evidence
            outside = np.flatnonzero(np.abs(x.r[i, k]) > x.band)
            out[(i, j)] = PairEvidence(
                i=i, j=j, dither=names[k], q=float(x.q[i, k]), p_value=float(x.p_value[i, k]),
                p_adjusted=float(x.p_adjusted[i, k]), max_lag=x.max_lag, lags_outside_band=tuple(int(v) for v in outside[:12]),
                theta_gain=float(th.gain[i, j]), theta_gain_lo=float(th.gain_lo[i, j]), theta_gain_hi=float(th.gain_hi[i, j]),
                theta_delay=int(th.delay_samples[i, j]), theta_significant=bool(th.mismatched[i, j]),
            )
    return out


def _describe(exp, inputs: tuple) -> str:
    hold = ", ".join(inputs[j] for j in sorted(exp.held)) or "nothing"
    exc = ", ".join(f"ud:{inputs[j]}" for j in sorted(exp.excited))
    return f"hold {hold} at the operating point; excite only {exc}"


def _attribute(candidates: frozenset, confirmed: frozenset, ny: int, nu: int, kind: str, inputs: tuple):
    """``(mismatched, ambiguous, experiments)`` from the flagged candidates and the θ̂-confirmed pairs."""
    if not candidates:
        return frozenset(), frozenset(), ()
    rows = {i for i, _ in candidates}
    if kind == "setpoint" or len(candidates) > MAX_CANDIDATES:
        # no pair-wise excitation: a flagged row without a confirmed pair stays open
        open_rows = rows - {i for i, _ in confirmed}
        amb = frozenset(p for p in candidates if p[0] in open_rows)
        exps = tuple(f"hold every input but {inputs[j]} and excite ud:{inputs[j]} (Result 4)"
                     for j in sorted({j for _, j in amb}))
        return confirmed, amb, exps
    state = initial_state(candidates, ny, nu)
    hyps = frozenset(h for h in state.hypotheses if confirmed <= h)
    if not hyps:  # θ̂ confirmed something the flags cannot explain: trust the flags, keep all open
        hyps = state.hypotheses
    state = CandidateState(ny, nu, state.candidates, hyps)
    if state.resolved:
        return state.mismatched, frozenset(), ()
    try:
        plan = plan_experiments(state)
    except ValueError:
        plan = ()
    return state.mismatched, state.ambiguous, tuple(_describe(e, inputs) for e in plan)


def find_mismatch(
    eps: np.ndarray, u: np.ndarray, dither: np.ndarray, *, kind: str, n_coef: int, max_lag: int,
    dither_names: tuple, inputs: tuple, n_boot: int = 200, level: float = 0.95, seed=None, max_order: int = 20,
) -> FindResult:
    """Localise mismatch on one segment.

    Parameters
    ----------
    eps : ndarray, shape (n_out, N)
    u : ndarray, shape (n_in, N)
    dither : ndarray
        ``u_d`` (n_in, N) when ``kind="input"``, ``r_d`` (n_out, N) when ``kind="setpoint"``
        (then ``n_out == n_in`` is needed to invert ``Ω̂``).
    kind : {"input", "setpoint"}
    n_coef, max_lag : int
        Coefficients of ``θ̂`` and lags of the portmanteau statistic.
    dither_names, inputs : tuple of str
    n_boot, level, seed :
        Sieve-bootstrap replicates, family-wise level, random seed.
    """
    ny, nu = eps.shape[0], u.shape[0]
    x = dither_xcorr(eps, dither, max_lag, level=level)
    th = estimate_theta(eps, u, dither, n_coef, n_boot=n_boot, level=level, seed=seed, max_order=max_order)
    if kind == "input":
        candidates = x.candidates
    else:
        candidates = frozenset((i, j) for i in x.rows for j in range(nu))
    confirmed = frozenset(p for p in candidates if th.mismatched[p])
    mism, amb, exps = _attribute(candidates, confirmed, ny, nu, kind, inputs)
    return FindResult(xcorr=x, theta=th, evidence=_evidence(x, th, kind, dither_names, inputs),
                      mismatched=mism, ambiguous=amb, experiments=exps)
