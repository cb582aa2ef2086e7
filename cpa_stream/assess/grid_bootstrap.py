"""Grid bootstrap of the Harris index by test inversion (Hansen 1999; docs/methods.md#grid-bootstrap).

The residual bootstrap draws every replicate from the *estimated* loop. On a
persistent loop the estimator's bias and spread both grow with ξ, so a window
whose ξ̂ came out low gets a bootstrap that is too narrow and biased too little,
and its interval misses the truth from below (docs/validation.md#fast-double-bootstrap).
Hansen's (1999) grid bootstrap removes that dependence on the estimate: for each
candidate value ``θ`` on a grid it draws the replicates from the model *closest
to the window with ξ = θ*, and keeps every ``θ`` at which the observed ξ̂ is not
in a tail of its own bootstrap distribution.

For each grid point ``θ_j`` (on the scale ``u = log(ξ − 1)``):

1. **Constrained fit.** The window's AR(p) (its AIC order ``p``, the regression
   sample of its own fit) refitted by least squares under ``log(ξ(a) − 1) = u_j``.
   The residual sum of squares is quadratic in ``a``,
   ``RSS(a) = RSS(â) + (a − â)ᵀ XᵀX (a − â)``, so the constrained fit is the
   point of the constraint surface nearest ``â`` in the metric ``XᵀX``; it is
   found by sequential quadratic programming (the constraint linearised at the
   current point, the quadratic minimised on that plane, the step halved while the
   model is unstable), warm-started from the neighbouring grid point.
2. **Replicates.** ``B_g`` residual-bootstrap series from that model, resampling
   its own centred residuals, refitted as the window was (AIC re-selected on
   every replicate, or the fixed order): the vectorised lag-product kernel of
   :func:`cpa_stream.assess.replicates.shared_model_products`.
3. **Quantiles.** The ``α/2`` and ``1 − α/2`` quantiles of ``log(ξ̂* − 1)``.

The quantile functions are smoothed across the grid by a local-linear
(Gaussian-kernel) fit, which pools the Monte Carlo noise of neighbouring grid
points, and the interval is the set of
``u`` with ``q_{α/2}(u) ≤ log(ξ̂ − 1) ≤ q_{1−α/2}(u)``, found by linear
interpolation on a fine grid. The statistic is ξ̂ itself: a quantile inversion
is the same on any increasing scale, so the interval respects transformations;
the log scale only makes the grid and the smoothing near-linear. Where a limit
lies within two grid spacings of an end, or beyond it, the grid is extended
(at most twice, by a third of its points), then the
smoothed line extrapolated, at most one grid span beyond the end.

Cost: ``G · B_g`` replicate refits (12 × 199 by default, about 2.4 times the
default route's B = 1000, more where the grid is extended) plus ``G`` small
constrained fits; 5–9× the default route end to end at N = 1000
(docs/validation.md#grid-bootstrap).

Examples
--------
>>> import numpy as np
>>> from scipy.signal import lfilter
>>> y = lfilter([1.0], [1.0, -0.8], np.random.default_rng(0).standard_normal(300))
>>> fit = constrained_ar_fit(y - y.mean(), order=1, hold_back=1, target_xi=2.0, delay_samples=1)
>>> round(float(harris_index(fit.ar, delay_samples=1)), 9)
2.0
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from cpa_stream.assess.indices import closed_loop_indices, harris_index  # noqa: F401  (harris_index: the doctest)
from cpa_stream.assess.replicates import shared_model_products
from cpa_stream.assess.resample_indices import resample_indices
from cpa_stream.checks import check_int
from cpa_stream.errors import InsufficientDataError, InvalidParameterError
from cpa_stream.models.ar import fit_ar_products
from cpa_stream.models.ar_select import select_ar_order_products
from cpa_stream.models.lagpoly import is_stable

__all__ = ["ConstrainedFit", "GridDraws", "constrained_ar_fit", "grid_draws", "grid_invert", "GRID_POINTS",
           "GRID_REPS", "GRID_BANDWIDTH"]

#: default grid points ``G`` and replicates per point ``B_g`` (docs/validation.md#grid-bootstrap)
GRID_POINTS = 12
GRID_REPS = 199
#: local-linear bandwidth of the quantile smoothing, in grid spacings
GRID_BANDWIDTH = 1.5
#: the grid spans the pilot interval widened by this fraction of its width on each side
_WIDEN = 0.3
#: width of the pilot interval on the log scale is clamped to this range
_WIDTH_RANGE = (0.05, 6.0)
_MAX_EXTEND = 2
_FLOOR = 1e-12


def _u(xi):
    return np.log(np.maximum(np.asarray(xi, float) - 1.0, _FLOOR))


@dataclass(frozen=True)
class ConstrainedFit:
    """Least-squares AR fit under ``ξ(a) = θ``.

    Attributes
    ----------
    ar : ndarray, shape (p+1,)
        Monic lag polynomial of the constrained fit.
    resid : ndarray
        Its one-step residuals over the regression sample.
    rss_increase : float
        ``RSS(a) − RSS(â)`` (≥ 0): the price of the constraint.
    iterations : int
    converged : bool
    """

    ar: np.ndarray
    resid: np.ndarray
    rss_increase: float
    iterations: int
    converged: bool


def _design(x: np.ndarray, order: int, hold_back: int) -> tuple[np.ndarray, np.ndarray]:
    n = x.size
    y = x[hold_back:]
    cols = [x[hold_back - k: n - k] for k in range(1, order + 1)]
    return y, np.column_stack(cols)


class _Problem:
    """The window's regression ``Y + X a = e`` and its unconstrained LS solution."""

    def __init__(self, x: np.ndarray, order: int, hold_back: int, delay_samples: int):
        self.y, self.x = _design(np.asarray(x, float), order, hold_back)
        self.gram = self.x.T @ self.x
        self.a_hat = -np.linalg.solve(self.gram, self.x.T @ self.y)
        self.g_inv = np.linalg.inv(self.gram)
        self.delay = delay_samples
        self.p = order

    def u_of(self, a: np.ndarray) -> np.ndarray:
        """``log(ξ − 1)`` of the rows of ``a`` (coefficients without the leading 1); NaN where unstable.

        ``Σψ² = 1/∏(1 − κ_i²)`` from the reflection coefficients ``κ`` (the AR case of
        :func:`cpa_stream.assess.indices.sum_psi_squared`), the head ``Σ_{i<b} ψ_i²`` by the
        recursion: the constrained fit evaluates this some hundred times per grid point.
        """
        a = np.atleast_2d(a)
        rows, p = a.shape
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            ks = np.empty((rows, p))   # step-down (cpa_stream.models.lagpoly.step_down, without its checks)
            cur = a.copy()
            for m in range(p, 0, -1):
                k = cur[:, m - 1].copy()
                ks[:, m - 1] = k
                if m > 1:
                    cur = (cur[:, : m - 1] - k[:, None] * cur[:, m - 2 :: -1]) / (1.0 - k**2)[:, None]
            stable = np.all(np.abs(ks) < 1.0, axis=1)
            total = 1.0 / np.prod(1.0 - ks**2, axis=1)
            psi = np.zeros((rows, self.delay))
            psi[:, 0] = 1.0
            for k in range(1, self.delay):
                m = min(k, p)
                psi[:, k] = -np.einsum("ri,ri->r", a[:, :m], psi[:, k - 1::-1][:, :m])
            head = np.sum(psi**2, axis=1)
            u = np.log(np.maximum(total / head - 1.0, _FLOOR))
        return np.where(stable & np.isfinite(u), u, np.nan)

    def grad(self, a: np.ndarray) -> np.ndarray:
        """Central-difference gradient of ``u`` at ``a`` (one batched evaluation)."""
        h = 1e-6 * np.maximum(1.0, np.abs(a))
        vals = self.u_of(np.vstack([a[None, :] + np.diag(h), a[None, :] - np.diag(h)]))
        return (vals[: a.size] - vals[a.size:]) / (2.0 * h)

    def fit(self, target_u: float, start: np.ndarray | None, tol: float = 1e-10, max_iter: int = 8) -> ConstrainedFit:
        """A few SQP steps towards the nearest point of the constraint, then the constraint met exactly.

        The SQP step minimises the quadratic RSS on the constraint linearised at the
        current point. ``u`` is far from linear near the unit circle, where the slow
        loops live, and the full SQP iteration can stall there; since any constrained
        estimate that meets the constraint serves the grid bootstrap (the nuisance
        directions only need to be estimated under the null), the last step instead
        solves ``u(a + s d) = target`` for the scalar ``s`` along the minimum-RSS
        direction ``d = (XᵀX)⁻¹ ∇u(a)`` (Brent's method).
        """
        a = self.a_hat.copy() if start is None else np.asarray(start, float).copy()
        u_a = float(self.u_of(a)[0])
        if not math.isfinite(u_a):
            a, u_a = self.a_hat.copy(), float(self.u_of(self.a_hat)[0])
        it = 0
        for it in range(1, max_iter + 1):
            if abs(u_a - target_u) < tol and it > 1:
                break
            grad = self.grad(a)
            d = self.g_inv @ grad
            denom = float(grad @ d)
            if not (math.isfinite(denom) and denom > 0):
                break
            lam = (u_a - target_u + float(grad @ (self.a_hat - a))) / denom
            step = (self.a_hat - lam * d) - a
            t = 1.0
            while t > 1e-3:   # halve while the model is unstable or the constraint gets worse
                cand = a + t * step
                u_c = float(self.u_of(cand)[0])
                if math.isfinite(u_c) and abs(u_c - target_u) <= max(abs(u_a - target_u), 0.05):
                    break
                t *= 0.5
            else:
                break
            moved = float(np.max(np.abs(cand - a)))
            a, u_a = cand, u_c
            if abs(u_a - target_u) < tol and moved < 1e-7 * (1.0 + float(np.max(np.abs(a)))):
                break
        if abs(u_a - target_u) >= tol:
            a, u_a = self._restore(a, u_a, target_u, tol)
        resid = self.y + self.x @ a
        diff = a - self.a_hat
        return ConstrainedFit(np.concatenate([[1.0], a]), resid, float(diff @ self.gram @ diff), it,
                              bool(abs(u_a - target_u) < 1e-8))

    def fit_radial(self, target_u: float) -> ConstrainedFit:
        """The window's model with every root scaled by one factor ``c``: ``a_k c^k``, ``u(c) = target_u``.

        A one-parameter path through ``â`` (``c = 1``) that moves the persistence of the
        loop, the parameter the estimator's bias and spread follow, rather than the
        least-determined direction of the regression (which is what the RSS-nearest
        point moves on a slow loop). ``c`` from a scan of 64 values, then Brent's method.
        """
        k = np.arange(1, self.p + 1)
        roots = np.roots(np.concatenate([[1.0], self.a_hat]))
        c_max = 1.0 / max(float(np.abs(roots).max()), 1e-12) * (1.0 - 1e-9)
        cs = np.linspace(c_max / 64.0, c_max, 64)
        vals = self.u_of(self.a_hat[None, :] * cs[:, None] ** k[None, :]) - target_u
        ok = np.isfinite(vals)
        sign = np.flatnonzero(ok[:-1] & ok[1:] & (np.sign(vals[:-1]) != np.sign(vals[1:])))
        if sign.size == 0:
            j = int(np.nanargmin(np.abs(vals))) if ok.any() else 63
            c, converged = float(cs[j]), False
        else:
            j = int(sign[np.argmin(np.abs(cs[sign] - 1.0))])   # the crossing nearest the estimate
            fun = lambda c: float(self.u_of(self.a_hat * c**k)[0]) - target_u  # noqa: E731
            c, converged = brentq(fun, float(cs[j]), float(cs[j + 1]), xtol=1e-14, rtol=1e-12), True
        a = self.a_hat * c**k
        converged = converged and abs(float(self.u_of(a)[0]) - target_u) < 1e-8
        resid = self.y + self.x @ a
        diff = a - self.a_hat
        return ConstrainedFit(np.concatenate([[1.0], a]), resid, float(diff @ self.gram @ diff), 1, converged)

    def _restore(self, a: np.ndarray, u_a: float, target_u: float, tol: float) -> tuple[np.ndarray, float]:
        """``a + s d`` with ``u = target_u`` along ``d = (XᵀX)⁻¹ ∇u(a)``; ``a`` unchanged if no bracket is found."""
        grad = self.grad(a)
        d = self.g_inv @ grad
        slope = float(grad @ d)
        if not (math.isfinite(slope) and slope > 0):
            return a, u_a
        f0 = u_a - target_u
        s_hi = -f0 / slope   # the linear prediction
        best = (a, u_a)
        for _ in range(30):
            u_hi = float(self.u_of(a + s_hi * d)[0])
            if not math.isfinite(u_hi):
                s_hi *= 0.5
                continue
            if abs(u_hi - target_u) < abs(best[1] - target_u):
                best = (a + s_hi * d, u_hi)
            if (u_hi - target_u) * f0 <= 0:
                break
            s_hi *= 2.0
        else:
            return best
        fun = lambda s: float(self.u_of(a + s * d)[0]) - target_u  # noqa: E731
        try:
            s = brentq(fun, 0.0, s_hi, xtol=1e-14, rtol=1e-12, maxiter=100)
        except ValueError:
            return best
        a_new = a + s * d
        return a_new, float(self.u_of(a_new)[0])


def constrained_ar_fit(x, *, order: int, hold_back: int, target_xi: float, delay_samples: int,
                       start=None, tol: float = 1e-10, max_iter: int = 8) -> ConstrainedFit:
    """LS AR(``order``) fit of the demeaned window ``x`` under ``ξ(a) = target_xi`` (module docstring, step 1).

    ``hold_back`` is the first regressand (the sample of the window's own fit);
    ``start`` (coefficients ``[1, a₁, …]`` or ``[a₁, …]``) warm-starts the iteration.
    """
    order = check_int(order, "order", 1)
    hold_back = check_int(hold_back, "hold_back", order)
    if not (isinstance(target_xi, (int, float)) and target_xi > 1.0):
        raise InvalidParameterError(f"target_xi: expected a Harris index > 1, got {target_xi!r}")
    prob = _Problem(x, order, hold_back, check_int(delay_samples, "delay_samples", 1))
    if start is not None:
        start = np.asarray(start, float).ravel()
        start = start[1:order + 1] if start.size == order + 1 else start[:order]
    return prob.fit(float(_u(target_xi)), start, tol, max_iter)


@dataclass(frozen=True)
class GridDraws:
    """The grid of a window and the bootstrap draws at each point.

    Attributes
    ----------
    u : ndarray, shape (G,)
        Grid points on ``log(ξ − 1)``, increasing.
    reps : ndarray, shape (G, B_g)
        ``log(ξ̂* − 1)`` of the replicates drawn at each grid point (NaN: an unstable refit).
    converged : ndarray of bool, shape (G,)
        Whether each constrained fit met its target; one that stalled short of it is
        kept at the ξ it reached (``u`` is then that point, not the target).
    """

    u: np.ndarray
    reps: np.ndarray
    converged: np.ndarray


def _radius(ar: np.ndarray) -> float:
    roots = np.roots(ar) if ar.size > 1 else np.zeros(1)
    return float(np.abs(roots).max()) if roots.size else 0.0


def _burn(radius: float) -> int:
    if radius <= 0.0:
        return 201
    return int(min(max(200, math.ceil(math.log(1e-10) / math.log(radius)) + 1), 10_000))


def _draw_at(prob: _Problem, fit: ConstrainedFit, rng, n: int, reps: int, max_order: int,
             fixed_order: int | None) -> np.ndarray:
    centred = fit.resid - fit.resid.mean()
    burn = _burn(_radius(fit.ar))
    idx = resample_indices(rng, centred.size, (n + burn, reps))
    hold = max_order if fixed_order is None else fixed_order
    prod = shared_model_products(fit.ar, np.ones(1), centred, index=idx, burn=burn, max_lag=hold, hold_back=hold)
    f = fit_ar_products(prod, fixed_order) if fixed_order is not None else select_ar_order_products(prod, max_order)
    ar = np.atleast_2d(f.ar)
    ok = np.asarray(is_stable(ar), bool)
    xi = np.full(reps, np.nan)
    if ok.any():
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            xi[ok] = closed_loop_indices(ar[ok], delay_samples=prob.delay).xi
    return np.where(np.isfinite(xi), _u(xi), np.nan)


def grid_draws(x, *, order: int, hold_back: int, delay_samples: int, pilot: tuple[float, float], rng,
               reps: int = GRID_REPS, points: int = GRID_POINTS, max_order: int = 20,
               fixed_order: int | None = None, estimate: float | None = None, level: float = 0.95,
               path: str = "rss") -> GridDraws:
    """Constrained fits and ``B_g`` replicates at each of ``G`` grid points (module docstring, steps 1–3).

    Parameters
    ----------
    x : ndarray, shape (N,)
        The demeaned window.
    order, hold_back : int
        The window's AR order and the first regressand of its fit.
    pilot : (float, float)
        A first interval for ξ (e.g. ``basic_log``); the grid spans it on the log scale,
        widened by 30 % of its width on each side.
    rng : numpy.random.Generator
        All draws, grid point by grid point in increasing order.
    fixed_order : int or None
        Refit the replicates at this order; ``None``: AIC over ``1..max_order``.
    path : "rss" or "radial"
        The model at each grid point: the least-squares fit under the constraint
        (``"rss"``), or the window's model with its roots scaled by one factor
        (``"radial"``, :meth:`_Problem.fit_radial`).
    estimate, level :
        With ``estimate`` (ξ̂), the grid is extended while a limit at ``level`` lies within
        two grid spacings of an end or beyond it (at most twice, by a third of the points each time).
    """
    x = np.asarray(x, float)
    reps = check_int(reps, "reps", 2)
    points = check_int(points, "points", 3)
    prob = _Problem(x, order, hold_back, delay_samples)
    lo, hi = float(_u(pilot[0])), float(_u(pilot[1]))
    u_hat = float(prob.u_of(prob.a_hat)[0])
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        lo, hi = u_hat - 0.5, u_hat + 0.5
    width = min(max(hi - lo, _WIDTH_RANGE[0]), _WIDTH_RANGE[1])
    mid = 0.5 * (lo + hi)
    lo, hi = mid - width * (0.5 + _WIDEN), mid + width * (0.5 + _WIDEN)
    grid = list(np.linspace(lo, hi, points))
    step = grid[1] - grid[0]
    n = x.size
    us: list[float] = []
    draws: list[np.ndarray] = []
    conv: list[bool] = []

    def run(targets, start):
        out, first = [], None
        for t in targets:
            # warm-started from the neighbouring grid point
            f = prob.fit(float(t), start) if path == "rss" else prob.fit_radial(float(t))
            start = f.ar[1:]
            first = start if first is None else first
            # a fit that stalled short of its target is a model all the same: its draws sit at the ξ it reached
            reached = float(t) if f.converged else float(prob.u_of(f.ar[1:])[0])
            out.append((reached, _draw_at(prob, f, rng, n, reps, max_order, fixed_order), f.converged))
        return out, first, start

    # from the grid point nearest the estimate outwards, so each fit starts next to its solution
    centre = int(np.argmin(np.abs(np.asarray(grid) - u_hat)))
    up, start_centre, start_hi = run(grid[centre:], None)
    down, _, start_lo = run(grid[centre - 1::-1], start_centre) if centre else ([], None, start_centre)
    rows = sorted(down + up, key=lambda r: r[0])
    if estimate is not None:
        extra = max(1, points // 3)
        for _ in range(_MAX_EXTEND):
            u_grid = np.array([r[0] for r in rows])
            need_lo, need_hi = _open_ends(u_grid, np.stack([r[1] for r in rows]), float(_u(estimate)), level)
            if not (need_lo or need_hi):
                break
            if need_lo:
                new, _, start_lo = run([u_grid[0] - step * (k + 1) for k in range(extra)], start_lo)
                rows = sorted(rows + new, key=lambda r: r[0])
            if need_hi:
                new, _, start_hi = run([u_grid[-1] + step * (k + 1) for k in range(extra)], start_hi)
                rows = sorted(rows + new, key=lambda r: r[0])
    rows = [r for r in rows if math.isfinite(r[0])]
    rows = [r for i, r in enumerate(rows) if i == 0 or r[0] - rows[i - 1][0] > 1e-9]   # stalled fits can coincide
    us = [r[0] for r in rows]
    draws = [r[1] for r in rows]
    conv = [r[2] for r in rows]
    return GridDraws(np.asarray(us), np.stack(draws), np.asarray(conv, bool))


def _quantiles(mat: np.ndarray, level: float) -> tuple[np.ndarray, np.ndarray]:
    a = (1.0 - level) / 2.0
    with warnings.catch_warnings():   # a grid point whose refits were all unstable gives NaN, left out later
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanquantile(mat, a, axis=1), np.nanquantile(mat, 1.0 - a, axis=1)


def _smooth(u: np.ndarray, q: np.ndarray, at: np.ndarray, bandwidth: float) -> np.ndarray:
    """Local-linear (Gaussian kernel) fit of ``q`` on ``u``, evaluated at ``at``; NaN rows of ``q`` left out."""
    ok = np.isfinite(q)
    u, q = u[ok], q[ok]
    if u.size < 2:
        return np.full(at.shape, np.nan)
    if bandwidth <= 0:
        return np.interp(at, u, q, left=np.nan, right=np.nan)
    d = at[:, None] - u[None, :]
    w = np.exp(-0.5 * (d / bandwidth) ** 2)
    s0, s1, s2 = w.sum(1), (w * d).sum(1), (w * d * d).sum(1)
    t0, t1 = (w * q).sum(1), (w * d * q).sum(1)
    det = s0 * s2 - s1 * s1
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(det > 1e-300 * s0 * s0, (s2 * t0 - s1 * t1) / det, t0 / s0)


#: the grid is extended while a limit lies within this many grid spacings of its end
_END_MARGIN = 2.0


def _open_ends(u: np.ndarray, mat: np.ndarray, u_hat: float, level: float) -> tuple[bool, bool]:
    """Whether a limit of the accepted set lies beyond, or within two spacings of, the lower / upper end of the grid.

    Decided on the smoothed quantile lines, not the raw quantiles at the end points: a
    single end point's 2.5 % quantile of ``B_g`` draws is noisy, and where the quantile
    line is flat (slow loops) that noise alone would close the set too early.
    """
    lo, hi = grid_invert(u, mat, u_hat, level)
    margin = _END_MARGIN * float(np.median(np.diff(u)))
    return bool(not np.isfinite(lo) or lo < u[0] + margin), bool(not np.isfinite(hi) or hi > u[-1] - margin)


def grid_invert(u: np.ndarray, reps: np.ndarray, u_hat: float, level: float = 0.95,
                bandwidth: float | None = GRID_BANDWIDTH) -> tuple[float, float]:
    """The interval on ``log(ξ − 1)``: ``{u : q_{α/2}(u) ≤ û ≤ q_{1−α/2}(u)}`` (module docstring).

    ``reps`` is ``(G, B_g)``; ``bandwidth`` is in grid spacings (``0`` or ``None``: the raw quantiles,
    linearly interpolated). Ends of the set outside the grid are extrapolated along the
    smoothed quantile line at the grid's end, at most one grid span beyond it.

    >>> u = np.linspace(-1.0, 1.0, 9)
    >>> reps = u[:, None] + np.linspace(-0.5, 0.5, 199)[None, :]     # a pure location family
    >>> lo, hi = grid_invert(u, reps, 0.0, 0.95)
    >>> round(lo, 3), round(hi, 3)
    (-0.475, 0.475)
    """
    u = np.asarray(u, float)
    mat = np.asarray(reps, float)
    if u.ndim != 1 or mat.shape[0] != u.size or u.size < 3:
        raise InsufficientDataError(f"grid: expected G >= 3 points and reps of shape (G, B), got {u.shape}, {mat.shape}")
    q_lo, q_hi = _quantiles(mat, level)
    spacing = float(np.median(np.diff(u)))
    bw = 0.0 if not bandwidth else bandwidth * spacing
    fine = np.linspace(u[0], u[-1], 40 * u.size)
    s_lo, s_hi = _smooth(u, q_lo, fine, bw), _smooth(u, q_hi, fine, bw)
    return (_crossing(fine, s_hi, u_hat, lower=True), _crossing(fine, s_lo, u_hat, lower=False))


def _crossing(fine: np.ndarray, q: np.ndarray, u_hat: float, *, lower: bool) -> float:
    """Lower limit: the smallest ``u`` with ``q_hi(u) ≥ û``; upper: the largest with ``q_lo(u) ≤ û``."""
    ok = np.isfinite(q)
    fine, q = fine[ok], q[ok]
    if fine.size < 2:
        return float("nan")
    reach = float(fine[-1] - fine[0])
    inside = q >= u_hat if lower else q <= u_hat
    if lower:
        if inside[0]:   # the set reaches the lower end: extrapolate along the end slope
            return _extrapolate(fine[0], fine[1], q[0], q[1], u_hat, reach)
        if not inside.any():
            return _extrapolate(fine[-2], fine[-1], q[-2], q[-1], u_hat, reach)
        k = int(np.argmax(inside))
    else:
        if inside[-1]:
            return _extrapolate(fine[-2], fine[-1], q[-2], q[-1], u_hat, reach)
        if not inside.any():
            return _extrapolate(fine[0], fine[1], q[0], q[1], u_hat, reach)
        k = int(len(inside) - 1 - np.argmax(inside[::-1])) + 1
    x0, x1, y0, y1 = fine[k - 1], fine[k], q[k - 1], q[k]
    return float(x0 + (u_hat - y0) * (x1 - x0) / (y1 - y0)) if y1 != y0 else float(x1)


def _extrapolate(x0: float, x1: float, y0: float, y1: float, target: float, reach: float) -> float:
    """Where the line through ``(x0, y0)``, ``(x1, y1)`` meets ``target``, at most ``reach`` beyond ``x0`` / ``x1``.

    A flat quantile line (the estimator saturating near the unit circle, where a short
    window cannot tell ξ = 6 from ξ = 600) would put the limit anywhere; it is held at
    one grid span beyond the grid's end instead.
    """
    slope = (y1 - y0) / (x1 - x0)
    if not slope > 0.0:
        return float(x0 - reach if target < y0 else x1 + reach)
    x = x0 + (target - y0) / slope
    return float(min(max(x, x0 - reach), x1 + reach))
