"""Lag polynomials: the one step-down / step-up recursion pair, and stability by Schur–Cohn.

A monic lag polynomial ``A(z⁻¹) = 1 + α₁z⁻¹ + … + α_p z⁻ᵖ`` is stored as the row
``[1, α₁, …, α_p]``; a batch of them as ``(B, p + 1)``. The step-down (Levinson)
recursion maps ``A`` to its reflection coefficients ``κ₁…κ_p``; ``A`` has every root
inside the unit circle iff every ``|κ_i| < 1``. The step-up recursion is its inverse,
so ``κ = tanh u`` with any real ``u`` parametrises exactly the stable polynomials
(used by the constrained ARMA and profile-likelihood fits).

Examples
--------
>>> import numpy as np
>>> a = np.array([1.0, -0.9, 0.2])
>>> k = step_down(a)
>>> np.allclose(step_up(k[None, :])[0], a), bool(is_stable(a))
(True, True)
"""
from __future__ import annotations

import numpy as np

from cpa_stream.errors import InvalidParameterError

__all__ = ["as_lag_batch", "step_down", "step_up", "is_stable"]


def as_lag_batch(poly, name: str) -> tuple[np.ndarray, bool]:
    """``poly`` as a ``(B, k)`` float array of monic lag polynomials, and whether it was 1-D."""
    if poly is None:
        return np.ones((1, 1)), True
    arr = np.asarray(poly, dtype=float)
    single = arr.ndim == 1
    arr = np.atleast_2d(arr)
    if arr.ndim != 2 or arr.shape[1] < 1:
        raise InvalidParameterError(f"{name}: expected a lag polynomial of shape (p+1,) or (B, p+1), got {np.shape(poly)}")
    if not np.allclose(arr[:, 0], 1.0):
        raise InvalidParameterError(f"{name}: the lag-0 coefficient must be 1 (monic polynomial), got {arr[:, 0][:3]}")
    return arr, single


def step_down(poly) -> np.ndarray:
    """Reflection (partial autocorrelation) coefficients ``κ`` of monic lag polynomials (step-down).

    ``(p + 1,)`` gives ``(p,)``; ``(B, p + 1)`` gives ``(B, p)``. Rows that turn out
    unstable carry NaN or inf after the first coefficient with ``|κ| = 1``.
    """
    a, single = as_lag_batch(poly, "poly")
    bsz, p = a.shape[0], a.shape[1] - 1
    ks = np.zeros((bsz, p))
    cur = a[:, 1:].copy()
    with np.errstate(divide="ignore", invalid="ignore"):
        for m in range(p, 0, -1):
            k = cur[:, m - 1].copy()
            ks[:, m - 1] = k
            if m > 1:
                cur = (cur[:, : m - 1] - k[:, None] * cur[:, m - 2 :: -1]) / (1.0 - k**2)[:, None]
    return ks[0] if single else ks


def step_up(kappa: np.ndarray) -> np.ndarray:
    """Monic lag polynomials ``(B, m + 1)`` from reflection coefficients ``(B, m)`` (step-up)."""
    kappa = np.atleast_2d(np.asarray(kappa, dtype=float))
    poly = np.ones((kappa.shape[0], 1))
    for k in range(kappa.shape[1]):
        ext = np.concatenate([poly, np.zeros((poly.shape[0], 1))], axis=1)
        poly = ext + kappa[:, k, None] * ext[:, ::-1]
    return poly


def is_stable(ar, margin: float = 0.0) -> np.ndarray:
    """True where every root of ``A(z)`` lies strictly inside ``|z| < 1 - margin``."""
    a, single = as_lag_batch(ar, "ar")
    if margin:
        # roots of A(z) inside 1 - margin  <=>  roots of A(z (1 - margin)) inside the unit circle
        a = a * (1.0 - margin) ** -np.arange(a.shape[1])
    ks = step_down(a)
    out = np.all(np.abs(np.atleast_2d(ks)) < 1.0, axis=1) if a.shape[1] > 1 else np.ones(a.shape[0], bool)
    return out[0] if single else out
