"""Bootstrap interval methods and replicate summaries (T2.13–T2.21; docs/methods.md#interval-methods).

One small function per method, chosen from :data:`INTERVAL_METHODS` by a
:data:`IntervalMethod` name. Every method takes the point estimate ``Φ̂``, the
finite replicates ``Φ̂*`` (shape ``(B,)``) and the level ``1 − α`` and returns
``(lo, hi)``; :func:`summarise` adds bias, standard error and truncation and
packs an :class:`~cpa_stream.assess.results.IndexEstimate`.

Order-statistic convention (T2.20)
----------------------------------
The ``(B+1)·α/2``-th and ``(B+1)(1 − α/2)``-th order statistics are 1-based
ranks. A non-integer rank is rounded *outwards*: the lower rank is
``floor((B+1)·α/2)`` and the upper rank ``ceil((B+1)(1 − α/2))`` (Davison &
Hinkley 1997, §5.2), so the interval never narrows because of rounding and the
two ranks are symmetric (``upper = B + 1 − lower``). A rank outside ``1..B``
(only possible for tiny ``B`` or an extreme BC adjustment) is clamped to the
sample minimum / maximum. With ``B = 999`` and 95 % the ranks are 25 and 975;
with ``B = 1000`` they are 25 (from 25.025) and 976 (from 975.975).

Transformation-respecting methods
---------------------------------
``basic`` is Hall's interval ``(2Φ̂ − Φ*_{(hi)}, 2Φ̂ − Φ*_{(lo)})``: it reflects the
replicates about the estimate, which corrects the bias and skew of the
replicates *in the direction of* the estimator's own. ``basic_log`` and
``studentized_log`` do the same on a variance-stabilising scale ``g`` chosen per
statistic (:data:`TRANSFORMS`): ``g(ξ) = log(ξ − 1)`` for the Harris index (its
spread grows with ``ξ − 1``, and ``ξ ≥ 1`` always, so the back-transformed limits
never fall below 1), ``g(η) = log(1/η − 1)`` for ``η = 1/ξ`` (the same scale,
decreasing, so the limits swap), ``g(τ) = log(1 + τ)`` for the settling time.
``ξ − 1`` is floored at ``1e-12`` so a replicate at ``ξ = 1`` stays finite.

BCa
---
BCa needs an acceleration ``a``. For this model-based bootstrap there are no
i.i.d. observations to jackknife, but ``ξ̂`` of an AR(p) fit is a smooth function
of the lag-product means ``γ̂_k = mean(x_t x_{t−k})``, and for a smooth function of
means Efron's ``a`` is one sixth of the skewness of the linearised influence
values ``u_t = Σ_k ∂ξ/∂γ_k (x_t x_{t−k} − γ̂_k)`` (Efron 1987, §4; DiCiccio &
Efron 1996, §4). :func:`cpa_stream.assess.acceleration.lag_product_acceleration`
computes it; the serial dependence of ``u_t`` is ignored in the third moment,
so ``a`` is an approximation, and the validation panel (``docs/validation.md``)
is the judge. ``bca`` with ``a = 0`` is the BC interval.

Fast double bootstrap
---------------------
``fdb_basic_log`` and ``fdb_percentile`` calibrate the tail levels of
``basic_log`` and of the percentile interval by Davidson & MacKinnon's (2007)
fast double bootstrap: each first-level replicate ``j`` gets *one* second-level
replicate ``Φ̂**_j`` from its own fitted model, and the levels are moved so that,
in the bootstrap world (where ``Φ̂`` is the truth), the first-level recipe would
miss ``Φ̂`` on each side with probability ``α/2``. On the scale ``g`` with roots
``R* = g(Φ̂*) − g(Φ̂)`` and ``R** = g(Φ̂**) − g(Φ̂*)`` the FDB level of a tail is
``F_{R**}(Q_{R*}(α/2))`` (the critical value ``Q*(F**(Q*(1 − α)))`` of
Davidson & MacKinnon 2007, Eq 12, written for a root): where the root's bias
grows with the parameter (the slow loops, docs/validation.md#fast-double-bootstrap),
it extrapolates the change from ``R**`` to ``R*`` once more, to the truth. The
pooled ``R**`` is the "fast" assumption: the second-level distribution does not
depend on which first-level replicate it came from.

``fdb_grid_log`` drops that assumption and uses the pairing instead. First-level
replicate ``j`` *is* a model whose true value is ``Φ̂*_j``, so ``(g(Φ̂*_j), R**_j)``
is one draw of the root at the parameter ``g(Φ̂*_j)``: the replicates spread over a
grid of parameters around the estimate, as Hansen's (1999) grid bootstrap lays one
out by hand. The slope ``s`` of the least-squares line of ``R**`` on
``g(Φ̂*) − g(Φ̂)`` says how the root's location moves with the parameter; with the
root at ``g`` taken as ``R* + s (g − ĝ)``, inverting ``ĝ − g = Q_{R*}(τ) + s (g − ĝ)``
gives the limits ``ĝ − Q_{R*}(τ)/(1 + s)``: ``basic_log`` with its root scaled by
``1/(1 + s)``. ``s`` is clipped to ``[−0.5, 0.5]`` (:data:`GRID_SLOPE_CLIP`), so the
root is never stretched more than 2× or shrunk below 2/3.

Examples
--------
>>> import numpy as np
>>> reps = np.arange(1.0, 40.0)          # 39 replicates: ranks 1 and 39 at 95 %
>>> percentile_interval(20.0, reps, 0.95)
(1.0, 39.0)
"""
from __future__ import annotations

from typing import Callable, Literal, get_args

import numpy as np
from scipy.special import ndtr, ndtri

from cpa_stream.assess.grid_bootstrap import grid_invert
from cpa_stream.assess.recommended import RECOMMENDED, recommended_method
from cpa_stream.assess.results import IndexEstimate
from cpa_stream.errors import InsufficientDataError, InvalidParameterError

__all__ = [
    "IntervalMethod",
    "INTERVAL_METHODS",
    "ALL_METHODS",
    "DEFAULT_METHODS",
    "normal_interval",
    "bc_normal_interval",
    "percentile_interval",
    "bc_percentile_interval",
    "bootstrap_t_interval",
    "basic_interval",
    "basic_log_interval",
    "studentized_log_interval",
    "bca_interval",
    "fdb_basic_log_interval",
    "fdb_percentile_interval",
    "fdb_grid_log_interval",
    "grid_interval",
    "INNER_METHODS",
    "GRID_METHODS",
    "TRANSFORMS",
    "RECOMMENDED",
    "recommended_method",
    "order_statistic",
    "check_level",
    "check_methods",
    "summarise",
    "NEGLIGIBLE_BIAS_SE",
]

IntervalMethod = Literal["normal", "bc_normal", "percentile", "bc_percentile", "bootstrap_t",
                         "basic", "basic_log", "studentized_log", "bca", "fdb_basic_log", "fdb_percentile", "fdb_grid_log", "grid"]
ALL_METHODS: tuple[str, ...] = get_args(IntervalMethod)
#: The methods every window reports unless configured otherwise: the four of the thesis and the
#: recommended ``basic_log`` (docs/validation.md#the-default-and-why).
DEFAULT_METHODS: tuple[str, ...] = ("normal", "bc_normal", "percentile", "bc_percentile", "basic_log")

#: A bias under this many standard errors is reported as negligible (docs/methods.md#bias-and-standard-error).
NEGLIGIBLE_BIAS_SE = 0.25


def check_level(level: float) -> float:
    """Validate a confidence level ``1 − α`` in (0, 1)."""
    if not (isinstance(level, (int, float)) and 0.0 < float(level) < 1.0):
        raise InvalidParameterError(f"level: expected a confidence level strictly between 0 and 1, got {level!r}")
    return float(level)


def check_methods(methods) -> tuple[str, ...]:
    """Validate a sequence of interval method names; unknown names list the valid ones."""
    if isinstance(methods, str):
        methods = (methods,)
    methods = tuple(methods)
    if not methods:
        raise InvalidParameterError(f"methods: expected at least one of {list(ALL_METHODS)}, got an empty sequence")
    bad = [m for m in methods if m not in ALL_METHODS]
    if bad:
        raise InvalidParameterError(f"methods: unknown interval method(s) {bad}; valid: {list(ALL_METHODS)}")
    return methods


def _sorted_finite(replicates) -> np.ndarray:
    arr = np.asarray(replicates, dtype=float).ravel()
    arr = np.sort(arr[np.isfinite(arr)])
    if arr.size < 2:
        raise InsufficientDataError(f"replicates: at least 2 finite replicates are needed, got {arr.size}")
    return arr


def order_statistic(sorted_values: np.ndarray, prob: float, side: Literal["lower", "upper"]) -> float:
    """The ``(B+1)·prob``-th order statistic, rank rounded outwards (see module docstring)."""
    b = sorted_values.size
    rank = (b + 1) * prob
    # the 1e-9 guards against (B+1)·α/2 landing a hair below an integer in floating point
    k = np.floor(rank + 1e-9) if side == "lower" else np.ceil(rank - 1e-9)
    k = int(np.clip(k, 1, b))
    return float(sorted_values[k - 1])


def _z(level: float) -> float:
    return float(ndtri(1.0 - (1.0 - level) / 2.0))


def normal_interval(estimate: float, replicates, level: float, **_) -> tuple[float, float]:
    """Normal interval ``Φ̂ ± z_{1−α/2} se_B`` (T2.16)."""
    se = float(np.std(_sorted_finite(replicates), ddof=1))
    half = _z(level) * se
    return (estimate - half, estimate + half)


def bc_normal_interval(estimate: float, replicates, level: float, **_) -> tuple[float, float]:
    """Bias-corrected normal interval: the normal interval shifted by ``−bias`` (T2.17)."""
    reps = _sorted_finite(replicates)
    centre = 2.0 * estimate - float(reps.mean())
    half = _z(level) * float(np.std(reps, ddof=1))
    return (centre - half, centre + half)


def percentile_interval(estimate: float, replicates, level: float, **_) -> tuple[float, float]:
    """Percentile interval from the ``(B+1)α/2`` and ``(B+1)(1−α/2)`` order statistics (T2.20)."""
    reps = _sorted_finite(replicates)
    alpha = 1.0 - level
    return (order_statistic(reps, alpha / 2, "lower"), order_statistic(reps, 1 - alpha / 2, "upper"))


def bc_percentile_interval(estimate: float, replicates, level: float, **_) -> tuple[float, float]:
    """Bias-corrected percentile (BC) interval (T2.21).

    ``z₀ = Γ⁻¹(#{Φ̂* < Φ̂}/B)``, ``α₁ = Γ(2z₀ + z_{α/2})``, ``α₂ = Γ(2z₀ + z_{1−α/2})``.
    Replicates *equal* to ``Φ̂`` count one half (mid-rank): T2.21 assumes a
    continuous statistic, where ties have probability zero, but the settling time
    is an integer and most of its replicates tie with ``Φ̂``; counting them as
    "not below" made z₀ strongly negative and the τ_s BC interval under-cover
    badly (docs/performance-notes.md#interval-calibration). For continuous ξ nothing changes.
    When no (or every) replicate lies below ``Φ̂``, ``z₀ = ∓∞`` and the interval
    collapses onto the sample minimum / maximum (ranks clamped).
    """
    reps = _sorted_finite(replicates)
    frac = (np.count_nonzero(reps < estimate) + 0.5 * np.count_nonzero(reps == estimate)) / reps.size
    z0 = float(ndtri(frac))
    zlo, zhi = float(ndtri((1.0 - level) / 2)), float(ndtri(1.0 - (1.0 - level) / 2))
    with np.errstate(invalid="ignore"):
        a1, a2 = float(ndtr(2 * z0 + zlo)), float(ndtr(2 * z0 + zhi))
    a1 = 0.0 if np.isnan(a1) else a1
    a2 = 1.0 if np.isnan(a2) else a2
    return (order_statistic(reps, a1, "lower"), order_statistic(reps, a2, "upper"))


def bootstrap_t_interval(
    estimate: float, replicates, level: float, *, se_inner=None, **_
) -> tuple[float, float]:
    """Bootstrap-t interval (T2.18–T2.19).

    ``T*_j = (Φ̂*_j − Φ̂)/se*_j`` with ``se*_j`` from a nested bootstrap of replicate
    ``j``; interval ``(Φ̂ − T*_{(1−α/2)} se_B, Φ̂ − T*_{(α/2)} se_B)``. Replicates whose
    inner standard error is zero or non-finite give no ``T*`` and are left out
    (the caller counts them); ``se_B`` uses every finite outer replicate.
    """
    if se_inner is None:
        raise InvalidParameterError("se_inner: the bootstrap_t method needs the nested-bootstrap standard errors, got None")
    reps = np.asarray(replicates, dtype=float).ravel()
    se_in = np.asarray(se_inner, dtype=float).ravel()
    if se_in.shape != reps.shape:
        raise InvalidParameterError(f"se_inner: expected shape {reps.shape} (one per replicate), got {se_in.shape}")
    se_b = float(np.std(_sorted_finite(reps), ddof=1))
    ok = np.isfinite(reps) & np.isfinite(se_in) & (se_in > 0)
    t_star = np.sort((reps[ok] - estimate) / se_in[ok])
    if t_star.size < 2:
        raise InsufficientDataError(f"se_inner: at least 2 replicates with a positive inner se are needed, got {t_star.size}")
    alpha = 1.0 - level
    t_hi = order_statistic(t_star, 1 - alpha / 2, "upper")
    t_lo = order_statistic(t_star, alpha / 2, "lower")
    return (estimate - t_hi * se_b, estimate - t_lo * se_b)


_FLOOR = 1e-12


def _log_xi(x):
    return np.log(np.maximum(np.asarray(x, float) - 1.0, _FLOOR))


def _log_eta(x):
    x = np.asarray(x, float)
    with np.errstate(divide="ignore"):
        return np.log(np.maximum(1.0 / x - 1.0, _FLOOR))


#: variance-stabilising scale ``(g, g⁻¹)`` per statistic (module docstring); others use the identity
TRANSFORMS: dict[str, tuple[Callable, Callable]] = {
    "xi": (_log_xi, lambda u: 1.0 + np.exp(u)),
    "eta": (_log_eta, lambda u: 1.0 / (1.0 + np.exp(u))),
    "settling_time": (lambda x: np.log1p(np.asarray(x, float)), lambda u: np.expm1(u)),
}
_IDENTITY = (lambda x: np.asarray(x, float), lambda u: u)


def _back(ginv, lo: float, hi: float) -> tuple[float, float]:
    a, b = float(ginv(lo)), float(ginv(hi))
    return (min(a, b), max(a, b))


def basic_interval(estimate: float, replicates, level: float, **_) -> tuple[float, float]:
    """Hall's basic interval ``(2Φ̂ − Φ*_{(hi)}, 2Φ̂ − Φ*_{(lo)})`` (Davison & Hinkley 1997, Eq 5.6).

    >>> basic_interval(20.0, np.arange(1.0, 40.0), 0.95)
    (1.0, 39.0)
    """
    lo, hi = percentile_interval(estimate, replicates, level)
    return (2.0 * estimate - hi, 2.0 * estimate - lo)


def basic_log_interval(estimate: float, replicates, level: float, *, transform=None, **_) -> tuple[float, float]:
    """Basic interval on the scale ``g`` of ``transform`` (default ``g(ξ) = log(ξ − 1)``), mapped back.

    >>> lo, hi = basic_log_interval(2.0, 1.0 + np.exp(np.linspace(-1, 1, 39)), 0.95)
    >>> round(lo, 6), round(hi, 6)
    (1.367879, 3.718282)
    """
    g, ginv = TRANSFORMS["xi"] if transform is None else transform
    u_hat = float(g(estimate))
    u_lo, u_hi = percentile_interval(u_hat, np.sort(g(_sorted_finite(replicates))), level)
    return _back(ginv, 2.0 * u_hat - u_hi, 2.0 * u_hat - u_lo)


def studentized_log_interval(estimate: float, replicates, level: float, *, se_inner=None, transform=None,
                             **_) -> tuple[float, float]:
    """Bootstrap-t on the scale ``g``: ``se`` of ``g(Φ̂*_j)`` by the delta method, ``se*_j |g'(Φ̂*_j)|``.

    ``g'`` is taken by a central difference, so any :data:`TRANSFORMS` entry works.
    """
    if se_inner is None:
        raise InvalidParameterError("se_inner: the studentized_log method needs the nested-bootstrap standard "
                                    "errors, got None")
    g, ginv = TRANSFORMS["xi"] if transform is None else transform
    reps = np.asarray(replicates, dtype=float).ravel()
    se_in = np.asarray(se_inner, dtype=float).ravel()
    if se_in.shape != reps.shape:
        raise InvalidParameterError(f"se_inner: expected shape {reps.shape} (one per replicate), got {se_in.shape}")
    ok = np.isfinite(reps) & np.isfinite(se_in) & (se_in > 0)
    h = 1e-6 * np.maximum(np.abs(reps[ok]), 1.0)
    slope = np.abs(g(reps[ok] + h) - g(reps[ok] - h)) / (2 * h)
    u = g(reps[ok])
    u_hat = float(g(estimate))
    good = np.isfinite(slope) & (slope > 0) & np.isfinite(u)
    t_star = np.sort((u[good] - u_hat) / (se_in[ok][good] * slope[good]))
    if t_star.size < 2:
        raise InsufficientDataError(f"se_inner: at least 2 replicates with a positive inner se are needed, "
                                    f"got {t_star.size}")
    se_b = float(np.std(g(_sorted_finite(reps)), ddof=1))
    alpha = 1.0 - level
    t_hi = order_statistic(t_star, 1 - alpha / 2, "upper")
    t_lo = order_statistic(t_star, alpha / 2, "lower")
    return _back(ginv, u_hat - t_hi * se_b, u_hat - t_lo * se_b)


def bca_interval(estimate: float, replicates, level: float, *, acceleration=None, **_) -> tuple[float, float]:
    """BCa interval (Efron 1987): ``α_i = Γ(z₀ + (z₀ + z_i)/(1 − a(z₀ + z_i)))``, mid-rank ``z₀``.

    ``acceleration`` ``a`` (module docstring); ``None`` or 0 gives the BC interval.

    >>> reps = np.linspace(1.0, 3.0, 199)
    >>> bca_interval(2.0, reps, 0.95, acceleration=0.0) == bc_percentile_interval(2.0, reps, 0.95)
    True
    """
    a = 0.0 if acceleration is None or not np.isfinite(acceleration) else float(acceleration)
    reps = _sorted_finite(replicates)
    frac = (np.count_nonzero(reps < estimate) + 0.5 * np.count_nonzero(reps == estimate)) / reps.size
    z0 = float(ndtri(frac))
    out = []
    for z in (float(ndtri((1.0 - level) / 2)), float(ndtri(1.0 - (1.0 - level) / 2))):
        with np.errstate(invalid="ignore", divide="ignore"):
            w = z0 + z
            denom = 1.0 - a * w
            out.append(float(ndtr(z0 + w / denom)) if denom > 0 else (1.0 if z > 0 else 0.0))
    a1 = 0.0 if np.isnan(out[0]) else out[0]
    a2 = 1.0 if np.isnan(out[1]) else out[1]
    return (order_statistic(reps, a1, "lower"), order_statistic(reps, a2, "upper"))


def _fdb_levels(estimate: float, replicates, inner, transform):
    """``(û, u*, u**, finite u*, both finite)`` on the scale ``g`` of ``transform`` (checks ``inner``)."""
    if inner is None:
        raise InvalidParameterError("inner: the fdb_* methods need the second-level replicates (one per "
                                    "first-level replicate), got None")
    g = (TRANSFORMS["xi"] if transform is None else transform)[0]
    reps = np.asarray(replicates, dtype=float).ravel()
    inn = np.asarray(inner, dtype=float).ravel()
    if inn.shape != reps.shape:
        raise InvalidParameterError(f"inner: expected shape {reps.shape} (one per replicate), got {inn.shape}")
    u_hat = float(g(estimate))
    u1, u2 = g(reps), g(inn)
    ok1 = np.isfinite(u1)
    return u_hat, u1, u2, ok1, ok1 & np.isfinite(u2)


def _fdb_roots(estimate: float, replicates, inner, transform):
    """``(û, sorted R*, sorted R**)`` on the scale ``g`` (pairs with both levels finite for ``R**``)."""
    u_hat, u1, u2, ok1, ok2 = _fdb_levels(estimate, replicates, inner, transform)
    r1, r2 = np.sort(u1[ok1] - u_hat), np.sort(u2[ok2] - u1[ok2])
    if r1.size < 2 or r2.size < 2:
        raise InsufficientDataError(f"inner: at least 2 finite first- and second-level replicates are needed, "
                                    f"got {r1.size} and {r2.size}")
    return u_hat, r1, r2


def _cdf(sorted_values: np.ndarray, x: float) -> float:
    """Empirical CDF at ``x`` on the ``(B+1)`` rank scale of :func:`order_statistic`, ties counted half.

    ``(#{< x} + #{= x}/2 + 1/2)/(B + 1)``: at the ``k``-th of ``B`` distinct values it is
    ``k/(B + 1)``, whose order statistic is that value again, so an uncalibrated
    level maps onto itself.
    """
    below = np.searchsorted(sorted_values, x, side="left")
    upto = np.searchsorted(sorted_values, x, side="right")
    return float((below + 0.5 * (upto - below) + 0.5) / (sorted_values.size + 1))


def fdb_basic_log_interval(estimate: float, replicates, level: float, *, inner=None, transform=None,
                           **_) -> tuple[float, float]:
    """``basic_log`` with each tail level calibrated by the fast double bootstrap (module docstring).

    When ``R**`` has the distribution of ``R*`` nothing moves and the interval is ``basic_log``:

    >>> u = np.linspace(-1, 1, 39)                                 # g(ξ*) = log(ξ* − 1), ξ̂ = 2 so g(ξ̂) = 0
    >>> reps, inner = 1.0 + np.exp(u), 1.0 + np.exp(u + u[::-1])   # R** = u[::-1]: the same set as R* = u
    >>> fdb_basic_log_interval(2.0, reps, 0.95, inner=inner) == basic_log_interval(2.0, reps, 0.95)
    True
    """
    g, ginv = TRANSFORMS["xi"] if transform is None else transform
    u_hat, r1, r2 = _fdb_roots(estimate, replicates, inner, (g, ginv))
    alpha = 1.0 - level
    a_lo = _cdf(r2, order_statistic(r1, alpha / 2, "lower"))       # level of the upper limit's tail
    a_hi = _cdf(r2, order_statistic(r1, 1 - alpha / 2, "upper"))   # level of the lower limit's tail
    hi = u_hat - order_statistic(r1, a_lo, "lower")
    lo = u_hat - order_statistic(r1, a_hi, "upper")
    return _back(ginv, lo, hi)


def fdb_percentile_interval(estimate: float, replicates, level: float, *, inner=None, transform=None,
                            **_) -> tuple[float, float]:
    """The percentile interval with each tail level calibrated by the fast double bootstrap (on the scale ``g``)."""
    g, ginv = TRANSFORMS["xi"] if transform is None else transform
    u_hat, r1, r2 = _fdb_roots(estimate, replicates, inner, (g, ginv))
    alpha = 1.0 - level
    top = _cdf(r2, -order_statistic(r1, alpha / 2, "lower"))      # 1 − level of the upper limit's tail
    bottom = _cdf(r2, -order_statistic(r1, 1 - alpha / 2, "upper"))
    return _back(ginv, u_hat + order_statistic(r1, bottom, "lower"), u_hat + order_statistic(r1, top, "upper"))


#: bound on |s| of :func:`fdb_grid_log_interval` (module docstring)
GRID_SLOPE_CLIP = 0.5


def fdb_grid_log_interval(estimate: float, replicates, level: float, *, inner=None, transform=None,
                          **_) -> tuple[float, float]:
    """``basic_log`` with the root's drift over the parameter taken from the replicate pairs (module docstring).

    A second level whose roots do not move with the parameter leaves ``basic_log``:

    >>> u = np.linspace(-1, 1, 39)
    >>> reps, inner = 1.0 + np.exp(u), 1.0 + np.exp(u + 0.1)          # R** = 0.1 everywhere: slope 0
    >>> fdb_grid_log_interval(2.0, reps, 0.95, inner=inner) == basic_log_interval(2.0, reps, 0.95)
    True
    """
    g, ginv = TRANSFORMS["xi"] if transform is None else transform
    u_hat, u1, u2, ok1, ok2 = _fdb_levels(estimate, replicates, inner, (g, ginv))
    r1 = np.sort(u1[ok1] - u_hat)
    x, r2 = u1[ok2] - u_hat, u2[ok2] - u1[ok2]
    if r1.size < 2 or r2.size < 3:
        raise InsufficientDataError(f"inner: at least 2 finite first- and 3 second-level replicates are needed, "
                                    f"got {r1.size} and {r2.size}")
    xc = x - x.mean()
    sxx = float(xc @ xc)
    slope = float(xc @ (r2 - r2.mean()) / sxx) if sxx > 0 else 0.0
    slope = min(max(slope, -GRID_SLOPE_CLIP), GRID_SLOPE_CLIP)
    alpha = 1.0 - level
    q_lo, q_hi = order_statistic(r1, alpha / 2, "lower"), order_statistic(r1, 1 - alpha / 2, "upper")
    return _back(ginv, u_hat - q_hi / (1.0 + slope), u_hat - q_lo / (1.0 + slope))


def grid_interval(estimate: float, replicates, level: float, *, grid=None, transform=None,
                  **_) -> tuple[float, float]:
    """Hansen's (1999) grid bootstrap by test inversion (:mod:`cpa_stream.assess.grid_bootstrap`).

    ``grid`` is the window's :class:`~cpa_stream.assess.grid_bootstrap.GridDraws` (on ``log(ξ − 1)``);
    ``replicates`` are not used. ξ and η (the same scale) only: without a grid (τ_s, the ARMA
    route) the limits are NaN.
    """
    if grid is None:
        return (float("nan"), float("nan"))
    g, ginv = TRANSFORMS["xi"] if transform is None else transform
    lo, hi = grid_invert(grid.u, grid.reps, float(g(estimate)), level)
    return _back(ginv, lo, hi)


INTERVAL_METHODS: dict[str, Callable[..., tuple[float, float]]] = {
    "normal": normal_interval,
    "bc_normal": bc_normal_interval,
    "percentile": percentile_interval,
    "bc_percentile": bc_percentile_interval,
    "bootstrap_t": bootstrap_t_interval,
    "basic": basic_interval,
    "basic_log": basic_log_interval,
    "studentized_log": studentized_log_interval,
    "bca": bca_interval,
    "fdb_basic_log": fdb_basic_log_interval,
    "fdb_percentile": fdb_percentile_interval,
    "fdb_grid_log": fdb_grid_log_interval,
    "grid": grid_interval,
}

#: methods that need the nested-bootstrap ``se_inner``
NESTED_METHODS: tuple[str, ...] = ("bootstrap_t", "studentized_log")
#: methods that need one second-level replicate per first-level replicate (the fast double bootstrap)
INNER_METHODS: tuple[str, ...] = ("fdb_basic_log", "fdb_percentile", "fdb_grid_log")
#: methods that need the grid bootstrap's constrained draws (:mod:`cpa_stream.assess.grid_bootstrap`)
GRID_METHODS: tuple[str, ...] = ("grid",)

def _truncate(ci: tuple[float, float], lower_bound: float | None, upper_bound: float | None) -> tuple[float, float]:
    lo, hi = ci
    if lower_bound is not None:
        lo, hi = max(lo, lower_bound), max(hi, lower_bound)
    if upper_bound is not None:
        lo, hi = min(lo, upper_bound), min(hi, upper_bound)
    return (lo, hi)


def summarise(
    estimate: float,
    replicates,
    *,
    level: float = 0.95,
    methods=("normal", "bc_normal", "percentile", "bc_percentile"),
    se_inner=None,
    lower_bound: float | None = None,
    upper_bound: float | None = None,
    statistic: str | None = None,
    acceleration: float | None = None,
    inner=None,
    grid=None,
):
    """Bias (T2.13), bias-corrected value (T2.14), se (T2.15) and the requested intervals.

    Non-finite replicates (unstable refits) are excluded here; the caller counts
    and reports them. ``lower_bound`` / ``upper_bound`` truncate the limits
    (ξ ≥ 1, η ≤ 1; docs/methods.md#truncation). ``statistic`` (``"xi"``, ``"eta"``, ``"settling_time"``) picks the
    scale of the ``*_log`` methods (:data:`TRANSFORMS`; default ``"xi"``);
    ``acceleration`` is BCa's ``a``; ``inner`` the second-level replicates of the
    ``fdb_*`` methods (aligned with ``replicates``); ``grid`` the window's grid-bootstrap draws
    (``"grid"``; ξ and η only).

    Returns
    -------
    IndexEstimate

    Examples
    --------
    >>> import numpy as np
    >>> est = summarise(1.5, np.linspace(1.2, 1.9, 39), methods=("percentile",), lower_bound=1.0)
    >>> est.ci["percentile"]
    (1.2, 1.9)
    """
    level = check_level(level)
    methods = check_methods(methods)
    reps = _sorted_finite(replicates)
    mean = float(reps.mean())
    se = float(np.std(reps, ddof=1))
    bias = mean - float(estimate)
    transform = TRANSFORMS.get("xi" if statistic is None else statistic, _IDENTITY)
    ci = {}
    for name in methods:
        aligned = name in NESTED_METHODS or name in INNER_METHODS
        raw = INTERVAL_METHODS[name](float(estimate), replicates if aligned else reps, level, se_inner=se_inner,
                                     transform=transform, acceleration=acceleration, inner=inner, grid=grid)
        ci[name] = _truncate(raw, lower_bound, upper_bound)
    return IndexEstimate(
        value=float(estimate),
        bias=bias,
        se=se,
        bias_negligible=bool(abs(bias) < NEGLIGIBLE_BIAS_SE * se) if se > 0 else bias == 0,
        bias_corrected=2.0 * float(estimate) - mean,
        ci=ci,
        level=level,
    )
