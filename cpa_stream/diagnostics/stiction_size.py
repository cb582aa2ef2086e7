"""Stiction size (S, J) from routine OP/PV data: a Hammerstein fit by separable least squares and grid search.

Jelali, "Estimation of valve stiction in control loops using separable
least-squares and global search algorithms", J. Process Control 18 (2008)
632–642. The loop is a Hammerstein system: the controller output ``u`` (OP)
drives the (S, J) valve of Choudhury, Thornhill & Shah (2005)
(:class:`cpa_stream.sim.stiction.ValveState`), whose unmeasured position ``m``
drives a linear process. For each candidate ``(S, J)`` the valve is replayed on
the recorded OP, and the linear part is a least-squares ARX fit in differences
(differences: a drifting load does not bias the fit)::

    Δy_t = Σ_{i=1..na} a_i Δy_{t−i} + Σ_{k=1..nb} b_k Δm_{t−k}(S, J) + c + ε_t

The linear parameters are eliminated in closed form (the ``Δy`` lags are
projected out once, the ``Δm`` block per candidate), leaving the residual sum
of squares ``RSS(S, J)``; a coarse grid over ``0 < S ≤ 1.5 × OP range`` and
``0 ≤ J ≤ S`` is searched, then a fine grid around the best point. The 95 %
intervals are profile-likelihood sets: with Gaussian residuals
``N log(RSS(S, J)/RSS_min) ~ χ²`` and the set of ``J`` whose profile
``min_S RSS`` stays within ``χ²₁(0.95) = 3.84`` is the set for ``J``
(likewise for ``S``). The replayed valve is discontinuous in (S, J) and the
residuals are autocorrelated, so that set is far too narrow (often one grid
point). The reported interval is therefore a **batch-means** interval from the
estimates on ``segments`` contiguous segments of the window: with ``K`` finite
segment estimates of standard deviation ``s_K``, the window's estimate (from
``K`` times the data) has a standard error of about ``s_K/√K``, and the
interval is ``Ŝ ± t_{K−1}(0.975)·s_K/√K`` (the method of batch means for
dependent data; Schmeiser, Operations Research 30 (1982) 556), clipped to
``S ≥ 0`` and ``0 ≤ J``. With fewer than two finite segment estimates it falls
back to the profile set widened to them, which is too narrow; ``interval``
says which was used.

The replayed valve starts moving in the direction of the first OP move, so it is
in step with the real valve after the first reversal; the first ``warmup``
samples are left out of the fit. What the simulated panel shows
(``docs/diagnostics.md#stiction-size``): S is found within a few per cent; J is
weakly identified from closed-loop data and biased low, its interval wide.

Examples
--------
>>> from cpa_stream.sim.stiction import simulate_valve_loop
>>> d = simulate_valve_loop(3.0, 1.5, 3000, seed=0, walk_std=0.005)
>>> fit = fit_stiction_size(d["op"][0], d["pv"][0])
>>> fit.estimable, round(fit.s / 3.0, 1)
(True, 1.0)
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cpa_stream.errors import InvalidParameterError
from cpa_stream.sim.stiction import ValveState

__all__ = ["StictionSizeFit", "fit_stiction_size", "replay_valve"]

_CHI2_1_95 = 3.841458820694124      # χ²₁(0.95): the profile-likelihood cut


@dataclass(frozen=True)
class StictionSizeFit:
    """The (S, J) Hammerstein fit of one window.

    Attributes
    ----------
    estimable : bool
        The fit found a valve nonlinearity (best S > 0 and better than linear by ``min_lr``).
    s, j : float
        Dead band + stick band and slip jump, OP units (NaN when not estimable).
    s_interval, j_interval : tuple of float
        95 % batch-means intervals from the segment estimates, or the profile set widened to them
        when fewer than two segments are estimable (see module docstring and ``interval``).
    s_segments, j_segments : tuple of float
        The estimates on each segment (NaN: not estimable there).
    lr_linear : float
        ``N log(RSS_linear / RSS_min)``: how much better the valve explains the PV than a linear OP→PV model.
    n : int
        Samples in the fit.
    reason : str
        Why not estimable, or the numbers behind the estimate.
    """

    estimable: bool
    s: float
    j: float
    s_interval: tuple[float, float]
    j_interval: tuple[float, float]
    lr_linear: float
    n: int
    reason: str = ""
    s_segments: tuple[float, ...] = ()
    j_segments: tuple[float, ...] = ()
    method: str = "jelali2008"
    interval: str = "batch_means"    #: or "profile" (fewer than two estimable segments: too narrow)

    def to_dict(self) -> dict:
        def clean(v):
            return None if isinstance(v, float) and not math.isfinite(v) else v
        return {k: ([clean(float(x)) for x in v] if isinstance(v, tuple) else clean(v))
                for k, v in self.__dict__.items()}

    def describe(self) -> str:
        """``S ≈ 3.0 [2.9, 3.1], J ≈ 0.6 [0.3, 1.2] (OP units)``."""
        if not self.estimable:
            return ""
        (sl, sh), (jl, jh) = self.s_interval, self.j_interval
        return f"S ≈ {self.s:.2g} [{sl:.2g}, {sh:.2g}], J ≈ {self.j:.2g} [{jl:.2g}, {jh:.2g}] (OP units)"


def replay_valve(op, s, j) -> np.ndarray:
    """Valve positions ``(G, N)`` of the recorded OP ``(N,)`` through ``G`` candidate (S, J) valves.

    Each starts moving in the direction of the first OP change (see module docstring).

    >>> replay_valve([0.0, 1.0, 2.0, 1.5, 1.0, 0.0], [1.0], [0.0])[0].tolist()
    [-0.5, 0.5, 1.5, 1.5, 1.5, 0.5]
    """
    op = np.asarray(op, dtype=float)
    s, j = np.atleast_1d(np.asarray(s, dtype=float)), np.atleast_1d(np.asarray(j, dtype=float))
    moves = np.flatnonzero(np.diff(op))
    first = float(np.sign(op[moves[0] + 1] - op[0])) if moves.size else 0.0
    valve = ValveState(s, j, direction=first)
    out = np.empty((s.size, op.size))
    for t, x in enumerate(op):
        out[:, t] = valve(x)
    return out


def _rss(dy: np.ndarray, dm: np.ndarray, na: int, nb: int, start: int) -> tuple[np.ndarray, int]:
    """RSS of the ARX fit of ``dy`` on its ``na`` lags and ``nb`` lags of each row of ``dm`` (G, N)."""
    p = max(na, nb, start)
    n = dy.size
    y = dy[p:]
    z = np.column_stack([dy[p - i:n - i] for i in range(1, na + 1)] + [np.ones(n - p)])
    q, _ = np.linalg.qr(z)
    yr = y - q @ (q.T @ y)
    # row t of the window view holds dm[t−nb .. t−1]: the nb lags of sample t (order irrelevant to the RSS)
    x = np.lib.stride_tricks.sliding_window_view(dm[:, p - nb:n - 1], nb, axis=1)       # (G, n−p, nb)
    qx = np.matmul(q.T, x)                                                               # (G, k, nb)
    gram = np.matmul(x.transpose(0, 2, 1), x) - np.matmul(qx.transpose(0, 2, 1), qx)
    gram += 1e-10 * np.trace(gram, axis1=1, axis2=2)[:, None, None] * np.eye(nb) + 1e-300 * np.eye(nb)
    b = np.matmul(yr, x)                                                                 # = x_rᵀ y_r (y_r ⟂ q)
    beta = np.linalg.solve(gram, b[..., None])[..., 0]
    return np.maximum(yr @ yr - np.einsum("gk,gk->g", b, beta), 1e-300), y.size


def _profile(values: np.ndarray, rss: np.ndarray, n: int) -> tuple[float, float]:
    keep = n * np.log(rss / rss.min()) <= _CHI2_1_95
    return float(values[keep].min()), float(values[keep].max())


def fit_stiction_size(op, pv, *, na: int = 10, nb: int = 15, warmup: int | None = None,
                      coarse: tuple[int, int] = (16, 6), fine: tuple[int, int] = (9, 21),
                      min_lr: float = 100.0, segments: int = 3) -> StictionSizeFit:
    """Hammerstein (S, J) fit of one self-regulating loop window (see module docstring).

    Parameters
    ----------
    op, pv : array_like, shape (N,)
        Controller output and process variable, N >= 200 and finite.
    na, nb : int
        ARX orders: PV lags and valve-position lags (nb covers the dead time and the process lag).
    warmup : int, optional
        Samples left out while the replayed valves fall in step (default ``min(N // 10, 300)``).
    coarse, fine : (int, int)
        Grid sizes (S values, J values) of the two passes.
    min_lr : float
        The valve must beat a linear OP→PV model by this likelihood ratio to be called estimable. The
        ratio is not χ²-distributed here (grid search, a model discontinuous in its parameters, closed
        loop): 100 is about its 95 % point on the linear loops of ``benchmarks/stiction_size.py``.
    segments : int
        Contiguous segments refitted for the interval (0: profile set only; segments shorter than 600 samples
        are not fitted).

    Returns
    -------
    StictionSizeFit
    """
    u, y = np.asarray(op, dtype=float), np.asarray(pv, dtype=float)
    if u.ndim != 1 or u.shape != y.shape or u.size < 200 or not (np.all(np.isfinite(u)) and np.all(np.isfinite(y))):
        raise InvalidParameterError(f"op, pv: expected two 1-D finite arrays of one length >= 200, got shapes "
                                    f"{u.shape}, {y.shape}")
    warmup = min(u.size // 10, 300) if warmup is None else int(warmup)
    span = float(np.ptp(u))
    nan2 = (float("nan"), float("nan"))
    if span <= 0:
        return StictionSizeFit(False, float("nan"), float("nan"), nan2, nan2, 0.0, 0, "the OP does not move")
    dy = np.diff(y)

    def rss_of(s, j):
        return _rss(dy, np.diff(replay_valve(u, s, j), axis=1), na, nb, warmup)

    s1, f1 = np.meshgrid(np.linspace(1.5 * span / coarse[0], 1.5 * span, coarse[0]),
                         np.linspace(0.0, 1.0, coarse[1]), indexing="ij")
    s_c, j_c = np.r_[0.0, s1.ravel()], np.r_[0.0, (s1 * f1).ravel()]        # candidate 0: linear
    rss_c, n = rss_of(s_c, j_c)
    best = int(np.argmin(rss_c[1:])) + 1
    step = 1.5 * span / coarse[0]
    s_f = np.linspace(max(s_c[best] - step, step / 4), s_c[best] + step, fine[0])
    j_f = np.linspace(0.0, s_f[-1], fine[1])
    sg, jg = (a.ravel() for a in np.meshgrid(s_f, j_f, indexing="ij"))
    ok = jg <= sg
    sg, jg = sg[ok], jg[ok]
    rss_f, _ = rss_of(sg, jg)
    k = int(np.argmin(rss_f))
    lr = float(n * np.log(rss_c[0] / rss_f[k]))
    if lr < min_lr:
        return StictionSizeFit(False, float("nan"), float("nan"), nan2, nan2, lr, n,
                               f"no valve nonlinearity: likelihood ratio {lr:.3g} against linear < {min_lr:g}")
    prof_j = np.array([rss_f[jg == v].min() for v in j_f if np.any(jg == v)])
    prof_s = np.array([rss_f[sg == v].min() for v in s_f])
    j_int = _profile(np.array([v for v in j_f if np.any(jg == v)]), prof_j, n)
    s_int = _profile(s_f, prof_s, n)
    s_seg, j_seg = _segment_fits(u, y, segments, na=na, nb=nb, coarse=coarse, fine=fine,
                                 min_lr=min_lr / max(segments, 1))      # the ratio grows with N
    s_hat, j_hat = float(sg[k]), float(jg[k])
    s_bm, j_bm = _batch_means(s_hat, s_seg), _batch_means(j_hat, j_seg)
    if s_bm is not None and j_bm is not None:
        s_int, j_int, how = s_bm, j_bm, "batch_means"
    else:
        s_int = (float(np.nanmin([s_int[0], *s_seg])), float(np.nanmax([s_int[1], *s_seg])))
        j_int = (float(np.nanmin([j_int[0], *j_seg])), float(np.nanmax([j_int[1], *j_seg])))
        how = "profile"
    return StictionSizeFit(True, s_hat, j_hat, s_int, j_int, lr, n,
                           f"Hammerstein fit: likelihood ratio {lr:.3g} against linear over {n} samples",
                           s_seg, j_seg, interval=how)


def _batch_means(estimate: float, segments: tuple[float, ...], level: float = 0.95) -> tuple[float, float] | None:
    """``estimate ± t_{K−1}·sd/√K`` over the K finite segment estimates, clipped at 0; None when K < 2.

    >>> lo, hi = _batch_means(3.0, (2.9, 3.1, 3.0))
    >>> round(lo, 3), round(hi, 3)
    (2.752, 3.248)
    """
    from scipy import stats

    x = np.asarray([v for v in segments if math.isfinite(v)], dtype=float)
    if x.size < 2:
        return None
    half = float(stats.t.ppf(0.5 + level / 2, x.size - 1) * x.std(ddof=1) / math.sqrt(x.size))
    return max(0.0, estimate - half), estimate + half


def _segment_fits(u, y, segments, **kw) -> tuple[tuple[float, ...], tuple[float, ...]]:
    if segments < 2 or u.size // segments < 600:
        return (), ()
    fits = [fit_stiction_size(a, b, segments=0, **kw)
            for a, b in zip(np.array_split(u, segments), np.array_split(y, segments))]
    return tuple(f.s for f in fits), tuple(f.j for f in fits)
