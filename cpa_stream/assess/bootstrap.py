"""Residual bootstrap of the closed-loop indices (Fig. 2-1/2-2; docs/methods.md#residual-bootstrap).

All B replicates travel as one block: innovations are drawn in one call and
filtered through the *point* model ``Ĉ/Â`` (zero initial state, the burn-in
``N_b`` discarded), and all B replicates are refitted by one batched fitter call.
For AR refits (all methods but bootstrap-t) the innovations are drawn
time-major, ``(N + N_b, B)`` (nonparametric: only the resampling indices, which the
kernel gathers), and :func:`cpa_stream.assess.replicates.shared_model_products`
reduces the replicates to the lag products the LS fit needs while it filters
(:func:`cpa_stream.models.ar.fit_ar_products`, :func:`cpa_stream.models.ar_select.select_ar_order_products`
for AIC re-selection on every replicate); neither innovations nor series are stored. ARMA
refits and bootstrap-t filter a ``(B, N + N_b)`` block with :func:`filter_shared`
(one time recursion for all rows instead of ``lfilter`` row by row) and
refit the series (:func:`cpa_stream.models.arma.fit_arma`, or the AR fitters). The
indices of all replicates come from the batched functions of
:mod:`cpa_stream.assess.indices`.

The nested bootstrap behind the bootstrap-t interval draws ``nested_reps`` inner
series from *each replicate's own* fitted model. Those models differ per row, so
``lfilter`` cannot batch them; :func:`filter_rows` runs the recursion over time
with each step vectorised across all ``B·B_in`` rows (in chunks that bound
memory), i.e. there is no loop over replicates.

Seeds: ``seed`` is normalised once by :func:`numpy.random.default_rng`
(an ``int``, ``SeedSequence`` or ``Generator``), and every draw comes from that
one generator in a fixed order, so a seed reproduces the result exactly.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import numpy as np
from scipy.signal import lfilter  # noqa: F401  (the doctests filter with it)

from cpa_stream.assess.indices import SETTLING_REJECTED, closed_loop_indices
from cpa_stream.assess.grid_bootstrap import GRID_POINTS, GRID_REPS, GridDraws, grid_draws
from cpa_stream.assess.intervals import (DEFAULT_METHODS, GRID_METHODS, INNER_METHODS, NESTED_METHODS, basic_log_interval,
                                         check_level, check_methods)
from cpa_stream.assess.replicates import shared_model_products
from cpa_stream.assess.resample_indices import resample_indices
from cpa_stream.assess.row_replicates import row_model_products
from cpa_stream.checks import check_choice, check_int
from cpa_stream.errors import InvalidParameterError, UnstableModelError
from cpa_stream.models.ar import fit_ar, fit_ar_products
from cpa_stream.models.ar_select import select_ar_order, select_ar_order_products
from cpa_stream.models.arma import fit_arma
from cpa_stream.models.lagpoly import is_stable
from cpa_stream.models.model_class import ModelClassChoice, choose_model_class

__all__ = [
    "AssessmentConfig",
    "BootstrapResult",
    "residual_bootstrap",
    "filter_rows",
    "filter_shared",
    "result_diagnostics",
    "needs_nested",
    "needs_inner",
    "needs_grid",
    "STATISTICS",
    "ARMA_REFIT_ITER",
]

#: names of the replicate statistics, in output order
STATISTICS: tuple[str, ...] = ("xi", "eta", "settling_time")

#: Levenberg–Marquardt iterations of each warm-started ARMA replicate refit (the window's own fit: 50);
#: the limits move by well under 1 % against no cap at half the cost (docs/validation.md#arma-replicate-refits)
ARMA_REFIT_ITER = 5

#: bound on one nested (rows, T) block; 16 MB timed faster than larger blocks
#: (docs/performance-notes.md#bootstrap-replicate-filtering)
_ROWS_PER_CHUNK_BYTES = 16 * 2**20
_BURN_IN_MIN, _BURN_IN_MAX = 200, 10_000


@dataclass(frozen=True)
class AssessmentConfig:
    """Settings of a window assessment (field names follow the loop configuration where they overlap, docs/formats.md#defaults-table).

    Attributes
    ----------
    reps : int
        Bootstrap replicates ``B``. Must allow the percentile ranks at ``level``:
        ``(B + 1)(1 − level)/2 ≥ 1`` (39 at 95 %).
    order : int or "aic"
        AR order, or ``"aic"`` to select it over ``1..max_order`` (AR route).
    max_order : int
        Upper bound of the AIC search.
    model : "ar", "arma" or "auto"
        Model class. ``"arma"`` fits ARMA(``arma_order``) (``order``,
        ``max_order`` and ``reselect_order`` then do not apply). ``"auto"``
        chooses per window between the AR route and ARMA(``arma_order``) by BIC
        on a common sample (:func:`cpa_stream.models.model_class.choose_model_class`,
        ``docs/methods-model-class.md``) and then runs the chosen route.
    arma_order : (int, int)
        ``(p, q)`` of the ARMA route (thesis: (5, 5)).
    draw : "nonparametric" or "parametric"
        Resample the centred residuals with replacement, or draw ``N(0, σ̂²)``.
    reselect_order : bool
        With ``order="aic"``, re-select the order by AIC on every replicate (carries
        model-order uncertainty into the interval); otherwise refit at the
        window's selected order.
    burn_in : int or None
        Samples discarded from the start of every generated series; ``None``
        derives it from the model's decay (≥ 200, until the slowest pole has
        decayed by 1e-10, at most 10 000).
    level : float
        Confidence level ``1 − α``.
    methods : tuple of str
        Interval methods (:data:`cpa_stream.assess.intervals.ALL_METHODS`). The nested
        bootstrap runs only when ``"bootstrap_t"`` or ``"studentized_log"`` is requested.
    nested_reps : int
        Inner draws per replicate for the bootstrap-t standard errors.
    threshold : float
        Settling threshold ``ε_s`` (docs/methods.md#settling-time).
    difference : int
        Difference the window this many times before fitting (non-stationary
        windows); the indices then describe the differenced series.
    arma_refit_iter : int or None
        Cap on the Levenberg–Marquardt iterations of each warm-started ARMA
        *replicate* refit (the window's own fit keeps the fitter's default, 50);
        default :data:`ARMA_REFIT_ITER`, ``None``: no cap. The replicates start from
        the window's fit, so a few iterations land close: 10 halve the ARMA route's
        cost and move the ``basic_log`` limits by 0.05–0.12 % (median; 95th
        percentile 0.35–0.44 %) of the uncapped ones (docs/validation.md#arma-replicate-refits).
    bias_correction : "none" or "kilian"
        ``"kilian"``: replicates from Kilian's bias-corrected
        bootstrap-after-bootstrap (:mod:`cpa_stream.assess.bias_corrected`; AR route,
        order held at the window's), through :func:`cpa_stream.assess.bias_corrected.bootstrap_replicates`.
    grid_points, grid_reps : int
        The ``"grid"`` method's grid points ``G`` and replicates per point ``B_g``
        (:mod:`cpa_stream.assess.grid_bootstrap`; AR route only). Its draws come after
        all others from the same generator, so asking for it changes no other interval.
    grid_path : "rss" or "radial"
        The model at each grid point: the least-squares fit under the constraint, or the
        window's model with its roots scaled by one factor (docs/validation.md#grid-bootstrap).

    Examples
    --------
    >>> AssessmentConfig(reps=200, order=4).order
    4
    """

    reps: int = 1000
    order: int | Literal["aic"] = "aic"
    max_order: int = 20
    model: Literal["ar", "arma", "auto"] = "ar"
    arma_order: tuple[int, int] = (5, 5)
    draw: Literal["nonparametric", "parametric"] = "nonparametric"
    reselect_order: bool = True
    burn_in: int | None = None
    level: float = 0.95
    methods: tuple[str, ...] = DEFAULT_METHODS
    nested_reps: int = 50
    threshold: float = 0.3
    difference: int = 0
    bias_correction: Literal["none", "kilian"] = "none"
    arma_refit_iter: int | None = ARMA_REFIT_ITER
    grid_points: int = GRID_POINTS
    grid_reps: int = GRID_REPS
    grid_path: Literal["rss", "radial"] = "rss"

    def __post_init__(self) -> None:
        reps = check_int(self.reps, "reps", 2)
        level = check_level(self.level)
        need = math.ceil(2.0 / (1.0 - level) - 1.0 - 1e-9)
        if reps < need:
            raise InvalidParameterError(
                f"reps: at level {level} the percentile ranks need (reps+1)(1-level)/2 >= 1, "
                f"i.e. reps >= {need}, got {reps}"
            )
        if self.order != "aic":
            check_int(self.order, "order", 1)
        check_int(self.max_order, "max_order", 1)
        check_choice(self.model, "model", ("ar", "arma", "auto"))
        if not (isinstance(self.arma_order, (tuple, list)) and len(self.arma_order) == 2):
            raise InvalidParameterError(f"arma_order: expected a pair (p, q), got {self.arma_order!r}")
        check_int(self.arma_order[0], "arma_order[0] (p)", 0)
        check_int(self.arma_order[1], "arma_order[1] (q)", 0)
        check_choice(self.draw, "draw", ("nonparametric", "parametric"))
        if not isinstance(self.reselect_order, bool):
            raise InvalidParameterError(f"reselect_order: expected True or False, got {self.reselect_order!r}")
        if self.burn_in is not None:
            check_int(self.burn_in, "burn_in", 0)
        object.__setattr__(self, "methods", check_methods(self.methods))
        object.__setattr__(self, "arma_order", (int(self.arma_order[0]), int(self.arma_order[1])))
        check_int(self.nested_reps, "nested_reps", 2)
        if not (isinstance(self.threshold, (int, float)) and self.threshold > 0):
            raise InvalidParameterError(f"threshold (ε_s): expected a number > 0, got {self.threshold!r}")
        check_int(self.difference, "difference", 0)
        check_choice(self.bias_correction, "bias_correction", ("none", "kilian"))
        if self.arma_refit_iter is not None:
            check_int(self.arma_refit_iter, "arma_refit_iter", 1)
        check_int(self.grid_points, "grid_points", 3)
        check_int(self.grid_reps, "grid_reps", 2)
        check_choice(self.grid_path, "grid_path", ("rss", "radial"))
        if needs_grid(self) and self.model == "arma":
            raise InvalidParameterError("methods: 'grid' needs the AR route (model 'ar' or 'auto'), got model='arma'")
        if self.bias_correction == "kilian" and (self.model != "ar" or needs_nested(self) or needs_inner(self)
                                                 or needs_grid(self)):
            raise InvalidParameterError(
                f"bias_correction: 'kilian' needs the AR route without nested, fdb_* or grid methods, got "
                f"model={self.model!r}, methods={list(self.methods)}")


@dataclass(frozen=True)
class BootstrapResult:
    """Point estimates and bootstrap replicates of the indices of one window.

    Attributes
    ----------
    estimate : dict[str, float]
        ``Φ̂`` for ``"xi"``, ``"eta"``, ``"settling_time"`` (NaN where rejected).
    replicates : dict[str, ndarray]
        ``Φ̂*`` of shape ``(B,)`` per statistic; NaN marks a replicate whose refit was
        unstable or whose ``τ_s`` was rejected (counted in ``n_invalid``).
    se_inner : dict[str, ndarray] or None
        Nested-bootstrap ``se*_j`` per statistic (only when bootstrap-t was asked).
    order : int
        Order of the window's model (AR ``p``).
    model : str
        ``"ar(p)"`` or ``"arma(p,q)"``: the class the intervals are conditional on.
    replicate_orders : ndarray of int, shape (B,)
        Order fitted to each replicate (differs from ``order`` with AIC re-selection).
    ar, ma : ndarray
        The window's fitted lag polynomials ``Â``, ``Ĉ``.
    sigma2 : float
        Innovation variance of the window's fit.
    n : int
        Samples fitted (after differencing).
    burn_in : int
        Burn-in samples discarded per generated series.
    n_invalid : dict[str, int]
        Replicates left out of each statistic.
    flags : tuple[str, ...]
        Warnings worth showing a user.
    model_choice : ModelClassChoice or None
        With ``model="auto"``: the per-window choice and its criteria.
    inner : dict[str, ndarray] or None
        Fast double bootstrap: one second-level replicate per first-level
        replicate, drawn from that replicate's own fitted model, per statistic
        (only when an ``fdb_*`` method was asked; NaN where it failed).
    grid : GridDraws or None
        The grid bootstrap's draws on ``log(ξ − 1)`` (only when ``"grid"`` was asked and the
        window took the AR route).
    """

    estimate: dict[str, float]
    replicates: dict[str, np.ndarray]
    se_inner: dict[str, np.ndarray] | None
    order: int
    model: str
    replicate_orders: np.ndarray
    ar: np.ndarray
    ma: np.ndarray
    sigma2: float
    n: int
    burn_in: int
    n_invalid: dict[str, int]
    flags: tuple[str, ...] = field(default=())
    model_choice: ModelClassChoice | None = None
    inner: dict[str, np.ndarray] | None = None
    grid: GridDraws | None = None


@dataclass(frozen=True)
class _Fit:
    """The fields the bootstrap needs from any fitter, always batched."""

    ar: np.ndarray  # (B, p+1)
    ma: np.ndarray  # (B, q+1)
    sigma2: np.ndarray  # (B,)
    resid: np.ndarray  # (B, nobs)
    order: np.ndarray  # (B,)


def _fit(y: np.ndarray, config: AssessmentConfig, fixed_order: int | None, start: _Fit | None = None,
         residuals: bool = True) -> _Fit:
    """Fit every row of ``y`` (B, N) as the config says; ``fixed_order`` overrides AIC.

    ``start`` warm-starts ARMA refits of replicates from the window's own fit, which
    converges in fewer iterations (docs/performance-notes.md#bootstrap-replicate-filtering).
    """
    if config.model == "arma":
        p, q = config.arma_order
        cap = {} if start is None or config.arma_refit_iter is None else {"max_iter": int(config.arma_refit_iter)}
        f = fit_arma(y, p, q, demean=True, start=None if start is None else (start.ar, start.ma), **cap)
        ma = np.atleast_2d(f.ma)
        order = np.full(y.shape[0], p)  # ARMAFit.order is the (p, q) pair shared by all rows
    else:
        if fixed_order is not None:
            f = fit_ar(y, fixed_order, demean=True, residuals=residuals)
        else:
            f = select_ar_order(y, config.max_order, ic="aic", demean=True, residuals=residuals)
        ma = np.ones((y.shape[0], 1))
        order = np.asarray(f.order)
    ar = np.atleast_2d(f.ar)
    resid = np.empty((y.shape[0], 0)) if f.resid is None else np.atleast_2d(f.resid)
    return _Fit(ar, ma, np.atleast_1d(np.asarray(f.sigma2, float)), resid, np.asarray(order).astype(int))


def _statistics(fit: _Fit, delay_samples: int, threshold: float) -> dict[str, np.ndarray]:
    """ξ, η, τ_s of every row; NaN where the model is unstable or τ_s rejected."""
    ind = closed_loop_indices(fit.ar, fit.ma, delay_samples=delay_samples, threshold=threshold)
    xi = np.where(np.isfinite(ind.xi), ind.xi, np.nan)
    tau = np.asarray(ind.settling_time).astype(float)
    tau[tau < 0] = np.nan
    return {"xi": xi, "eta": 1.0 / xi, "settling_time": tau}


def _burn_in(ar: np.ndarray, ma: np.ndarray, config: AssessmentConfig) -> int:
    if config.burn_in is not None:
        return config.burn_in
    roots = np.roots(ar) if ar.size > 1 else np.zeros(1)
    return _burn_for_radius(float(np.abs(roots).max()) if roots.size else 0.0, ma.size)


def _burn_for_radius(radius: float, ma_size: int) -> int:
    """Samples until a root of modulus ``radius`` has decayed by 1e-10 (≥ 200, ≤ 10 000)."""
    if radius <= 0.0:
        return _BURN_IN_MIN + ma_size
    if radius >= 1.0:                                    # never decays: the longest burn-in
        return _BURN_IN_MAX
    need = math.ceil(math.log(1e-10) / math.log(radius)) + ma_size
    return int(min(max(_BURN_IN_MIN, need), _BURN_IN_MAX))


def _resample(rng: np.random.Generator, resid: np.ndarray, shape: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    """The centred residuals (rows of ``resid``) and the indices of ``shape`` that resample them.

    The indices are ``rng.integers(0, nobs, shape, dtype=int32)``, drawn by
    :func:`cpa_stream.assess.resample_indices.resample_indices` (int32: faster draw + gather,
    docs/performance-notes.md#bootstrap-innovation-draws).
    """
    centred = resid - resid.mean(axis=1, keepdims=True)
    return centred, resample_indices(rng, centred.shape[1], shape)


def _draw(rng: np.random.Generator, resid: np.ndarray, sigma2: np.ndarray, shape: tuple[int, ...], draw: str) -> np.ndarray:
    """Innovations of ``shape`` = (rows, [inner,] T); row ``i`` uses ``resid[i]`` / ``sigma2[i]``."""
    if draw == "parametric":
        scale = np.sqrt(sigma2).reshape((-1,) + (1,) * (len(shape) - 1))
        return rng.standard_normal(shape) * scale
    centred, idx = _resample(rng, resid, shape)
    if centred.shape[0] == 1:
        return centred[0][idx]
    rows = np.arange(centred.shape[0]).reshape((-1,) + (1,) * (len(shape) - 1))
    return centred[rows, idx]


def filter_shared(ar: np.ndarray, ma: np.ndarray, e: np.ndarray) -> np.ndarray:
    """``lfilter(ma, ar, e, axis=1)`` for ONE model and many rows, zero initial state.

    The time recursion runs once for all rows, one small matrix-vector product
    per step on a (T, rows) layout; ``lfilter`` instead runs its C loop row by row,
    several times slower for thousands of rows (docs/performance-notes.md#bootstrap-replicate-filtering).

    Examples
    --------
    >>> import numpy as np
    >>> e = np.random.default_rng(2).standard_normal((3, 40))
    >>> ar, ma = np.array([1.0, -0.6, 0.2]), np.array([1.0, 0.4])
    >>> bool(np.allclose(filter_shared(ar, ma, e), lfilter(ma, ar, e, axis=1)))
    True
    """
    ar, ma = np.asarray(ar, float).ravel(), np.asarray(ma, float).ravel()
    rows, t_len = e.shape
    p = ar.size - 1
    y = np.zeros((t_len + p, rows))
    x = y[p:]
    et = e.T
    x[:] = ma[0] * et
    for j in range(1, min(ma.size, t_len)):  # MA part: q shifted adds
        x[j:] += ma[j] * et[: t_len - j]
    if p:
        neg = -ar[:0:-1]  # lag p first, lag 1 last, to match y[t : t + p]
        for t in range(t_len):
            y[t + p] += neg @ y[t : t + p]
    return np.ascontiguousarray(x.T)


def filter_rows(ar: np.ndarray, ma: np.ndarray, e: np.ndarray) -> np.ndarray:
    """Filter row ``i`` of ``e`` through ``ma[i]/ar[i]`` (per-row coefficients).

    Equivalent to ``lfilter(ma[i], ar[i], e[i])`` for every row, with zero
    initial state; the time recursion is vectorised across rows.

    Examples
    --------
    >>> import numpy as np
    >>> e = np.random.default_rng(1).standard_normal((2, 50))
    >>> ar = np.array([[1.0, -0.5], [1.0, 0.3]]); ma = np.array([[1.0, 0.2], [1.0, 0.0]])
    >>> bool(np.allclose(filter_rows(ar, ma, e)[1], lfilter(ma[1], ar[1], e[1])))
    True
    """
    rows, t_len = e.shape
    x = np.zeros((t_len, rows))
    et = e.T
    for j in range(min(ma.shape[1], t_len)):  # MA part: q + 1 shifted adds
        x[j:] += ma[:, j] * et[: t_len - j]
    p = ar.shape[1] - 1
    if p == 0:
        return x.T.copy()
    y = np.zeros((t_len + p, rows))
    coef = -ar[:, :0:-1].T  # (p, rows): lag p first, lag 1 last, to match y[t : t + p]
    for t in range(t_len):
        y[t + p] = x[t] + np.einsum("ir,ir->r", coef, y[t : t + p])
    return y[p:].T.copy()


def needs_nested(config: AssessmentConfig) -> bool:
    """Whether an interval method of ``config`` needs the nested-bootstrap standard errors."""
    return any(m in NESTED_METHODS for m in config.methods)


def needs_inner(config: AssessmentConfig) -> bool:
    """Whether an interval method of ``config`` needs the fast double bootstrap's second level."""
    return any(m in INNER_METHODS for m in config.methods)


def needs_grid(config: AssessmentConfig) -> bool:
    """Whether an interval method of ``config`` needs the grid bootstrap's constrained draws."""
    return any(m in GRID_METHODS for m in config.methods)


def _grid(arr: np.ndarray, point: _Fit, config: AssessmentConfig, fixed_order: int | None, rng, xi_hat: float,
          replicates: np.ndarray, delay_samples: int) -> GridDraws | None:
    """The grid bootstrap of ξ (:mod:`cpa_stream.assess.grid_bootstrap`), its grid around ``basic_log``.

    ``None`` on the ARMA route, or without a finite estimate or enough finite replicates for the pilot.
    """
    reps = replicates[np.isfinite(replicates)]
    if config.model != "ar" or not (np.isfinite(xi_hat) and xi_hat > 1.0) or reps.size < 2:
        return None
    pilot = basic_log_interval(xi_hat, np.sort(reps), config.level)
    order = int(point.order[0])
    hold_back = int(config.order) if config.order != "aic" else config.max_order
    return grid_draws(arr - arr.mean(), order=order, hold_back=hold_back, delay_samples=delay_samples, pilot=pilot,
                      rng=rng, reps=config.grid_reps, points=config.grid_points, max_order=config.max_order,
                      fixed_order=fixed_order, estimate=xi_hat, level=config.level, path=config.grid_path)


def _max_radius(ar: np.ndarray) -> float:
    """Largest root modulus over the rows of monic ``ar`` (B, p+1), by batched companion eigenvalues."""
    p = ar.shape[1] - 1
    if p == 0 or not ar.shape[0]:
        return 0.0
    comp = np.zeros((ar.shape[0], p, p))
    comp[:, 0, :] = -ar[:, 1:]
    comp[:, np.arange(1, p), np.arange(p - 1)] = 1.0
    return float(np.abs(np.linalg.eigvals(comp)).max())


def _fast_double_inner(fit: _Fit, point: _Fit, config: AssessmentConfig, fixed_order: int | None, rng,
                       n: int, delay_samples: int) -> dict[str, np.ndarray]:
    """One second-level replicate per first-level replicate ``j``, from ``j``'s own fit (Davidson & MacKinnon 2007).

    The innovations are resampled from the *window's* residuals (as the first level's
    are); the first-level AR route keeps no replicate series, hence no replicate
    residuals, and ξ and τ_s do not depend on the innovation scale. The burn-in
    covers the slowest root over all replicate models. Rows whose first-level
    model is unstable get NaN.
    """
    b = fit.ar.shape[0]
    ok = np.isfinite(fit.ar).all(axis=1) & np.isfinite(fit.ma).all(axis=1)
    ok[ok] = np.asarray(is_stable(fit.ar[ok]), bool)
    ar = np.where(ok[:, None], fit.ar, 0.0)
    ar[:, 0] = 1.0
    ma = np.where(ok[:, None], fit.ma, 0.0)
    ma[:, 0] = 1.0
    burn = (config.burn_in if config.burn_in is not None
            else _burn_for_radius(_max_radius(ar[ok]) if ok.any() else 0.0, ma.shape[1]))
    if config.model == "ar" and not needs_nested(config):
        e = _draw(rng, point.resid, point.sigma2, (n + burn, b), config.draw)   # time-major
        p = config.max_order if fixed_order is None else fixed_order
        prod = row_model_products(ar, e, burn=burn, max_lag=p, hold_back=p)
        f = fit_ar_products(prod, p) if fixed_order is not None else select_ar_order_products(prod, p)
        second = _Fit(f.ar, np.ones((b, 1)), f.sigma2, np.empty((b, 0)), f.order.astype(int))
    else:
        e = _draw(rng, point.resid, point.sigma2, (b, n + burn), config.draw)
        second = _fit(filter_rows(ar, ma, e)[:, burn:], config, fixed_order, start=fit, residuals=False)
    out = _statistics(second, delay_samples, config.threshold)
    return {k: np.where(ok, v, np.nan) for k, v in out.items()}


def _replicate_fits(point: _Fit, config: AssessmentConfig, fixed_order: int | None, rng, n: int, burn: int) -> _Fit:
    """Generate the ``reps`` replicate series from the window's model and refit each (docs/methods.md#residual-bootstrap).

    AR refits that need no replicate residuals (everything but bootstrap-t)
    never materialise the series: :func:`cpa_stream.assess.replicates.shared_model_products`
    filters time-major innovations and keeps only the lag products the LS fit
    uses (docs/performance-notes.md#bootstrap-replicate-filtering).
    ARMA refits and bootstrap-t (whose nested draws resample each replicate's
    residuals) filter the series with :func:`filter_shared` and refit them.
    """
    if config.model == "ar" and not needs_nested(config):
        shape = (n + burn, config.reps)   # time-major
        p = config.max_order if fixed_order is None else fixed_order
        if config.draw == "nonparametric":   # the kernel gathers the resampled residuals itself
            centred, idx = _resample(rng, point.resid, shape)
            prod = shared_model_products(point.ar[0], point.ma[0], centred[0], index=idx, burn=burn, max_lag=p,
                                         hold_back=p)
        else:
            e = _draw(rng, point.resid, point.sigma2, shape, config.draw)
            prod = shared_model_products(point.ar[0], point.ma[0], e, burn=burn, max_lag=p, hold_back=p)
        f = fit_ar_products(prod, p) if fixed_order is not None else select_ar_order_products(prod, p)
        return _Fit(f.ar, np.ones((config.reps, 1)), f.sigma2, np.empty((config.reps, 0)), f.order.astype(int))
    e = _draw(rng, point.resid, point.sigma2, (config.reps, n + burn), config.draw)
    ystar = filter_shared(point.ar[0], point.ma[0], e)[:, burn:]
    # replicate residuals are only needed for the nested (bootstrap-t) draws
    return _fit(ystar, config, fixed_order, start=point, residuals=needs_nested(config))


def _nested_se(
    fit: _Fit, config: AssessmentConfig, rng, n: int, burn: int, delay_samples: int, fixed_order: int | None
) -> dict[str, np.ndarray]:
    """``se*_j`` of every statistic from ``nested_reps`` inner draws of each replicate's model."""
    b, b_in, t_len = fit.ar.shape[0], config.nested_reps, n + burn
    chunk = max(1, _ROWS_PER_CHUNK_BYTES // (8 * t_len * b_in))
    out = {k: np.full(b, np.nan) for k in STATISTICS}
    for lo in range(0, b, chunk):
        sl = slice(lo, min(b, lo + chunk))
        rows = sl.stop - sl.start
        e = _draw(rng, fit.resid[sl], fit.sigma2[sl], (rows, b_in, t_len), config.draw).reshape(rows * b_in, t_len)
        ar_rep = np.repeat(fit.ar[sl], b_in, axis=0)
        ma_rep = np.repeat(fit.ma[sl], b_in, axis=0)
        y_in = filter_rows(ar_rep, ma_rep, e)[:, burn:]
        stats = _statistics(_fit(y_in, config, fixed_order), delay_samples, config.threshold)
        for k, v in stats.items():
            v = v.reshape(rows, b_in)
            ok = np.isfinite(v).sum(axis=1) >= 2
            se = np.full(rows, np.nan)
            se[ok] = np.nanstd(v[ok], axis=1, ddof=1)
            out[k][sl] = se
    return out


def _point_fit(y: np.ndarray, config: AssessmentConfig) -> tuple[_Fit, int | None]:
    """Fit the window; return the fit and the fixed order replicates should use (None: AIC)."""
    if config.model == "arma":
        return _fit(y[None, :], config, None), None
    if config.order == "aic":
        point = _fit(y[None, :], config, None)
        return point, (None if config.reselect_order else int(point.order[0]))
    return _fit(y[None, :], config, int(config.order)), int(config.order)


def _model_name(config: AssessmentConfig, order: int) -> str:
    if config.model == "arma":
        return f"arma({config.arma_order[0]},{config.arma_order[1]})"
    return f"ar({order})"


def residual_bootstrap(
    y, *, delay_samples: int, config: AssessmentConfig | None = None, seed=None
) -> BootstrapResult:
    """Residual bootstrap of ξ, η and τ_s of one window (docs/methods.md#residual-bootstrap).

    Parameters
    ----------
    y : array_like, shape (N,)
        The window of the controlled variable.
    delay_samples : int
        Harris horizon ``b`` (docs/methods.md#harris-horizon-b).
    config : AssessmentConfig
        Replicates, model, draw, interval methods (decides whether the nested
        bootstrap runs).
    seed : None, int, SeedSequence or Generator
        Normalised once with :func:`numpy.random.default_rng`.

    Returns
    -------
    BootstrapResult

    Raises
    ------
    UnstableModelError
        When the window's own fitted model is unstable (no series can be generated).

    Examples
    --------
    >>> import numpy as np
    >>> from scipy.signal import lfilter
    >>> y = lfilter([1], [1, -0.6], np.random.default_rng(0).standard_normal(400))
    >>> res = residual_bootstrap(y, delay_samples=2, config=AssessmentConfig(reps=99, order=1), seed=1)
    >>> res.replicates["xi"].shape, res.model
    ((99,), 'ar(1)')
    """
    config = AssessmentConfig() if config is None else config
    if not isinstance(config, AssessmentConfig):
        raise InvalidParameterError(f"config: expected an AssessmentConfig, got {type(config).__name__}")
    arr = np.asarray(y, dtype=float)
    if arr.ndim != 1:
        raise InvalidParameterError(f"y: expected one window of shape (N,), got shape {arr.shape}")
    if config.difference:
        arr = np.diff(arr, n=config.difference)
    choice = None
    if config.model == "auto":
        choice = choose_model_class(arr, max_order=config.max_order, arma_order=config.arma_order, order=config.order)
        config = replace(config, model=choice.model)
    rng = np.random.default_rng(seed)
    point, fixed_order = _point_fit(arr, config)
    if not bool(is_stable(point.ar[0])):
        raise UnstableModelError(
            f"y: the window's fitted {_model_name(config, int(point.order[0]))} model has a root on or outside "
            "the unit circle (a drift, a set-point move or an integrating response): not assessable as it stands; "
            "assess the control error (give the loop its set-point 'r'), or a window without the drift. "
            "Differencing makes it assessable but then judges the changes of the signal, not its variance"
        )
    est = {k: float(v[0]) for k, v in _statistics(point, delay_samples, config.threshold).items()}
    n, burn = arr.size, _burn_in(point.ar[0], point.ma[0], config)
    reps_fit = _replicate_fits(point, config, fixed_order, rng, n, burn)
    replicates = _statistics(reps_fit, delay_samples, config.threshold)
    se_inner = None
    if needs_nested(config):
        se_inner = _nested_se(reps_fit, config, rng, n, burn, delay_samples, fixed_order)
    inner = _fast_double_inner(reps_fit, point, config, fixed_order, rng, n, delay_samples) if needs_inner(config) else None
    grid = (_grid(arr, point, config, fixed_order, rng, est["xi"], replicates["xi"], delay_samples)
            if needs_grid(config) else None)
    n_invalid = {k: int(np.count_nonzero(~np.isfinite(v))) for k, v in replicates.items()}
    flags = _flags(est, n_invalid, config.reps)
    order = int(point.order[0])
    return BootstrapResult(
        estimate=est, replicates=replicates, se_inner=se_inner, order=order, model=_model_name(config, order),
        replicate_orders=reps_fit.order.copy(), ar=point.ar[0].copy(), ma=point.ma[0].copy(),
        sigma2=float(point.sigma2[0]), n=n, burn_in=burn, n_invalid=n_invalid, flags=flags, model_choice=choice,
        inner=inner, grid=grid,
    )


def _flags(est: dict[str, float], n_invalid: dict[str, int], reps: int) -> tuple[str, ...]:
    flags: list[str] = []
    if not np.isfinite(est["settling_time"]):
        flags.append(SETTLING_REJECTED)
    if n_invalid["xi"]:
        flags.append(f"{n_invalid['xi']} of {reps} replicate fits unstable; left out of the xi/eta intervals")
    if n_invalid["settling_time"] > n_invalid["xi"]:
        flags.append(f"{n_invalid['settling_time']} of {reps} replicate settling times rejected; left out")
    return tuple(flags)


def result_diagnostics(res: BootstrapResult, config: AssessmentConfig) -> dict[str, Any]:
    """Counts and settings of a bootstrap run, for :class:`~cpa_stream.assess.results.WindowAssessment`."""
    is_ar = res.model.startswith("ar(")  # the class the window ran ("auto" decides per window)
    out = {
        "reps": config.reps,
        "draw": config.draw,
        "burn_in": res.burn_in,
        "reselect_order": bool(config.order == "aic" and config.reselect_order and is_ar
                               and config.bias_correction == "none"),
        "bias_correction": config.bias_correction,
        "nested_reps": config.nested_reps if res.se_inner is not None else 0,
        "n_invalid_xi": res.n_invalid["xi"],
        "n_invalid_settling_time": res.n_invalid["settling_time"],
        "replicate_order_min": int(res.replicate_orders.min()),
        "replicate_order_max": int(res.replicate_orders.max()),
    }
    if res.model_choice is not None:
        c = res.model_choice
        out.update(model_rule="bic", model_ar_order=c.ar_order, bic_ar=c.bic_ar, bic_arma=c.bic_arma)
    return out
