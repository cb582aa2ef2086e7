"""One Monte Carlo window: bootstrap and analytic intervals, kept as a plain record.

:func:`assess_mc_window` runs :func:`cpa_stream.assess.bootstrap.residual_bootstrap`
(batched over the B replicates) on one simulated window, forms every requested
bootstrap interval for ``ξ`` and ``τ_s`` (and, for ``ξ``, the same intervals
from the first ``B'`` replicates for every ``B'`` of a grid — replicates are
i.i.d. given the window, so a prefix *is* a ``B'``-replicate bootstrap, and the
coverage-vs-B curve costs no extra fits), and the analytic comparators of
:mod:`cpa_stream.assess.analytic`. The result is a :class:`WindowRecord`, which
round-trips through ``to_dict`` / ``from_dict`` so that a long study can be
written chunk by chunk and resumed.

A method that cannot produce an interval on a window (an unstable fit, a
profile likelihood that does not converge) records ``(nan, nan)``; the
aggregation counts it as failed, never as covered or silently absent.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.special import ndtri

from cpa_stream.assess.analytic import (
    delta_method_interval,
    normal_method_interval,
    normal_method_variance,
    profile_likelihood_interval,
)
from cpa_stream.assess.assessment import summarise_bootstrap, window_acceleration
from cpa_stream.assess.bias_corrected import bootstrap_replicates
from cpa_stream.assess.bootstrap import AssessmentConfig
from cpa_stream.assess.intervals import ALL_METHODS, summarise
from cpa_stream.errors import CpaError

__all__ = ["WindowRecord", "assess_mc_window", "ANALYTIC_METHODS", "BOOTSTRAP_METHODS"]

BOOTSTRAP_METHODS: tuple[str, ...] = ALL_METHODS
#: analytic comparators (docs/methods.md#analytic-comparators); only the normal method exists for the ARMA route
ANALYTIC_METHODS: tuple[str, ...] = ("normal_method", "delta", "profile_likelihood")
_NAN2 = (math.nan, math.nan)
_BOUNDS = {"xi": (1.0, None), "settling_time": (0.0, None)}


def _num(x) -> float:
    return math.nan if x is None else float(x)


def _json(x: float) -> float | None:
    return None if not math.isfinite(x) else float(x)


@dataclass(frozen=True)
class WindowRecord:
    """Everything the aggregation needs from one Monte Carlo window.

    Attributes
    ----------
    index : int
        Window number within its ``N`` (also fixes its bootstrap seed).
    order : int
        Model order of the window's fit (AR ``p̂``; ARMA ``p``); −1 if the fit failed.
    estimate, bias, se : dict[str, float]
        Point estimate, bootstrap bias (T2.13) and ``se_B`` (T2.15) per statistic
        (``"xi"``, ``"settling_time"``).
    ci : dict[str, dict[str, tuple[float, float]]]
        ``ci[stat][method] = (lo, hi)``; analytic methods only under ``"xi"``.
    analytic_se : dict[str, float]
        Standard error each analytic method used (NaN: none / failed).
    ci_by_b : dict[int, dict[str, tuple[float, float]]]
        ``ξ`` intervals from the first ``B'`` replicates, per ``B'`` of the grid.
    n_invalid_replicates : int
        Bootstrap replicates of ``ξ`` left out (unstable refits).
    error : str
        Why the window produced nothing ("" when it did).
    """

    index: int
    order: int
    estimate: dict[str, float]
    bias: dict[str, float]
    se: dict[str, float]
    ci: dict[str, dict[str, tuple[float, float]]]
    analytic_se: dict[str, float] = field(default_factory=dict)
    ci_by_b: dict[int, dict[str, tuple[float, float]]] = field(default_factory=dict)
    n_invalid_replicates: int = 0
    error: str = ""

    def to_dict(self) -> dict:
        """JSON-ready (NaN → ``None``)."""
        pair = lambda lh: [_json(lh[0]), _json(lh[1])]  # noqa: E731
        return {
            "index": self.index, "order": self.order, "error": self.error,
            "n_invalid_replicates": self.n_invalid_replicates,
            "estimate": {k: _json(v) for k, v in self.estimate.items()},
            "bias": {k: _json(v) for k, v in self.bias.items()},
            "se": {k: _json(v) for k, v in self.se.items()},
            "ci": {s: {m: pair(v) for m, v in d.items()} for s, d in self.ci.items()},
            "analytic_se": {k: _json(v) for k, v in self.analytic_se.items()},
            "ci_by_b": {str(b): {m: pair(v) for m, v in d.items()} for b, d in self.ci_by_b.items()},
        }

    @classmethod
    def from_dict(cls, d: dict) -> WindowRecord:
        pair = lambda lh: (_num(lh[0]), _num(lh[1]))  # noqa: E731
        return cls(
            index=int(d["index"]), order=int(d["order"]), error=str(d.get("error", "")),
            n_invalid_replicates=int(d.get("n_invalid_replicates", 0)),
            estimate={k: _num(v) for k, v in d["estimate"].items()},
            bias={k: _num(v) for k, v in d["bias"].items()},
            se={k: _num(v) for k, v in d["se"].items()},
            ci={s: {m: pair(v) for m, v in dd.items()} for s, dd in d["ci"].items()},
            analytic_se={k: _num(v) for k, v in d.get("analytic_se", {}).items()},
            ci_by_b={int(b): {m: pair(v) for m, v in dd.items()} for b, dd in d.get("ci_by_b", {}).items()},
        )


def _failed(index: int, config: AssessmentConfig, analytic: tuple[str, ...], error: str) -> WindowRecord:
    stats = ("xi", "settling_time")
    ci = {s: {m: _NAN2 for m in config.methods} for s in stats}
    ci["xi"].update({m: _NAN2 for m in analytic})
    nan = {s: math.nan for s in stats}
    return WindowRecord(index, -1, dict(nan), dict(nan), dict(nan), ci, {m: math.nan for m in analytic}, {}, 0, error)


def _analytic(y: np.ndarray, method: str, res, delay_samples: int, config: AssessmentConfig, level: float):
    """``((lo, hi), se)`` of one analytic comparator; ``(nan, nan), nan`` when it cannot be formed."""
    try:
        if res.model.startswith("arma"):  # the class the window ran ("auto" chooses per window)
            if method != "normal_method":
                return _NAN2, math.nan
            xi = res.estimate["xi"]
            se = math.sqrt(normal_method_variance(res.ar, res.ma, delay_samples=delay_samples, nobs=res.n))
            half = float(ndtri(1.0 - (1.0 - level) / 2.0)) * se
            return (max(1.0, xi - half), max(1.0, xi + half)), se
        fn = {"normal_method": normal_method_interval, "delta": delta_method_interval,
              "profile_likelihood": profile_likelihood_interval}[method]
        out = fn(y, delay_samples=delay_samples, order=res.order, level=level)
        return (float(out.ci[0]), float(out.ci[1])), float(out.se)
    except (CpaError, ArithmeticError, np.linalg.LinAlgError):
        return _NAN2, math.nan


def _by_b(res, config: AssessmentConfig, b_grid: tuple[int, ...]) -> dict[int, dict[str, tuple[float, float]]]:
    out = {}
    reps = res.replicates["xi"]
    se_in = None if res.se_inner is None else res.se_inner["xi"]
    inner = None if res.inner is None else res.inner["xi"]
    for b in b_grid:
        try:
            est = summarise(res.estimate["xi"], reps[:b], level=config.level, methods=config.methods,
                            se_inner=None if se_in is None else se_in[:b], lower_bound=1.0,
                            inner=None if inner is None else inner[:b], grid=getattr(res, "grid", None))
            out[b] = {m: (float(v[0]), float(v[1])) for m, v in est.ci.items()}
        except (CpaError, ValueError):
            out[b] = {m: _NAN2 for m in config.methods}
    return out


def assess_mc_window(
    y,
    index: int,
    *,
    delay_samples: int,
    config: AssessmentConfig,
    seed,
    analytic: tuple[str, ...] = ("normal_method", "delta"),
    b_grid: tuple[int, ...] = (),
) -> WindowRecord:
    """Bootstrap and analytic intervals of one simulated window.

    Parameters
    ----------
    y : ndarray, shape (N,)
    index : int
        Window number (stored; the caller derives ``seed`` from it).
    delay_samples : int
        Harris horizon ``b``.
    config : AssessmentConfig
        Bootstrap settings (``methods`` are the bootstrap interval methods).
    seed : int, SeedSequence or Generator
    analytic : tuple of str
        Analytic comparators (:data:`ANALYTIC_METHODS`), computed at the
        window's fitted order (AR) or model (ARMA: normal method only).
    b_grid : tuple of int
        Replicate counts ``B' ≤ config.reps`` for the coverage-vs-B curve.

    Examples
    --------
    >>> from cpa_stream.sim import get_scenario
    >>> y = get_scenario("harris-example").simulate(200, seed=1).y[0]
    >>> rec = assess_mc_window(y, 0, delay_samples=4, config=AssessmentConfig(reps=99, order=4), seed=2)
    >>> sorted(rec.ci["xi"]), rec.order
    (['basic_log', 'bc_normal', 'bc_percentile', 'delta', 'normal', 'normal_method', 'percentile'], 4)
    """
    y = np.asarray(y, dtype=float)
    try:
        res = bootstrap_replicates(y, delay_samples=delay_samples, config=config, seed=seed)
    except (CpaError, ArithmeticError, np.linalg.LinAlgError) as exc:
        return _failed(index, config, analytic, f"{type(exc).__name__}: {exc}")
    est = summarise_bootstrap(res, config, window_acceleration(y, res, config, delay_samples))
    stats = ("xi", "settling_time")
    ci = {s: {m: (float(v[0]), float(v[1])) for m, v in est[s].ci.items()} for s in stats}
    a_se = {}
    for m in analytic:
        ci["xi"][m], a_se[m] = _analytic(y, m, res, delay_samples, config, config.level)
    return WindowRecord(
        index=int(index), order=int(res.order),
        estimate={s: float(res.estimate[s]) for s in stats},
        bias={s: float(est[s].bias) for s in stats}, se={s: float(est[s].se) for s in stats},
        ci=ci, analytic_se=a_se, ci_by_b=_by_b(res, config, tuple(b_grid)),
        n_invalid_replicates=int(res.n_invalid["xi"]),
    )
