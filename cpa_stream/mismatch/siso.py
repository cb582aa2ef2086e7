"""SISO mismatch: gain from ``K_Π``, dead-time iteration, model update, FOPDT time constant (docs/methods.md#siso-mismatch).

``Π = ψ_εr = eps/r`` comes from correlation analysis with the set-point (dither)
as the input (:func:`~cpa_stream.mismatch.sieve.sieve_bootstrap_fir`); every
estimate here carries an interval from the sieve-bootstrap replicates of ``Π``
pushed through the same (non-linear) map, not from a delta-method guess.
Delays follow docs/methods.md#harris-horizon-b: ``b`` samples including the ZOH sample.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Literal

import numpy as np
from scipy import signal

from cpa_stream.errors import InvalidParameterError
from cpa_stream.mismatch.closed_loop import fir_matrix_inverse, fir_matrix_product
from cpa_stream.mismatch.correlation import _channels
from cpa_stream.mismatch.sieve import SieveFIRResult, sieve_bootstrap_fir

__all__ = [
    "GainMismatchResult", "gain_from_pi", "estimate_gain_mismatch",
    "DeadTimeResult", "next_dead_time", "iterate_dead_time", "dead_time_from_data",
    "ModelUpdateResult", "update_model", "TimeConstantResult", "correct_time_constant", "fopdt_impulse",
]

Direction = Literal["over", "under", "none"]


def _interval(x: np.ndarray, level: float) -> tuple[float, float]:
    a = 1 - level
    lo, hi = np.quantile(x, [a / 2, 1 - a / 2], method="weibull")
    return float(lo), float(hi)


@dataclass(frozen=True)
class GainMismatchResult:
    """Plant gain from the gain of ``ε/r`` (Result 1) or ``ε/u_d``.

    Attributes
    ----------
    k_pi, k_pi_lo, k_pi_hi : float
        Gain of the identified ``ε``-transfer function and its percentile interval.
    model_gain : float
    plant_gain, plant_gain_lo, plant_gain_hi, plant_gain_se : float
    ratio, ratio_lo, ratio_hi : float
        ``K_G / K_Ĝ`` (the ``gain`` effect, docs/methods.md#effect-vocabulary).
    direction : {"over", "under", "none"}
        Model gain over-/under-estimated, or "none" when the interval of
        ``K_Π`` contains zero.
    dither : {"setpoint", "input"}
    level : float
    """

    k_pi: float
    k_pi_lo: float
    k_pi_hi: float
    model_gain: float
    plant_gain: float
    plant_gain_lo: float
    plant_gain_hi: float
    plant_gain_se: float
    ratio: float
    ratio_lo: float
    ratio_hi: float
    direction: str
    dither: str
    level: float


def _plant_gain(k, model_gain: float, dither: str):
    with np.errstate(divide="ignore", invalid="ignore"):
        if dither == "setpoint":
            return model_gain / (1.0 - k)  # K_Π = 1 − K_Ĝ/K_G
        return model_gain**2 / (model_gain - k)  # K_{ε/ud} = K_Ĝ − K_Ĝ²/K_G


def gain_from_pi(
    k_pi: float, k_pi_star, model_gain: float, *, dither: Literal["setpoint", "input"] = "setpoint", level: float = 0.95
) -> GainMismatchResult:
    """``K_G = K_Ĝ/(1 − K_Π)`` (set-point dither) or ``K_Ĝ²/(K_Ĝ − K_{ε/u_d})`` (input dither), with interval.

    Examples
    --------
    >>> import numpy as np
    >>> star = np.random.default_rng(0).normal(-0.3, 0.02, 1000)
    >>> res = gain_from_pi(-0.3, star, model_gain=1.3)
    >>> round(res.plant_gain, 3), res.direction
    (1.0, 'over')
    """
    if dither not in ("setpoint", "input"):
        raise InvalidParameterError(f"dither must be 'setpoint' or 'input', got {dither!r}")
    if model_gain == 0 or not np.isfinite(model_gain):
        raise InvalidParameterError(f"model_gain must be finite and non-zero, got {model_gain!r}")
    star = np.asarray(k_pi_star, dtype=float).ravel()
    kg_star = _plant_gain(star, model_gain, dither)
    kg = float(_plant_gain(k_pi, model_gain, dither))
    lo_k, hi_k = _interval(star, level)
    norm = (lambda k: k) if dither == "setpoint" else (lambda k: k / model_gain)  # sign of 1 − K_Ĝ/K_G
    lo_n, hi_n = sorted((norm(lo_k), norm(hi_k)))
    direction = "over" if hi_n < 0 else "under" if lo_n > 0 else "none"
    finite = kg_star[np.isfinite(kg_star)]
    lo_g, hi_g = _interval(finite, level)
    lo_r, hi_r = _interval(finite / model_gain, level)
    return GainMismatchResult(
        k_pi=float(k_pi), k_pi_lo=lo_k, k_pi_hi=hi_k, model_gain=float(model_gain),
        plant_gain=kg, plant_gain_lo=lo_g, plant_gain_hi=hi_g, plant_gain_se=float(finite.std(ddof=1)),
        ratio=kg / model_gain, ratio_lo=lo_r, ratio_hi=hi_r,
        direction=direction, dither=dither, level=level,
    )


def estimate_gain_mismatch(
    eps, excitation, model_gain: float, n_coef: int, *, dither: Literal["setpoint", "input"] = "setpoint",
    n_boot: int = 1000, level: float = 0.95, seed=None, **sieve_kw,
) -> tuple[GainMismatchResult, SieveFIRResult]:
    """Identify ``ε/r`` (or ``ε/u_d``) with its sieve bootstrap and turn its gain into the plant gain."""
    pi = sieve_bootstrap_fir(eps, excitation, n_coef, n_boot=n_boot, level=level, seed=seed, **sieve_kw)
    res = gain_from_pi(float(pi.gain[0, 0]), pi.g_star[:, 0, 0].sum(axis=-1), model_gain, dither=dither, level=level)
    return res, pi


# --- dead time (Theorem 2) -------------------------------------------------


@dataclass(frozen=True)
class DeadTimeResult:
    """Plant delay ``b`` (samples, ZOH included) from the dead-time iteration.

    Attributes
    ----------
    delay_samples : int
    delay_lo, delay_hi : int
        Interval: the replicate interval of ``Π``'s delay where the iteration
        stopped on "delay stopped following D̂"; ``[last followed D̂, D̂]``
        where it stopped on "Π insignificant".
    trials : tuple of (int, int)
        ``(D̂, delay of Π)`` per step (−1: Π insignificant).
    stopped : {"insignificant", "stopped_following", "max_delay"}
    """

    delay_samples: int
    delay_lo: int
    delay_hi: int
    trials: tuple
    stopped: str


def next_dead_time(trial_delay: int, pi_delay: int) -> tuple[bool, int]:
    """One decision of Theorem 2 (delay of Π = min(D̂, D)): ``(done, next trial or estimate)``.

    >>> next_dead_time(5, 5), next_dead_time(9, 7), next_dead_time(7, -1)
    ((False, 6), (True, 7), (True, 7))
    """
    if pi_delay < 0:
        return True, int(trial_delay)
    if pi_delay >= trial_delay:
        return False, int(trial_delay) + 1
    return True, int(pi_delay)


def iterate_dead_time(pi_for_delay: Callable[[int], SieveFIRResult], start_delay: int, *, max_delay: int) -> DeadTimeResult:
    """Raise ``D̂`` from ``start_delay`` while the first significant coefficient of ``Π`` follows it.

    ``pi_for_delay(D̂)`` re-runs or re-computes ``Π`` for model delay ``D̂``
    and returns its sieve result (``delay_samples``, ``delay_lo``, ``delay_hi``).
    """
    if int(start_delay) != start_delay or not 1 <= start_delay <= max_delay:
        raise InvalidParameterError(f"start_delay must be an integer in [1, max_delay={max_delay}], got {start_delay!r}")
    trials, followed, trial = [], None, int(start_delay)
    while trial <= max_delay:
        res = pi_for_delay(trial)
        d = int(np.ravel(res.delay_samples)[0])
        trials.append((trial, d))
        done, nxt = next_dead_time(trial, d)
        if not done:
            followed, trial = trial, nxt
            continue
        if d < 0:
            return DeadTimeResult(trial, followed if followed is not None else trial, trial, tuple(trials), "insignificant")
        lo, hi = int(np.ravel(res.delay_lo)[0]), int(np.ravel(res.delay_hi)[0])
        return DeadTimeResult(d, min(lo, d), max(hi, d), tuple(trials), "stopped_following")
    return DeadTimeResult(max_delay, followed or max_delay, max_delay, tuple(trials), "max_delay")


def dead_time_from_data(
    y, u, r, model_num, model_den, start_delay: int, n_coef: int, *, max_delay: int | None = None,
    n_boot: int = 500, seed=None, **sieve_kw,
) -> DeadTimeResult:
    """Dead-time iteration on measured closed-loop data and a model ``Ĝ = z^{-D̂} num/den``.

    For each trial ``D̂`` the prediction error is recomputed from the data,
    ``ε' = y − Ĝ(D̂) u``; since ``u = Ω r + …`` is measured, ``ε'/r = (G − Ĝ(D̂)) Ω``
    and ``Ω`` has no delay, so Theorem 2 holds for ``ε'`` as for the running
    controller's ``ε`` without re-running the plant.
    """
    yy, uu, rr = (_channels(x, name)[0] for x, name in ((y, "y"), (u, "u"), (r, "r")))
    num, den = np.atleast_1d(np.asarray(model_num, float)), np.atleast_1d(np.asarray(model_den, float))
    rng = np.random.default_rng(seed)

    def pi_for(trial: int) -> SieveFIRResult:
        eps = yy - signal.lfilter(np.r_[np.zeros(trial), num], den, uu)
        return sieve_bootstrap_fir(eps, rr, n_coef, n_boot=n_boot, seed=rng, **sieve_kw)

    return iterate_dead_time(pi_for, start_delay, max_delay=n_coef - 1 if max_delay is None else max_delay)


# --- model update (T3.14) and FOPDT time constant (§3.5.2) -----------------


@dataclass(frozen=True)
class ModelUpdateResult:
    """``Ĝ_new = Ĝ_old + Π/(Q(1 − Π))`` as an impulse response, with replicate bands.

    Attributes
    ----------
    g : ndarray, shape (n,)
    g_lo, g_hi : ndarray, shape (n,)
        Percentile band per coefficient.
    gain, gain_lo, gain_hi : float
    g_star : ndarray, shape (B, n)
    level : float
    """

    g: np.ndarray
    g_lo: np.ndarray
    g_hi: np.ndarray
    gain: float
    gain_lo: float
    gain_hi: float
    g_star: np.ndarray
    level: float


def _update(g_old: np.ndarray, pi: np.ndarray, q_num: np.ndarray, q_den: np.ndarray) -> np.ndarray:
    n = g_old.size
    one_minus = -pi.copy()
    one_minus[..., 0] += 1.0
    ratio = fir_matrix_product(pi[..., None, None, :], fir_matrix_inverse(one_minus[..., None, None, :], n), n)
    return g_old + signal.lfilter(q_den, q_num, ratio[..., 0, 0, :], axis=-1)  # 1/Q = den/num


def update_model(g_old, pi, q_num, q_den, *, pi_star=None, level: float = 0.95) -> ModelUpdateResult:
    """Model update T3.14 on impulse-response level.

    Parameters
    ----------
    g_old : array_like, shape (n,)
        Impulse response of the controller's model ``Ĝ_old``.
    pi : array_like, shape (m,)
        ``Π = ε/r`` (zero-padded or cut to ``n``).
    q_num, q_den : array_like
        IMC controller ``Q = q_num/q_den`` in ``z⁻¹`` (``q_num[0] ≠ 0``, stable inverse).
    pi_star : array_like, shape (B, m), optional
        Bootstrap replicates of ``Π`` for the bands (default: none, bands collapse).

    Examples
    --------
    >>> import numpy as np
    >>> # Ĝ = 0.5 z⁻¹, Q = 2 (its inverse), plant 0.6 z⁻¹: Π = θQ/(1+θQ) = 0.2z⁻¹/(1+0.2z⁻¹)
    >>> pi = 0.2 * (-0.2) ** np.arange(8) ; pi = np.r_[0, pi[:-1]]
    >>> (update_model(np.r_[0, 0.5, np.zeros(6)], pi, [2.0], [1.0]).g.round(6) + 0.0).tolist()[:3]
    [0.0, 0.6, 0.0]
    """
    g0 = np.asarray(g_old, dtype=float).ravel()
    n = g0.size
    q_num, q_den = np.atleast_1d(np.asarray(q_num, float)), np.atleast_1d(np.asarray(q_den, float))
    if q_num[0] == 0:
        raise InvalidParameterError("q_num: the lag-0 coefficient of Q must be non-zero to divide by Q, got 0")

    def fit_len(p):
        p = np.asarray(p, dtype=float)
        out = np.zeros(p.shape[:-1] + (n,))
        out[..., : min(n, p.shape[-1])] = p[..., :n]
        return out

    g = _update(g0, fit_len(pi), q_num, q_den)
    star = _update(g0, fit_len(pi_star), q_num, q_den) if pi_star is not None else g[None]
    a = 1 - level
    lo, hi = np.quantile(star, [a / 2, 1 - a / 2], axis=0, method="weibull")
    glo, ghi = _interval(star.sum(axis=-1), level)
    return ModelUpdateResult(g=g, g_lo=lo, g_hi=hi, gain=float(g.sum()), gain_lo=glo, gain_hi=ghi, g_star=star, level=level)


def fopdt_impulse(gain: float, tau_s, delay_samples: int, ts_s: float, n: int) -> np.ndarray:
    """ZOH impulse response of ``K e^{-θs}/(τs+1)`` with ``b = delay_samples`` (first non-zero lag); ``tau_s`` may be an array."""
    tau = np.asarray(tau_s, dtype=float)[..., None]
    a = np.exp(-ts_s / tau)
    k = np.arange(n) - delay_samples
    return np.where(k >= 0, gain * (1 - a) * a ** np.clip(k, 0, None), 0.0)


@dataclass(frozen=True)
class TimeConstantResult:
    """FOPDT time constant after a T3.14 update: estimate, interval and direction of the model's error.

    Attributes
    ----------
    tau_s, tau_lo_s, tau_hi_s : float
    model_tau_s : float
    ratio, ratio_lo, ratio_hi : float
        ``τ / τ̂`` (the ``time_constant`` effect, docs/methods.md#effect-vocabulary).
    direction : {"over", "under", "none"}
        Model time constant over-/under-estimated; "none" when the interval contains ``τ̂``.
    pattern : float
        Area of the step response of ``Π`` (positive: model too slow).
    """

    tau_s: float
    tau_lo_s: float
    tau_hi_s: float
    model_tau_s: float
    ratio: float
    ratio_lo: float
    ratio_hi: float
    direction: str
    pattern: float


def _fit_tau(g: np.ndarray, gain: float, delay: int, ts_s: float, grid: np.ndarray) -> np.ndarray:
    """Least-squares τ (gain and delay fixed) for each row of g, on a log grid with parabolic refinement."""
    n = g.shape[-1]
    basis = fopdt_impulse(gain, grid, delay, ts_s, n)  # (G, n)
    sse = ((g[:, None, :] - basis[None]) ** 2).sum(axis=-1)  # (B, G)
    i = np.clip(sse.argmin(axis=1), 1, grid.size - 2)
    rows = np.arange(g.shape[0])
    s0, s1, s2 = sse[rows, i - 1], sse[rows, i], sse[rows, i + 1]
    den = s0 - 2 * s1 + s2
    shift = np.where(den > 0, 0.5 * (s0 - s2) / np.where(den > 0, den, 1), 0.0)
    lg = np.log(grid)
    return np.exp(lg[i] + np.clip(shift, -1, 1) * (lg[1] - lg[0]))


def correct_time_constant(
    pi, model_gain: float, model_tau_s: float, delay_samples: int, ts_s: float, q_num, q_den, *,
    pi_star=None, level: float = 0.95, n_grid: int = 400,
) -> TimeConstantResult:
    """Time-constant correction of an FOPDT model whose gain and delay are already right (docs/methods.md#siso-mismatch).

    The remaining set-point-step pattern in ``eps`` is the step response of
    ``Π``: its area is positive when the model is too slow (``τ̂ > τ``). The
    estimate updates the model by T3.14 and fits ``τ`` to ``Ĝ_new`` with gain
    and delay fixed; each bootstrap replicate of ``Π`` gives one ``τ*``
    (percentile interval). This is the fixed point the "iterate until no
    pattern remains" loop converges to, reached in one step.
    """
    if model_tau_s <= 0 or ts_s <= 0:
        raise InvalidParameterError(f"model_tau_s and ts_s must be > 0, got {model_tau_s!r} and {ts_s!r}")
    p = np.asarray(pi, dtype=float).ravel()
    n = p.size
    g_old = fopdt_impulse(model_gain, model_tau_s, delay_samples, ts_s, n)
    upd = update_model(g_old, p, q_num, q_den, pi_star=pi_star, level=level)
    grid = model_tau_s * np.logspace(-1.3, 1.3, n_grid)
    tau = float(_fit_tau(upd.g[None], model_gain, delay_samples, ts_s, grid)[0])
    tau_star = _fit_tau(upd.g_star, model_gain, delay_samples, ts_s, grid)
    lo, hi = _interval(tau_star, level)
    direction = "over" if hi < model_tau_s else "under" if lo > model_tau_s else "none"
    return TimeConstantResult(
        tau_s=tau, tau_lo_s=lo, tau_hi_s=hi, model_tau_s=float(model_tau_s), ratio=tau / model_tau_s,
        ratio_lo=lo / model_tau_s, ratio_hi=hi / model_tau_s, direction=direction, pattern=float(np.cumsum(p).sum()),
    )
