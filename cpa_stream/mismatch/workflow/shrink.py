"""*Show the gap shrink*: the original and the corrected model on held-out data (docs/methods.md#shrink-step).

Both models predict the *same* measured ``u`` from the first sample of the
record (so the held-out segment starts with settled model states), and are
judged only on the held-out samples, which the estimation never saw:
prediction-error variance per output, the dither-correlation portmanteau test
and the ``θ̂`` gain bands.
"""
from __future__ import annotations

import numpy as np

from cpa_stream.mismatch.xcorr import dither_xcorr
from cpa_stream.mismatch.workflow.data import WorkflowData, prediction_error
from cpa_stream.mismatch.workflow.theta import estimate_theta
from cpa_stream.mismatch.workflow.results import GapResult, GapStats

__all__ = ["gap_stats", "held_out_gap"]


def gap_stats(eps: np.ndarray, u: np.ndarray, dither: np.ndarray, *, n_coef: int, max_lag: int,
              n_boot: int, level: float, seed=None) -> GapStats:
    """Statistics of one model's prediction error on one segment."""
    x = dither_xcorr(eps, dither, max_lag, level=level)
    th = estimate_theta(eps, u, dither, n_coef, n_boot=n_boot, level=level, seed=seed)
    flagged = frozenset((int(i), int(k)) for i, k in np.argwhere(x.flagged))
    return GapStats(eps_var=eps.var(axis=1), q=x.q, p_adjusted=x.p_adjusted, flagged=flagged,
                    theta_gain=th.gain, theta_gain_lo=th.gain_lo, theta_gain_hi=th.gain_hi,
                    theta_significant=th.mismatched)


def held_out_gap(data: WorkflowData, before_tf, after_tf, split: int, *, eps_before=None, n_coef: int, max_lag: int,
                 n_boot: int = 100, level: float = 0.95, seed=None) -> GapResult:
    """Before/after on samples ``split:`` of ``data``.

    ``eps_before`` (whole record) is the measured prediction error when the data
    carried one; otherwise it is recomputed with ``before_tf``.
    """
    rng = np.random.default_rng(seed)
    e0 = prediction_error(before_tf, data.y, data.u) if eps_before is None else eps_before
    e1 = prediction_error(after_tf, data.y, data.u)
    seg = slice(split, None)
    kw = dict(n_coef=n_coef, max_lag=max_lag, n_boot=n_boot, level=level)
    before = gap_stats(e0[:, seg], data.u[:, seg], data.dither[:, seg], seed=rng, **kw)
    after = gap_stats(e1[:, seg], data.u[:, seg], data.dither[:, seg], seed=rng, **kw)
    t = data.t0_s + data.ts_s * np.array([split, data.n - 1])
    return GapResult(before=before, after=after, n_samples=data.n - split, start_s=float(t[0]), end_s=float(t[1]))
