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

Why no BCa
----------
BCa needs an acceleration constant ``a``, normally the skewness of the jackknife
influence values of ``Φ̂``. For this model-based residual bootstrap the data are
not i.i.d. observations: deleting one sample of a time series does not delete
one independent unit, and the jackknife over residuals would require refitting
the model with a residual removed, which has no defined effect on the filtered
series. There is no accepted, justified ``a`` for the AR/ARMA residual
bootstrap of a ratio of impulse-response sums, so BCa is not offered; BC
(``a = 0``, T2.21) and bootstrap-t are the methods the thesis validated.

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

from cpa_stream.errors import InsufficientDataError, InvalidParameterError
from cpa_stream.assess.results import IndexEstimate

__all__ = [
    "IntervalMethod",
    "INTERVAL_METHODS",
    "ALL_METHODS",
    "normal_interval",
    "bc_normal_interval",
    "percentile_interval",
    "bc_percentile_interval",
    "bootstrap_t_interval",
    "order_statistic",
    "check_level",
    "check_methods",
    "summarise",
    "NEGLIGIBLE_BIAS_SE",
]

IntervalMethod = Literal["normal", "bc_normal", "percentile", "bc_percentile", "bootstrap_t"]
ALL_METHODS: tuple[str, ...] = get_args(IntervalMethod)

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


INTERVAL_METHODS: dict[str, Callable[..., tuple[float, float]]] = {
    "normal": normal_interval,
    "bc_normal": bc_normal_interval,
    "percentile": percentile_interval,
    "bc_percentile": bc_percentile_interval,
    "bootstrap_t": bootstrap_t_interval,
}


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
):
    """Bias (T2.13), bias-corrected value (T2.14), se (T2.15) and the requested intervals.

    Non-finite replicates (unstable refits) are excluded here; the caller counts
    and reports them. ``lower_bound`` / ``upper_bound`` truncate the limits
    (ξ ≥ 1, η ≤ 1; docs/methods.md#truncation).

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
    ci = {}
    for name in methods:
        raw = INTERVAL_METHODS[name](float(estimate), replicates if name == "bootstrap_t" else reps, level, se_inner=se_inner)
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
