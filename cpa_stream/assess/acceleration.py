"""BCa acceleration for the Harris index of an AR(p) window, from its lag-product influence values.

Efron's acceleration for a smooth function ``θ = f(μ)`` of means is one sixth of
the skewness of the linearised influence values (Efron 1987, §4; DiCiccio &
Efron 1996, Eq 4.5),

    a = Σ u_t³ / (6 (Σ u_t²)^{3/2}),     u_t = Σ_k ∂f/∂γ_k (x_t x_{t−k} − γ̂_k).

An AR(p) fit's ``ξ̂`` is (to ``O(1/N)``, Yule–Walker against least squares) such a
function of the lag-product means ``γ̂_0..γ̂_p`` of the demeaned window ``x``. The
gradient is taken by central differences through
:func:`scipy.linalg.solve_toeplitz` and :func:`cpa_stream.assess.indices.closed_loop_indices`,
``2(p + 1)`` small models in one batch. The cross moments ``E[u_s u_t u_r]``
that serial dependence adds to the third cumulant are ignored: an approximation,
judged on the validation panel (``docs/validation.md``).

Examples
--------
>>> import numpy as np
>>> from scipy.signal import lfilter
>>> y = lfilter([1.0], [1.0, -0.8], np.random.default_rng(0).standard_normal(2000))
>>> a = lag_product_acceleration(y, order=1, delay_samples=2)
>>> bool(0.0 < a < 0.1)
True
"""
from __future__ import annotations

import numpy as np
from scipy.linalg import solve_toeplitz

from cpa_stream.errors import InvalidParameterError
from cpa_stream.assess.indices import closed_loop_indices

__all__ = ["lag_product_acceleration"]


def _xi_of_gamma(gammas: np.ndarray, p: int, delay_samples: int) -> np.ndarray:
    polys = np.empty((gammas.shape[0], p + 1))
    polys[:, 0] = 1.0
    for i, g in enumerate(gammas):
        polys[i, 1:] = -solve_toeplitz(g[:p], g[1 : p + 1])
    return np.asarray(closed_loop_indices(polys, delay_samples=delay_samples).xi, dtype=float)


def lag_product_acceleration(y, *, order: int, delay_samples: int, rel_step: float = 1e-5) -> float:
    """BCa acceleration of ``ξ̂`` for an AR(``order``) fit of the window ``y`` (module docstring).

    Returns NaN when ``ξ`` is not finite at the perturbed autocovariances
    (a window at the edge of stationarity); :func:`cpa_stream.assess.intervals.bca_interval`
    then falls back to ``a = 0``.
    """
    x = np.asarray(y, dtype=float).ravel()
    p = int(order)
    if p < 1 or x.size <= 2 * p + 2:
        raise InvalidParameterError(f"order: expected 1 <= order < N/2, got order={order!r} for N={x.size}")
    x = x - x.mean()
    n = x.size
    prods = np.stack([x[p:] * x[p - k : n - k] for k in range(p + 1)])  # (p+1, N−p): x_t x_{t−k}
    gamma = prods.mean(axis=1)
    h = rel_step * gamma[0]
    pert = np.repeat(gamma[None, :], 2 * (p + 1), axis=0)
    for k in range(p + 1):
        pert[2 * k, k] += h
        pert[2 * k + 1, k] -= h
    xi = _xi_of_gamma(pert, p, delay_samples)
    if not np.isfinite(xi).all():
        return float("nan")
    grad = (xi[0::2] - xi[1::2]) / (2.0 * h)
    u = grad @ (prods - gamma[:, None])
    s2 = float(np.sum(u**2))
    if s2 <= 0.0:
        return 0.0
    return float(np.sum(u**3) / (6.0 * s2**1.5))
