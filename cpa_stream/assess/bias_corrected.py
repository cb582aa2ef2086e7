"""Kilian's bias-corrected bootstrap-after-bootstrap for the AR route (Kilian 1998, REStat 80(2)).

Least-squares AR coefficients are biased towards zero persistence in short
windows, and ξ̂ with them (biased low, most on slow loops). Kilian's two-stage
bootstrap removes that bias from both the model the replicates are drawn from
and the replicates themselves:

1. fit AR(p̂) to the window (order by AIC or fixed, as ``config`` says);
   bootstrap ``first_reps`` replicates at that order and estimate the bias of the
   coefficients, ``bias = mean(â*) − â``;
2. bias-correct, ``ã = â − δ·bias``, with Kilian's *stationarity correction*:
   ``δ = 1, 0.99, …`` down to the first value that leaves ``ã`` stable
   (``δ = 0`` if none: ``ã = â``);
3. draw ``reps`` replicates from ``ã`` (the window's residuals), refit at order
   ``p̂``, and bias-correct every replicate the same way, ``ã*_j = â*_j − δ_j·bias``
   (stationarity-corrected row by row);
4. the indices of ``ã*`` are the replicates, ``ξ(ã)`` the point estimate; any
   interval of :mod:`cpa_stream.assess.intervals` applies (Kilian used the percentile).

The order is held at ``p̂`` in both stages, as in Kilian (1998): the bias
estimate is per coefficient of one model. Cost: two fixed-order bootstraps.

Examples
--------
>>> import numpy as np
>>> from scipy.signal import lfilter
>>> y = lfilter([1], [1, -0.95], np.random.default_rng(4).standard_normal(200))
>>> res = kilian_bootstrap(y, delay_samples=2, config=AssessmentConfig(reps=99, order=1), seed=1)
>>> res.model, res.replicates["xi"].shape, bool(res.ar[1] < -0.0)
('ar(1)', (99,), True)
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from cpa_stream.assess.bootstrap import (
    AssessmentConfig,
    BootstrapResult,
    _burn_in,
    _Fit,
    _flags,
    _point_fit,
    _replicate_fits,
    _statistics,
    residual_bootstrap,
)
from cpa_stream.errors import InvalidParameterError, UnstableModelError
from cpa_stream.models.lagpoly import is_stable

__all__ = ["kilian_bootstrap", "stationarity_corrected", "bootstrap_replicates"]

_DELTAS = np.round(np.arange(1.0, -0.005, -0.01), 2)


def stationarity_corrected(ar: np.ndarray, bias: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``ar − δ·bias`` per row with the largest ``δ ∈ {1, 0.99, …, 0}`` that is stable (Kilian 1998, step 2).

    Returns the corrected ``(B, p+1)`` polynomials and the ``δ`` of every row (NaN: not
    even ``δ = 0`` is stable, i.e. the row was unstable to begin with).

    >>> a, d = stationarity_corrected(np.array([[1.0, -0.9]]), np.array([0.0, 0.2]))
    >>> a.round(3).tolist(), d.tolist()
    ([[1.0, -0.998]], [0.49])
    """
    ar = np.atleast_2d(np.asarray(ar, float))
    out = ar.copy()
    delta = np.full(ar.shape[0], np.nan)
    todo = np.arange(ar.shape[0])
    for d in _DELTAS:
        if not todo.size:
            break
        cand = ar[todo] - d * bias
        cand[:, 0] = 1.0
        ok = np.asarray(is_stable(cand, margin=1e-6), bool)
        out[todo[ok]] = cand[ok]
        delta[todo[ok]] = d
        todo = todo[~ok]
    return out, delta


def kilian_bootstrap(y, *, delay_samples: int, config: AssessmentConfig | None = None, seed=None,
                     first_reps: int | None = None) -> BootstrapResult:
    """Bias-corrected bootstrap-after-bootstrap of ξ, η and τ_s of one window (module docstring).

    Parameters
    ----------
    y : array_like, shape (N,)
    delay_samples : int
        Harris horizon ``b``.
    config : AssessmentConfig
        AR route only (``model="ar"``); ``reps`` is the second stage's ``B``.
    seed : None, int, SeedSequence or Generator
    first_reps : int, optional
        Replicates of the bias-estimation stage (default ``config.reps``).

    Raises
    ------
    UnstableModelError
        When the window's own fit is unstable.
    """
    config = AssessmentConfig(bias_correction="kilian") if config is None else config
    if config.model != "ar":
        raise InvalidParameterError(f"config.model: the Kilian bootstrap is defined for the AR route, got {config.model!r}")
    arr = np.asarray(y, dtype=float)
    if arr.ndim != 1:
        raise InvalidParameterError(f"y: expected one window of shape (N,), got shape {arr.shape}")
    if config.difference:
        arr = np.diff(arr, n=config.difference)
    rng = np.random.default_rng(seed)
    fixed_cfg = replace(config, methods=("percentile",))
    point, _ = _point_fit(arr, fixed_cfg)
    p = int(point.order[0])
    point = _Fit(point.ar[:, : p + 1], point.ma, point.sigma2, point.resid, point.order)  # AIC fits come padded
    if not bool(is_stable(point.ar[0])):
        raise UnstableModelError(f"y: the window's fitted ar({p}) model has a root on or outside the unit circle")
    n = arr.size
    stage1_cfg = fixed_cfg if first_reps is None else replace(fixed_cfg, reps=int(first_reps))
    first = _replicate_fits(point, stage1_cfg, p, rng, n, _burn_in(point.ar[0], point.ma[0], config))
    finite = np.isfinite(first.ar).all(axis=1)
    bias = first.ar[finite].mean(axis=0) - point.ar[0]
    bias[0] = 0.0
    corrected, delta = stationarity_corrected(point.ar, bias)
    centre = _Fit(corrected, point.ma, point.sigma2, point.resid, point.order)
    burn = _burn_in(corrected[0], point.ma[0], config)
    second = _replicate_fits(centre, fixed_cfg, p, rng, n, burn)
    reps_ar, _ = stationarity_corrected(second.ar, bias)
    reps_fit = _Fit(reps_ar, np.ones((reps_ar.shape[0], 1)), second.sigma2, second.resid, second.order)
    replicates = _statistics(reps_fit, delay_samples, config.threshold)
    est = {k: float(v[0]) for k, v in _statistics(centre, delay_samples, config.threshold).items()}
    n_invalid = {k: int(np.count_nonzero(~np.isfinite(v))) for k, v in replicates.items()}
    flags = _flags(est, n_invalid, config.reps) + (f"Kilian bias correction with delta = {float(delta[0]):.2f}",)
    return BootstrapResult(
        estimate=est, replicates=replicates, se_inner=None, order=p, model=f"ar({p})",
        replicate_orders=np.full(reps_ar.shape[0], p), ar=corrected[0].copy(), ma=point.ma[0].copy(),
        sigma2=float(point.sigma2[0]), n=n, burn_in=burn, n_invalid=n_invalid, flags=flags,
    )


def bootstrap_replicates(y, *, delay_samples: int, config: AssessmentConfig, seed=None) -> BootstrapResult:
    """The replicates ``config`` asks for: Kilian's (``bias_correction="kilian"``) or the plain residual bootstrap."""
    if config.bias_correction == "kilian":
        return kilian_bootstrap(y, delay_samples=delay_samples, config=config, seed=seed)
    return residual_bootstrap(y, delay_samples=delay_samples, config=config, seed=seed)
