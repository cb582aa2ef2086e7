"""The Harris horizon from data: dead time by prewhitened OP→PV cross-correlation, and ξ's sensitivity to it.

:func:`estimate_dead_time` fits an AR model to the OP (AIC order,
:func:`cpa_stream.models.ar_select.select_ar_order`), filters OP and PV with the same
``A(z⁻¹)`` (prewhitening, Box & Jenkins §11.2), and takes the Harris horizon
``b`` as the first lag ``k ≥ 1`` whose cross-correlation ``ρ(α_t, β_{t+k})``
exceeds ``z_{1−α/(2L)}/√N`` (Bonferroni over the ``L`` lags searched, so that
a noise lag before the true delay is rarely taken). The interval is the percentile interval of ``b`` over a
moving-block bootstrap of the lag products. In closed loop without OP moves
(set-point changes, dither) the feedback correlates OP with past noise and the
estimate is not identifiable: the plant cannot answer at lag 0 (``b ≥ 1``), so
a lag-0 correlation larger than every forward lag means the OP moves are the
controller's reaction to noise, and the result says so instead of giving a ``b``.

:func:`harris_sensitivity` reports ξ = Σψ²/Σ_{i<b}ψ² (thesis T2.4–T2.5, via
:func:`cpa_stream.assess.indices.harris_index`) at ``b − 1, b, b + 1`` and flags a large spread.

Examples
--------
>>> import numpy as np
>>> rng = np.random.default_rng(0)
>>> op = rng.standard_normal(2000)
>>> pv = np.r_[np.zeros(6), 0.8 * op[:-6]] + 0.3 * rng.standard_normal(2000)
>>> est = estimate_dead_time(op, pv, seed=1)
>>> est.delay_samples, est.interval
(6, (6, 6))
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import signal, stats

from cpa_stream.assess.indices import harris_index
from cpa_stream.errors import CpaError, InvalidParameterError
from cpa_stream.models.ar import fit_ar
from cpa_stream.models.ar_select import select_ar_order

__all__ = ["DeadTimeResult", "HarrisSensitivity", "estimate_dead_time", "harris_sensitivity"]


@dataclass(frozen=True)
class DeadTimeResult:
    """Dead time estimated from OP and PV.

    Attributes
    ----------
    estimable : bool
        A significant OP→PV cross-correlation was found.
    delay_samples : int or None
        Harris horizon ``b``: whole samples of dead time + 1 (the ZOH).
    dead_time_s : float
        ``(b − 1)·ts_s``, the whole-sample dead time (NaN when not estimable).
    interval : (int, int) or None
        Bootstrap percentile interval of ``b`` at ``level``.
    peak_lag : int or None
        Lag of the largest ``|ρ|``.
    significant_lags : tuple of int
        Lags ``1..max_lag`` beyond the bound.
    bound : float
        ``z_{1−α/(2L)}/√N``.
    ar_order : int
        Prewhitening AR order.
    reason : str
    """

    estimable: bool
    delay_samples: int | None
    dead_time_s: float
    interval: tuple[int, int] | None
    peak_lag: int | None
    significant_lags: tuple[int, ...]
    bound: float
    ar_order: int
    reason: str = ""

    def to_dict(self) -> dict:
        d = dict(self.__dict__)
        d["dead_time_s"] = None if not math.isfinite(self.dead_time_s) else self.dead_time_s
        d["interval"] = None if self.interval is None else list(self.interval)
        d["significant_lags"] = list(self.significant_lags)
        return d


def _lag_products(a: np.ndarray, b: np.ndarray, max_lag: int) -> np.ndarray:
    """``P[t, k-1] = a_t b_{t+k}`` for ``k = 1..max_lag`` over the ``t`` where all lags exist."""
    n = a.size - max_lag
    idx = np.arange(n)[:, None] + np.arange(1, max_lag + 1)
    return a[:n, None] * b[idx]


def _first_significant(rho: np.ndarray, bound: float) -> np.ndarray:
    sig = np.abs(rho) > bound
    first = np.argmax(sig, axis=-1) + 1
    return np.where(sig.any(axis=-1), first, 0)


def estimate_dead_time(op, pv, *, ts_s: float = 1.0, max_lag: int = 50, max_order: int = 10, level: float = 0.95,
                       alpha: float = 0.01, n_boot: int = 200, block: int | None = None, seed=None) -> DeadTimeResult:
    """Harris horizon ``b`` from OP→PV data (see the module docstring).

    Parameters
    ----------
    op, pv : array_like, shape (N,)
    ts_s : float
        Sample time, for ``dead_time_s``.
    max_lag : int
        Largest lag searched.
    max_order : int
        Largest AR order for the prewhitening filter (AIC picks).
    level : float
        Coverage of the bootstrap interval.
    alpha : float
        Familywise significance over the ``max_lag`` lags (two-sided).
    n_boot, block : int
        Moving-block bootstrap replicates and block length (default ``2·max_lag``).
    seed : optional
        For :func:`numpy.random.default_rng`.
    """
    u, y = np.asarray(op, dtype=float), np.asarray(pv, dtype=float)
    if u.ndim != 1 or u.shape != y.shape or not (np.all(np.isfinite(u)) and np.all(np.isfinite(y))):
        raise InvalidParameterError(f"op, pv: expected two finite 1-D arrays of one length, got shapes {u.shape}, {y.shape}")
    if u.size < 4 * max_lag:
        raise InvalidParameterError(f"op: {u.size} samples, at least 4·max_lag = {4 * max_lag} needed")
    for name, x in (("OP", u), ("PV", y)):
        if np.ptp(x) == 0:       # nothing moves: no correlation to read a lag from (and no spread to scale by)
            return DeadTimeResult(False, None, float("nan"), None, None, (), float("nan"), 0,
                                  f"{name} is constant at {float(x[0]):.4g}: no OP->PV correlation to read a dead time from")
    try:
        fit = select_ar_order(u, max_order=max_order, residuals=False)
    except CpaError as exc:      # constant or exactly recursive OP (a pure sinusoid): no prewhitening filter
        return DeadTimeResult(False, None, float("nan"), None, None, (), float("nan"), 0,
                              f"OP cannot be prewhitened: {exc}")
    order = int(fit.order[0])
    a_poly = fit.ar[0, : order + 1]
    alpha_t = signal.lfilter(a_poly, [1.0], u - u.mean())[order:]
    beta_t = signal.lfilter(a_poly, [1.0], y - y.mean())[order:]
    alpha_t, beta_t = alpha_t / alpha_t.std(), beta_t / beta_t.std()
    prod = _lag_products(alpha_t, beta_t, max_lag)
    n = prod.shape[0]
    rho = prod.mean(axis=0)
    bound = float(stats.norm.ppf(1 - alpha / (2 * max_lag)) / math.sqrt(n))
    sig = tuple(int(k) for k in np.flatnonzero(np.abs(rho) > bound) + 1)
    peak = int(np.argmax(np.abs(rho)) + 1)
    rho0 = float(np.mean(alpha_t * beta_t))
    if abs(rho0) > np.max(np.abs(rho)):
        return DeadTimeResult(False, None, float("nan"), None, None, sig, bound, order,
                              f"OP moves are feedback to noise (|ρ(0)| = {abs(rho0):.2f} exceeds every forward lag): "
                              "not identifiable without set-point moves or dither")
    if not sig:
        return DeadTimeResult(False, None, float("nan"), None, None, (), bound, order,
                              f"OP moves too small: no significant OP→PV cross-correlation at lags 1..{max_lag}")
    b = sig[0]
    rng = np.random.default_rng(seed)
    blk = 2 * max_lag if block is None else int(block)
    n_blocks = -(-n // blk)
    starts = rng.integers(0, n - blk + 1, (n_boot, n_blocks))
    weights = np.zeros((n_boot, n))
    for j in range(n_blocks):
        idx = starts[:, j : j + 1] + np.arange(blk)
        np.add.at(weights, (np.repeat(np.arange(n_boot), blk), idx.ravel()), 1.0)
    rho_b = weights @ prod / weights.sum(axis=1, keepdims=True)
    firsts = _first_significant(rho_b, bound)
    firsts = firsts[firsts > 0]
    lo, hi = (np.quantile(firsts, [(1 - level) / 2, (1 + level) / 2]) if firsts.size else (b, b))
    interval = (int(np.floor(lo)), int(np.ceil(hi)))
    return DeadTimeResult(True, int(b), (b - 1) * float(ts_s), interval, peak, sig, bound, order,
                          f"first significant lag {b} (peak at {peak})")


@dataclass(frozen=True)
class HarrisSensitivity:
    """ξ around the assumed horizon.

    Attributes
    ----------
    delays : tuple of int
        ``(b − 1, b, b + 1)`` (``b − 1`` dropped when ``b = 1``).
    xi : tuple of float
        Harris index at each.
    ratio : float
        ``max(ξ)/min(ξ)`` over the three.
    warn : bool
        ``ratio > warn_ratio``: the answer depends on a dead time that should be checked.
    message : str
    ar_order : int
    """

    delays: tuple[int, ...]
    xi: tuple[float, ...]
    ratio: float
    warn: bool
    message: str
    ar_order: int

    def to_dict(self) -> dict:
        return {"delays": list(self.delays), "xi": [float(x) for x in self.xi], "ratio": float(self.ratio),
                "warn": self.warn, "message": self.message, "ar_order": self.ar_order}


def harris_sensitivity(y, delay_samples: int, *, max_order: int = 20, order: int | None = None,
                       warn_ratio: float = 1.5) -> HarrisSensitivity:
    """ξ at ``b − 1, b, b + 1`` from one AR fit of ``y`` (AIC order unless ``order`` is given).

    >>> import numpy as np
    >>> from scipy.signal import lfilter
    >>> y = lfilter([1], [1, -0.9], np.random.default_rng(0).standard_normal(3000))
    >>> s = harris_sensitivity(y, 2)
    >>> s.delays, s.warn
    ((1, 2, 3), True)
    """
    b = int(delay_samples)
    if b != delay_samples or b < 1:
        raise InvalidParameterError(f"delay_samples: expected an integer >= 1, got {delay_samples!r}")
    if order is None:
        fit = select_ar_order(y, max_order=max_order, residuals=False)
    else:
        fit = fit_ar(y, order=order, residuals=False)
    delays = tuple(d for d in (b - 1, b, b + 1) if d >= 1)
    xi = tuple(float(harris_index(fit.ar[0], delay_samples=d)) for d in delays)
    ratio = max(xi) / min(xi)
    warn = ratio > warn_ratio
    msg = (f"ξ = {' / '.join(f'{x:.3g}' for x in xi)} at b = {', '.join(map(str, delays))}: "
           + ("strongly dependent on the dead time; check it" if warn else "insensitive to ±1 sample of dead time"))
    return HarrisSensitivity(delays, xi, float(ratio), bool(warn), msg, int(fit.order[0]))
