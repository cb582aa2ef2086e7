"""One-window assessment: the call the streaming pipeline and the CLI use.

:func:`assess_window` fits the window, bootstraps ξ, η and τ_s
(:func:`cpa_stream.assess.bootstrap.residual_bootstrap`), forms the requested intervals
(:mod:`cpa_stream.assess.intervals`) and returns a :class:`~cpa_stream.assess.results.WindowAssessment`
whose ``to_dict()`` is the window record (docs/formats.md#window-record).

Examples
--------
>>> import numpy as np
>>> from scipy.signal import lfilter
>>> y = lfilter([1], [1, -0.7], np.random.default_rng(3).standard_normal(500))
>>> w = assess_window(y, delay_samples=2, config=AssessmentConfig(reps=99, order=1), seed=0)
>>> w.model, w.n, w.harris["xi"].ci["percentile"][0] >= 1.0
('ar(1)', 500, True)
"""
from __future__ import annotations

import numpy as np

from cpa_stream.assess.acceleration import lag_product_acceleration
from cpa_stream.assess.bias_corrected import bootstrap_replicates
from cpa_stream.assess.bootstrap import AssessmentConfig, BootstrapResult, result_diagnostics
from cpa_stream.assess.intervals import INNER_METHODS, NESTED_METHODS, summarise
from cpa_stream.assess.results import IndexEstimate, WindowAssessment
from cpa_stream.errors import InvalidParameterError

__all__ = ["assess_window", "AssessmentConfig", "summarise_bootstrap", "window_acceleration"]

#: ξ limits truncate below at 1; η = 1/ξ lies in (0, 1], so its limits are clamped to [0, 1]
#: (the normal interval, η ± z·se, otherwise goes below 0 on poorly performing loops); τ_s ≥ 0.
_BOUNDS = {"xi": (1.0, None), "eta": (0.0, 1.0), "settling_time": (0.0, None)}


def _estimate(res: BootstrapResult, name: str, config: AssessmentConfig, acceleration: float | None = None) -> IndexEstimate:
    """Summarise one statistic; an index with no usable point value or replicates is all-NaN."""
    value = res.estimate[name]
    reps = res.replicates[name]
    methods = config.methods
    finite = np.isfinite(reps)
    if not np.isfinite(value) or finite.sum() < 2:
        nan = float("nan")
        return IndexEstimate(value, nan, nan, False, nan, {m: (nan, nan) for m in methods}, config.level)
    se_inner = None if res.se_inner is None else res.se_inner[name]
    inner = None if res.inner is None else res.inner[name]
    grid = res.grid if name in ("xi", "eta") else None
    lo, hi = _BOUNDS[name]
    try:
        return summarise(value, reps, level=config.level, methods=methods, se_inner=se_inner, lower_bound=lo,
                         upper_bound=hi, statistic=name, acceleration=acceleration, inner=inner, grid=grid)
    except ValueError:
        # a nested method without enough positive inner se (a discrete τ_s can have se* = 0 everywhere),
        # or an fdb_* method without enough finite second-level replicates
        others = tuple(m for m in methods if m not in NESTED_METHODS + INNER_METHODS) or ("normal",)
        est = summarise(value, reps, level=config.level, methods=others, lower_bound=lo, upper_bound=hi,
                        statistic=name, acceleration=acceleration)
        ci = dict(est.ci)
        for m in NESTED_METHODS + INNER_METHODS:
            if m in methods:
                ci[m] = (float("nan"), float("nan"))
        ci = {m: ci[m] for m in methods}
        return IndexEstimate(est.value, est.bias, est.se, est.bias_negligible, est.bias_corrected, ci, est.level)


def window_acceleration(y, res: BootstrapResult, config: AssessmentConfig, delay_samples: int) -> dict[str, float]:
    """BCa accelerations per statistic (ξ from the window's lag products, η = −a_ξ, τ_s: 0), or {} without BCa."""
    if "bca" not in config.methods:
        return {}
    arr = np.asarray(y, dtype=float)
    if config.difference:
        arr = np.diff(arr, n=config.difference)
    a = lag_product_acceleration(arr, order=max(1, res.ar.size - 1), delay_samples=delay_samples)
    return {"xi": a, "eta": -a, "settling_time": 0.0}


def summarise_bootstrap(res: BootstrapResult, config: AssessmentConfig,
                        acceleration: dict[str, float] | None = None) -> dict[str, IndexEstimate]:
    """:class:`IndexEstimate` for ``"xi"``, ``"eta"`` and ``"settling_time"`` of a bootstrap run.

    ``acceleration`` holds BCa's ``a`` per statistic (:func:`window_acceleration`).
    """
    acc = acceleration or {}
    return {name: _estimate(res, name, config, acc.get(name)) for name in ("xi", "eta", "settling_time")}


def assess_window(
    y,
    *,
    delay_samples: int,
    config: AssessmentConfig | None = None,
    seed=None,
    start_s: float = 0.0,
    end_s: float | None = None,
    ts_s: float = 1.0,
    stationary: bool | None = None,
) -> WindowAssessment:
    """Assess one window of the controlled variable (docs/methods.md#harris-index, docs/methods.md#residual-bootstrap).

    Parameters
    ----------
    y : array_like, shape (N,)
        The window (finite samples on one grid; gaps must be handled upstream).
    delay_samples : int
        Harris horizon ``b`` (docs/methods.md#harris-horizon-b).
    config : AssessmentConfig, optional
        Defaults to ``AssessmentConfig()``.
    seed : None, int, SeedSequence or Generator
        Reproducibility of the bootstrap draws.
    start_s : float
        Plant time of the first sample.
    end_s : float, optional
        Plant time one past the last sample; default ``start_s + N·ts_s``.
    ts_s : float
        Sample time in seconds.
    stationary : bool, optional
        The caller's stationarity verdict (e.g. the pipeline's test). Default:
        ``True`` unless ``config.difference > 0`` (the user declared it non-stationary).

    Returns
    -------
    WindowAssessment
    """
    config = AssessmentConfig() if config is None else config
    if not (isinstance(ts_s, (int, float)) and ts_s > 0):
        raise InvalidParameterError(f"ts_s: expected a sample time > 0 seconds, got {ts_s!r}")
    n = int(np.size(y))
    res = bootstrap_replicates(y, delay_samples=delay_samples, config=config, seed=seed)
    est = summarise_bootstrap(res, config, window_acceleration(y, res, config, delay_samples))
    return WindowAssessment(
        start_s=float(start_s),
        end_s=float(start_s + n * ts_s if end_s is None else end_s),
        n=n,
        stationary=bool(config.difference == 0 if stationary is None else stationary),
        order=res.order,
        model=res.model,
        harris={"xi": est["xi"], "eta": est["eta"]},
        settling_time=est["settling_time"],
        flags=res.flags,
        diagnostics=result_diagnostics(res, config),
    )
