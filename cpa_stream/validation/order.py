"""Model-order study (thesis §2.3): fixed order against AIC order per window.

For every ``N`` the scenario is simulated ``mc`` times; every window is fitted
at each fixed AR order, with the AIC-selected order (``1..max_order``) and,
optionally, as ARMA(p, q). All fits of one kind are one batched call over the
``(mc, N)`` block. The report: the sampling distribution of ``ξ̂`` per model
(mean, variance, quantiles, bias against the true and the pseudo-true ξ) and
the histogram of the AIC orders.

Examples
--------
>>> res = order_study(n_values=(200,), mc=20, fixed_orders=(10,), seed=1)
>>> sorted(res.by_n[200].models), sum(res.by_n[200].order_histogram.values())
(['ar(10)', 'ar(aic)'], 20)
"""
from __future__ import annotations

import time
from collections import Counter
from dataclasses import dataclass
from typing import Literal

import numpy as np

from cpa_stream.models.ar import fit_ar
from cpa_stream.models.ar_select import select_ar_order
from cpa_stream.models.arma import fit_arma
from cpa_stream.errors import InvalidParameterError
from cpa_stream.assess.indices import closed_loop_indices
from cpa_stream.sim import get_scenario
from cpa_stream.validation.aggregate import SamplingDistribution, sampling_distribution
from cpa_stream.validation.coverage import _ints, simulate_windows
from cpa_stream.validation.truth import ScenarioTruth, scenario_truth

__all__ = ["OrderAtN", "OrderStudyResult", "order_study"]


@dataclass(frozen=True)
class OrderAtN:
    """Order-study results at one window length.

    Attributes
    ----------
    n : int
    models : dict[str, SamplingDistribution]
        ``"ar(p)"`` per fixed order, ``"ar(aic)"``, and ``"arma(p,q)"`` when asked.
    pseudo_true : dict[str, float]
        The value each AR model converges to (``"ar(aic)"``: pseudo-true ξ of the
        modal AIC order).
    order_histogram : dict[int, int]
        AIC-selected orders.
    elapsed_s : float
    """

    n: int
    models: dict[str, SamplingDistribution]
    pseudo_true: dict[str, float]
    order_histogram: dict[int, int]
    elapsed_s: float

    def to_dict(self) -> dict:
        return {"models": {k: {**v.to_dict(), "pseudo_true": self.pseudo_true.get(k)} for k, v in self.models.items()},
                "order_histogram": {str(k): v for k, v in sorted(self.order_histogram.items())},
                "elapsed_s": self.elapsed_s}


@dataclass(frozen=True)
class OrderStudyResult:
    """The whole order study; ``to_dict()`` is what ``validate order --json`` writes."""

    scenario: str
    truth: ScenarioTruth
    by_n: dict[int, OrderAtN]
    settings: dict

    def to_dict(self) -> dict:
        return {"scenario": self.scenario, "true": {"xi": self.truth.xi, "settling_time": self.truth.settling_time},
                "config": dict(self.settings), "by_n": {str(n): r.to_dict() for n, r in self.by_n.items()}}


def _xi(ar, ma, b: int) -> np.ndarray:
    return np.asarray(closed_loop_indices(ar, ma, delay_samples=b).xi, dtype=float)


def order_study(
    scenario: str = "harris-example",
    *,
    n_values=(50, 100, 200, 500, 1000),
    mc: int = 400,
    fixed_orders=(10, 20),
    max_order: int = 20,
    arma_order: tuple[int, int] | None = None,
    arma_method: Literal["css", "ml"] = "css",
    seed: int = 0,
) -> OrderStudyResult:
    """Sampling distribution of ``ξ̂`` at fixed AR orders, AIC order and (optionally) ARMA.

    Windows are the same as the coverage study's for equal ``seed`` and ``N``
    (:func:`.coverage.simulate_windows`). Unstable fits give non-finite ``ξ̂``,
    counted in ``n_invalid`` of each distribution.
    """
    n_values = _ints("n_values", n_values, 20)
    fixed = _ints("fixed_orders", fixed_orders, 1) if fixed_orders else ()
    _ints("mc", (mc,), 2)
    _ints("max_order", (max_order,), 1)
    if arma_method not in ("css", "ml"):
        raise InvalidParameterError(f"arma_method: expected 'css' or 'ml', got {arma_method!r}")
    truth = scenario_truth(get_scenario(scenario), max_order=max((max_order, *fixed)))
    b = truth.delay_samples
    by_n = {}
    for n in n_values:
        t0 = time.perf_counter()
        y = simulate_windows(scenario, n, mc, seed)
        models, pseudo = {}, {}
        for p in fixed:
            f = fit_ar(y, p)
            models[f"ar({p})"] = sampling_distribution(_xi(f.ar, None, b), truth.xi, strict=False)
            pseudo[f"ar({p})"] = truth.pseudo_true_xi[p]
        sel = select_ar_order(y, max_order, ic="aic")
        orders = np.asarray(sel.order).astype(int)
        models["ar(aic)"] = sampling_distribution(_xi(sel.ar, None, b), truth.xi, strict=False)
        hist = Counter(int(p) for p in orders)
        pseudo["ar(aic)"] = truth.pseudo_true_xi[hist.most_common(1)[0][0]]
        if arma_order is not None:
            fa = fit_arma(y, int(arma_order[0]), int(arma_order[1]), method=arma_method)
            models[f"arma({arma_order[0]},{arma_order[1]})"] = sampling_distribution(_xi(fa.ar, fa.ma, b), truth.xi, strict=False)
        by_n[n] = OrderAtN(n, models, pseudo, dict(sorted(hist.items())), time.perf_counter() - t0)
    settings = {"n_values": list(n_values), "mc": mc, "fixed_orders": list(fixed), "max_order": max_order,
                "arma_order": None if arma_order is None else list(arma_order), "arma_method": arma_method, "seed": seed}
    return OrderStudyResult(scenario, truth, by_n, settings)
