"""The exact indices of a simulated closed loop, and the AR(p) pseudo-true values.

A Monte Carlo study needs the value an interval should cover. For a SISO loop
with a transfer-function controller acting on ``y`` (the Harris example, PI
loops) the closed-loop disturbance response is rational,

    y/a = G_d / (1 + K G) = (d_n k_d g_d) / (d_d (k_d g_d + k_n g_n)),

so ``ψ`` and hence ``ξ`` and ``τ_s`` follow exactly from
:func:`cpa_stream.assess.indices.closed_loop_indices`. The AR route fits an AR(p)
*projection* of that process; as ``N → ∞`` least squares converges to the
Yule–Walker solution at the true autocovariance (statsmodels ``arma_acovf``),
whose indices are the *pseudo-true* values the AR-based intervals really
estimate (docs/methods.md#worked-example: AR(10) 1.299, AR(20) 1.387 against ξ = 1.516 on the example).

Examples
--------
>>> from cpa_stream.sim import get_scenario
>>> t = scenario_truth(get_scenario("harris-example"), max_order=20)
>>> round(t.xi, 6), t.settling_time, t.delay_samples
(1.516078, 6, 4)
>>> round(t.pseudo_true_xi[10], 3), round(t.pseudo_true_xi[20], 3)
(1.299, 1.387)
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve_toeplitz
from statsmodels.tsa.arima_process import arma_acovf

from cpa_stream.errors import InvalidParameterError
from cpa_stream.assess.indices import closed_loop_indices

__all__ = ["ScenarioTruth", "scenario_truth", "truth_from_polynomials", "closed_loop_polynomials"]

_ACOVF_LAGS = 4096  # the example's slowest pole is 0.93: ρ decays far below 1e-12 by then


@dataclass(frozen=True)
class ScenarioTruth:
    """Exact indices of a scenario and the AR(p) pseudo-true values.

    Attributes
    ----------
    scenario : str
    xi, eta : float
        True Harris index ``ξ`` and ``η = 1/ξ``.
    settling_time : int
        True ``τ_s`` (0-based lag, docs/methods.md#settling-time).
    delay_samples : int
        Harris horizon ``b`` (the plant's delay, ZOH sample included).
    threshold : float
        ``ε_s`` used for ``τ_s``.
    ar, ma : ndarray
        Monic closed-loop polynomials, ``A y = C a``.
    pseudo_true_xi : dict[int, float]
        ``ξ`` of the AR(p) projection, ``p = 1..max_order``.
    pseudo_true_settling_time : dict[int, int]
        ``τ_s`` of the AR(p) projection (−1 where rejected).
    """

    scenario: str
    xi: float
    eta: float
    settling_time: int
    delay_samples: int
    threshold: float
    ar: np.ndarray
    ma: np.ndarray
    pseudo_true_xi: dict[int, float]
    pseudo_true_settling_time: dict[int, int]


def closed_loop_polynomials(scenario) -> tuple[np.ndarray, np.ndarray, int]:
    """``(ar, ma, b)`` of ``y/a`` for a SISO scenario whose controller feeds back ``y``.

    Raises
    ------
    InvalidParameterError
        For MIMO loops, input/set-point dither, or controllers other than a
        transfer function on ``y`` (their truth is not a single rational ψ here).
    """
    loop = scenario.loop
    ctl = loop.controller
    if loop.plant.shape != (1, 1) or getattr(ctl, "feedback", None) != "y" or not hasattr(ctl, "k"):
        raise InvalidParameterError(
            f"scenario: expected a SISO loop with a transfer-function controller on y, got {scenario.name!r} "
            f"(shape {loop.plant.shape}, controller {getattr(ctl, 'name', type(ctl).__name__)!r})"
        )
    if loop.setpoint_dither is not None or loop.input_dither is not None:
        raise InvalidParameterError(f"scenario: {scenario.name!r} carries dither; the truth assumes y = ψ a only")
    g, k = loop.plant[0, 0], ctl.k[0, 0]
    gd = loop.disturbance.filters[0, 0]
    num = np.convolve(gd.num, np.convolve(k.den, g.den))
    den = np.convolve(gd.den, _add(np.convolve(k.den, g.den), np.convolve(k.num, g.num)))
    num, den = np.trim_zeros(num, "b"), np.trim_zeros(den, "b")
    return den / den[0], num / num[0], int(g.delay_samples)


def _add(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Sum of two polynomials in z⁻¹ (ascending powers)."""
    out = np.zeros(max(p.size, q.size))
    out[: p.size] += p
    out[: q.size] += q
    return out


def _ar_projection(ar: np.ndarray, ma: np.ndarray, p: int) -> np.ndarray:
    gamma = arma_acovf(ar, ma, nobs=max(_ACOVF_LAGS, p + 1))
    phi = solve_toeplitz(gamma[:p], gamma[1 : p + 1])
    return np.r_[1.0, -phi]


def scenario_truth(scenario, *, max_order: int = 20, threshold: float = 0.3) -> ScenarioTruth:
    """Exact ``ξ``, ``τ_s`` of ``scenario`` and the pseudo-true AR(1..max_order) values."""
    if isinstance(max_order, bool) or not isinstance(max_order, (int, np.integer)) or max_order < 1:
        raise InvalidParameterError(f"max_order: expected an integer >= 1, got {max_order!r}")
    ar, ma, b = closed_loop_polynomials(scenario)
    return truth_from_polynomials(scenario.name, ar, ma, b, max_order=max_order, threshold=threshold)


def truth_from_polynomials(name: str, ar: np.ndarray, ma: np.ndarray, b: int, *, max_order: int = 20,
                           threshold: float = 0.3) -> ScenarioTruth:
    """Exact ``ξ``, ``τ_s`` of ``ψ = ma/ar`` at horizon ``b``, and the pseudo-true AR(1..max_order) values."""
    if isinstance(max_order, bool) or not isinstance(max_order, (int, np.integer)) or max_order < 1:
        raise InvalidParameterError(f"max_order: expected an integer >= 1, got {max_order!r}")
    ind = closed_loop_indices(ar, ma, delay_samples=b, threshold=threshold)
    polys = np.array([np.pad(_ar_projection(ar, ma, p), (0, max_order - p)) for p in range(1, max_order + 1)])
    proj = closed_loop_indices(polys, delay_samples=b, threshold=threshold)
    orders = range(1, max_order + 1)
    return ScenarioTruth(
        scenario=name, xi=float(ind.xi), eta=float(ind.eta), settling_time=int(ind.settling_time),
        delay_samples=b, threshold=float(threshold), ar=ar, ma=ma,
        pseudo_true_xi={p: float(x) for p, x in zip(orders, proj.xi)},
        pseudo_true_settling_time={p: int(t) for p, t in zip(orders, proj.settling_time)},
    )
