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
of squares ``RSS(S, J)``. A coarse grid over ``0 < S ≤ 1.5 × OP range`` and
``0 ≤ J ≤ S`` is searched, then a fine grid around the best point, with cheap
``screen`` orders (they also give the likelihood ratio against linear); the
estimate then follows the narrow ridge of ``RSS`` in S and scans J with orders
``na, nb`` high enough that ``1/A`` can stand in for the noise model, without
which the direct closed-loop fit biases J low (``docs/methods.md#stiction-size``
has the tests behind both). The 95 %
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

The real valve's state at the window start is unknown: each candidate is
replayed started moving up and moving down and the better kept, and the first
``warmup`` samples are left out of the fit. What the simulated panel shows
(``docs/diagnostics.md#stiction-size``): S is found within about 1 %; J without
bias where J = S/5 but 4–12 % of S low where J = S/2, its interval wide.

Examples
--------
>>> from cpa_stream.sim.stiction import simulate_valve_loop
>>> d = simulate_valve_loop(3.0, 1.5, 3000, seed=0, walk_std=0.005)
>>> fit = fit_stiction_size(d["op"][0], d["pv"][0], segments=0)
>>> fit.estimable, round(fit.s / 3.0, 1)
(True, 1.0)
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numba
import numpy as np

from cpa_stream.errors import InvalidParameterError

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
        """``S ≈ 3.0 [2.9, 3.1], J ≈ 0.6 [0.3, 1.2] (OP units; J may read low)``.

        J may read low: by 4–12 % of S where J = S/2 on the simulated panel (``docs/diagnostics.md#stiction-size``).
        """
        if not self.estimable:
            return ""
        (sl, sh), (jl, jh) = self.s_interval, self.j_interval
        return (f"S ≈ {self.s:.2g} [{sl:.2g}, {sh:.2g}], J ≈ {self.j:.2g} [{jl:.2g}, {jh:.2g}] "
                "(OP units; J may read low)")


def replay_valve(op, s, j, direction=None) -> np.ndarray:
    """Valve positions ``(G, N)`` of the recorded OP ``(N,)`` through ``G`` candidate (S, J) valves.

    Each starts moving in ``direction`` (±1, one per candidate or one for all; default: the direction of
    the first OP change, see module docstring). The compiled twin of
    :class:`cpa_stream.sim.stiction.ValveState` (equal to it, tested).

    >>> replay_valve([0.0, 1.0, 2.0, 1.5, 1.0, 0.0], [1.0], [0.0])[0].tolist()
    [-0.5, 0.5, 1.5, 1.5, 1.5, 0.5]
    """
    op = np.ascontiguousarray(op, dtype=float)
    direction = _first_direction(op) if direction is None else direction
    s, j, d = (np.ascontiguousarray(a) for a in np.broadcast_arrays(
        *(np.atleast_1d(np.asarray(a, dtype=float)) for a in (s, j, direction))))
    return _replay(op, s, j, d)


def _first_direction(op: np.ndarray) -> float:
    moves = np.flatnonzero(np.diff(op))
    return float(np.sign(op[moves[0] + 1] - op[0])) if moves.size else 0.0


@numba.njit(cache=True, nogil=True)
def _replay(op, s, j, start):  # pragma: no cover (compiled; tested through replay_valve against ValveState)
    out = np.empty((s.size, op.size))
    for g in range(s.size):
        half, first = (s[g] - j[g]) / 2.0, start[g]
        x_prev = op[0]
        pos = x_prev - first * half
        stuck, x_ss, d_stop, d_move = first == 0.0, x_prev, 0.0, first
        out[g, 0] = pos
        for t in range(1, op.size):
            x = op[t]
            d = np.sign(x - x_prev)
            if not stuck and (d == 0.0 or d != d_move):
                x_ss, d_stop, stuck = x_prev, d_move, True
            delta = x - x_ss
            ddir = np.sign(delta)
            slip = stuck and abs(delta) > (j[g] if (ddir == d_stop and d_stop != 0.0) else s[g])
            if not stuck or slip:
                direction = ddir if slip else d
                pos = x - direction * half
                d_move = direction
                stuck = False
            x_prev = x
            out[g, t] = pos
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
    try:
        beta = np.linalg.solve(gram, b[..., None])[..., 0]
    except np.linalg.LinAlgError:   # a candidate valve that (nearly) never moves: its block is rounding noise
        beta = np.matmul(np.linalg.pinv(gram, hermitian=True), b[..., None])[..., 0]
    # the RSS of the residual itself, not yᵀy − bᵀβ: where the Gram matrix is rounding noise (a valve
    # that barely moves) β is garbage, and the difference form could then read as a perfect fit
    resid = yr - np.einsum("gtk,gk->gt", x, beta) + (q @ np.einsum("gjk,gk->gj", qx, beta).T).T
    return np.maximum(np.einsum("gt,gt->g", resid, resid), 1e-300), y.size


def _rss_chunked(dy, u, s, j, d, na, nb, start, chunk: int = 64, integrating: bool = False):
    """:func:`_rss` of the replayed candidates ``(s, j)`` started in ``d``, ``chunk`` at a time (G × N × nb lags).

    The input is the valve position's change ``Δm``; for an ``integrating`` process the position ``m``
    itself (``Δy = K m`` delayed), its row dropped to keep the ``Δy`` alignment.
    """
    m = replay_valve(u, s, j, d)
    # the position centred: the constant is fitted anyway, and a level far from 0 would cancel in the Gram matrix
    dm = m[:, 1:] - m[:, 1:].mean(axis=1, keepdims=True) if integrating else np.diff(m, axis=1)
    parts = [_rss(dy, dm[a:a + chunk], na, nb, start) for a in range(0, dm.shape[0], chunk)]
    return np.concatenate([r for r, _ in parts]), parts[0][1]


def _refine(rss_of, rss_screen, s0: float, j0: float, ds: float, points: int, dirs: np.ndarray, seeds=()):
    """Coordinate search of the (S, J) minimum on the S ridge, ``points`` S values over ``s0 ± 1.5 ds``.

    The slip times after a reversal change when S crosses one of the OP's increments, so ``RSS`` has a
    ridge in S a fraction of a per cent wide, narrower than any affordable 2-D grid; off it a smaller J
    fits better. An S scan (at ``j0`` and ``S/2``, from each start in ``dirs``, with the cheap ``rss_screen``:
    where the ridge lies is set by the slip times, not by the ARX orders), then :func:`_polish`; the
    ``seeds`` (the segment estimates) are polished too, each from its better start, and the lowest
    ``RSS`` of the whole window wins (the grid can lead to a neighbouring ridge). Returns
    ``(s, j, s_profile_set, j_profile_set)``.
    """
    s_grid = np.linspace(max(s0 - 1.5 * ds, ds / 8), s0 + 1.5 * ds, points)
    fr = np.r_[min(j0 / s0, 1.0), 0.5]
    sg, jg = np.tile(np.repeat(s_grid, 2), dirs.size), np.tile((s_grid[:, None] * fr).ravel(), dirs.size)
    dg = np.repeat(dirs, 2 * points)
    r, _ = rss_screen(sg, jg, dg)
    n = rss_of(sg[:1], jg[:1], dg[:1])[1]
    res = s_grid[1] - s_grid[0]
    best = _polish(rss_of, float(sg[np.argmin(r)]), None, res, float(dg[np.argmin(r)]), n)
    seeds = [(a, b) for a, b in seeds if math.isfinite(a) and math.isfinite(b) and a > 0]
    if seeds:
        sa, ja = np.repeat([a for a, _ in seeds], dirs.size), np.repeat([b for _, b in seeds], dirs.size)
        rs, _ = rss_of(sa, ja, np.tile(dirs, len(seeds)))
        for i in range(len(seeds)):
            k = i * dirs.size + int(np.argmin(rs[i * dirs.size:(i + 1) * dirs.size]))
            best = min(best, _polish(rss_of, float(sa[k]), float(ja[k]), res, float(np.tile(dirs, len(seeds))[k]), n))
    return best[1:]


def _polish(rss_of, s_hat: float, j_hat: float | None, res: float, d: float, n: int):
    """J scan ``0..S`` (skipped when ``j_hat`` is given), S scan ``±10 res`` at that J, J scan again.

    Returns ``(RSS, s, j, s_profile_set, j_profile_set)``.
    """
    def j_scan(s_at):
        j_grid = np.linspace(0.0, s_at, 41)
        rj, _ = rss_of(np.full(j_grid.size, s_at), j_grid, d)
        return float(j_grid[np.argmin(rj)]), j_grid, rj

    if j_hat is None:
        j_hat = j_scan(s_hat)[0]
    s_near = s_hat + res * np.arange(-10, 11)
    s_near = s_near[s_near >= max(j_hat, res)]
    rs, _ = rss_of(s_near, np.full(s_near.size, j_hat), d)
    s_hat = float(s_near[np.argmin(rs)])
    j_hat, j_grid, rj = j_scan(s_hat)
    return float(rj.min()), s_hat, j_hat, _profile(s_near, rs, n), _profile(j_grid, rj, n)


def _profile(values: np.ndarray, rss: np.ndarray, n: int) -> tuple[float, float]:
    keep = n * np.log(rss / rss.min()) <= _CHI2_1_95
    return float(values[keep].min()), float(values[keep].max())


def fit_stiction_size(op, pv, *, na: int = 30, nb: int = 40, screen: tuple[int, int] = (10, 15),
                      warmup: int | None = None, coarse: tuple[int, int] = (16, 6), fine: tuple[int, int] = (9, 21),
                      ridge: int = 121, starts: Literal["both", "first"] = "both", min_lr: float = 100.0,
                      segments: int = 3, integrating: bool = False) -> StictionSizeFit:
    """Hammerstein (S, J) fit of one loop window (see module docstring).

    Parameters
    ----------
    op, pv : array_like, shape (N,)
        Controller output and process variable, N >= 200 and finite.
    na, nb : int
        ARX orders of the estimate (PV lags, valve-position lags). High enough that ``1/A`` can stand in
        for the noise model: the direct closed-loop fit is consistent only then (nb ≥ na + the dead time).
    screen : (int, int)
        ARX orders of the grid search and of the likelihood ratio against linear (cheap; the ratio's
        ``min_lr`` was calibrated with them).
    ridge : int
        S values of the ridge scan that refines the grid minimum with the ``na, nb`` criterion
        (0: report the grid minimum, the estimator before the refinement).
    starts : {"both", "first"}
        Start states of the replayed valves: moving up and moving down, the better kept per candidate
        (the real valve's state at the window start is unknown, and from the wrong one a replay can stay
        out of step for the whole window), or only the direction of the first OP move.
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
    integrating : bool
        An integrating process (a level): ``Δy`` is regressed on lags of the valve position ``m``, not of
        ``Δm`` (differenced, an integrating process is a self-regulating one driven by ``m``).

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

    def rss_of(s, j, d, orders=screen):
        return _rss_chunked(dy, u, s, j, d, *orders, warmup, integrating=integrating)

    dirs = np.array([1.0, -1.0]) if starts == "both" else np.array([_first_direction(u)])
    s1, f1 = np.meshgrid(np.linspace(1.5 * span / coarse[0], 1.5 * span, coarse[0]),
                         np.linspace(0.0, 1.0, coarse[1]), indexing="ij")
    s_c, j_c = np.r_[0.0, s1.ravel()], np.r_[0.0, (s1 * f1).ravel()]        # candidate 0: linear
    rss_c, n = rss_of(np.tile(s_c, dirs.size), np.tile(j_c, dirs.size), np.repeat(dirs, s_c.size))
    best = int(np.argmin(np.where(np.tile(s_c, dirs.size) > 0, rss_c, np.inf)))
    step = 1.5 * span / coarse[0]
    s0 = s_c[best % s_c.size]
    s_f = np.linspace(max(s0 - step, step / 4), s0 + step, fine[0])
    j_f = np.linspace(0.0, s_f[-1], fine[1])
    sg, jg = (a.ravel() for a in np.meshgrid(s_f, j_f, indexing="ij"))
    ok = jg <= sg
    sg, jg = np.tile(sg[ok], dirs.size), np.tile(jg[ok], dirs.size)
    dg = np.repeat(dirs, sg.size // dirs.size)
    rss_f, _ = rss_of(sg, jg, dg)
    k = int(np.argmin(rss_f))
    lr = float(n * np.log(rss_c[0] / rss_f[k]))
    if lr < min_lr:
        return StictionSizeFit(False, float("nan"), float("nan"), nan2, nan2, lr, n,
                               f"no valve nonlinearity: likelihood ratio {lr:.3g} against linear < {min_lr:g}")
    s_seg, j_seg = _segment_fits(u, y, segments, na=na, nb=nb, screen=screen, coarse=coarse, fine=fine,
                                 ridge=ridge, starts=starts, min_lr=min_lr / max(segments, 1),  # the ratio grows with N
                                 integrating=integrating)
    if ridge:
        s_hat, j_hat, s_int, j_int = _refine(lambda a, b, d: rss_of(a, b, d, (na, nb)), rss_of, float(sg[k]),
                                             float(jg[k]), float(s_f[1] - s_f[0]), ridge, dirs, zip(s_seg, j_seg))
    else:
        prof_j = np.array([rss_f[(jg == v) & (dg == dg[k])].min() for v in j_f if np.any(jg == v)])
        prof_s = np.array([rss_f[(sg == v) & (dg == dg[k])].min() for v in s_f])
        j_int = _profile(np.array([v for v in j_f if np.any(jg == v)]), prof_j, n)
        s_int = _profile(s_f, prof_s, n)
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
