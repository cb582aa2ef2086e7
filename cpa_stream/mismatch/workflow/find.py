"""*Find*: where model and measurement disagree, per ``(output, input)`` pair, with the evidence (docs/methods.md#find-step).

Two tests, each with a stated family-wise level:

1. Rows: dither cross-correlations of ``eps`` with every dither and their
   portmanteau statistics, Holm-corrected over all pairs
   (:func:`~cpa_stream.mismatch.xcorr.dither_xcorr`). A row without mismatch
   has ``eps_i = v_i``, uncorrelated with every dither *whatever the
   controller does*, so the row test is valid for any controller.
2. Pairs: ``θ̂ = Π̂ Ω̂⁻¹`` with the dither as the instrument
   (:func:`~cpa_stream.mismatch.workflow.theta.estimate_theta`, thesis §4). The raw
   *column* test is not used to attribute: a controller that reacts to its
   dither (a DMC whose prediction sees it) spreads ``u_dj`` over every input,
   ``u = Ω u_d + …`` with ``Ω`` not diagonal, so ``eps_i`` correlates with
   ``u_dj`` through ``θ_ik Ω_kj`` although ``θ_ij = 0``. ``θ̂`` divides ``Ω̂``
   out; its per-coefficient bands (Bonferroni over lags and pairs, at the
   level the caller gives) decide.

A pair is *mismatched* only when its own ``θ̂_ij`` is significant and its row
is flagged; a flagged row in which no pair is significant is *ambiguous*, and
the hold-experiment planner (thesis §3, Results 3–4) is asked for the fewest
experiments that would settle its pairs. Nothing is guessed, and a chance
flag never forces an attribution.
"""
from __future__ import annotations

import numpy as np

from cpa_stream.mismatch.planner import MAX_CANDIDATES, initial_state, plan_experiments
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
    """``(mismatched, ambiguous, experiments)``: confirmed pairs only; flagged rows with none confirmed stay open."""
    if not candidates:
        return frozenset(), frozenset(), ()
    mism = frozenset(confirmed & candidates)
    open_rows = {i for i, _ in candidates} - {i for i, _ in mism}
    amb = frozenset(p for p in candidates if p[0] in open_rows)
    if not amb:
        return mism, frozenset(), ()
    if nu == 1:
        what = "an input dither on u" if kind == "setpoint" else "a longer record or a larger dither"
        return mism, amb, (f"the row is flagged but θ̂ of {inputs[0]} is not significant: collect {what}",)
    result4 = tuple(f"hold every input but {inputs[j]} and excite ud:{inputs[j]} (thesis Result 4)"
                    for j in sorted({j for _, j in amb}))
    if kind == "setpoint" or len(amb) > MAX_CANDIDATES:
        return mism, amb, result4
    state = initial_state(amb, ny, nu)
    try:
        plan = () if state.resolved else plan_experiments(state)
    except ValueError:
        plan = ()
    # the planner trusts the column flags; where they alone "resolve" the row, fall back to Result 4
    return mism, amb, tuple(_describe(e, inputs) for e in plan) or result4


def find_mismatch(
    eps: np.ndarray, u: np.ndarray, dither: np.ndarray, *, kind: str, n_coef: int, max_lag: int,
    dither_names: tuple, inputs: tuple, n_boot: int = 200, level: float = 0.95, seed=None, max_order: int = 20,
    theta_alpha: float | None = None, resample: str = "block",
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
        Bootstrap replicates, family-wise level of the row test, random seed.
    theta_alpha : float, optional
        Per-coefficient level of the ``θ̂`` bands (default: Bonferroni of ``1 − level``).
    resample : {"block", "disturbance"}
        Bootstrap of ``θ̂`` (:func:`~cpa_stream.mismatch.workflow.theta.estimate_theta`).
    """
    ny, nu = eps.shape[0], u.shape[0]
    x = dither_xcorr(eps, dither, max_lag, level=level)
    th = estimate_theta(eps, u, dither, n_coef, n_boot=n_boot, level=level, seed=seed, max_order=max_order,
                        alpha=theta_alpha, resample=resample)
    candidates = frozenset((i, j) for i in x.rows for j in range(nu))
    confirmed = frozenset(p for p in candidates if th.mismatched[p])
    mism, amb, exps = _attribute(candidates, confirmed, ny, nu, kind, inputs)
    return FindResult(xcorr=x, theta=th, evidence=_evidence(x, th, kind, dither_names, inputs),
                      mismatched=mism, ambiguous=amb, experiments=exps)
