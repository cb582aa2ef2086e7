"""Closed-loop impulse response and the indices computed from it (SPEC §1).

Everything here works on *batches* of models: lag polynomials are arrays of
shape ``(B, p + 1)`` (AR, ``A(z⁻¹) = 1 + α₁z⁻¹ + … + α_p z⁻ᵖ``) and ``(B, q + 1)``
(MA, ``C(z⁻¹) = 1 + c₁z⁻¹ + …``), one model per row, so that the B replicates of
a bootstrap are handled in one call. A single model may be passed as 1-D
arrays; the outputs then drop the batch axis.

The closed-loop output is ``y = ψ(z⁻¹) a`` with ``ψ = C/A`` and ``ψ₀ = 1``.

Examples
--------
>>> import numpy as np
>>> ar = np.array([1.0, -0.5])               # y_t = 0.5 y_{t-1} + a_t
>>> float(sum_psi_squared(ar))               # 1 / (1 - 0.25)
1.3333333333333333
>>> round(float(harris_index(ar, delay_samples=1)), 6)
1.333333
"""
from __future__ import annotations

import numpy as np

from .errors import InvalidParameterError

__all__ = [
    "impulse_response",
    "sum_psi_squared",
    "harris_index",
    "minimum_variance",
    "settling_time",
    "is_stable",
    "SETTLING_REJECT_SAMPLES",
]

#: SPEC §1: a settling time beyond this many samples is flagged, not reported.
SETTLING_REJECT_SAMPLES = 300


def _as_batch(poly: np.ndarray | None, name: str) -> tuple[np.ndarray, bool]:
    """Return ``poly`` as ``(B, k)`` float array and whether the input was 1-D."""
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


def _pair(ar, ma) -> tuple[np.ndarray, np.ndarray, bool]:
    a, single_a = _as_batch(ar, "ar")
    c, single_c = _as_batch(ma, "ma")
    if a.shape[0] != c.shape[0]:
        if a.shape[0] == 1:
            a = np.broadcast_to(a, (c.shape[0], a.shape[1]))
        elif c.shape[0] == 1:
            c = np.broadcast_to(c, (a.shape[0], c.shape[1]))
        else:
            raise InvalidParameterError(f"ar and ma batches differ: {a.shape[0]} vs {c.shape[0]} models")
    return a, c, single_a and single_c


def impulse_response(ar, ma=None, n_lags: int = 50) -> np.ndarray:
    """Impulse response ``ψ₀..ψ_{n_lags-1}`` of ``C(z⁻¹)/A(z⁻¹)``.

    Parameters
    ----------
    ar, ma : array_like, shape (p+1,) or (B, p+1)
        Monic lag polynomials (``ma=None`` for a pure AR model).
    n_lags : int
        Number of coefficients returned.

    Returns
    -------
    ndarray, shape (n_lags,) or (B, n_lags)
    """
    if n_lags < 1:
        raise InvalidParameterError(f"n_lags must be >= 1, got {n_lags}")
    a, c, single = _pair(ar, ma)
    p, q = a.shape[1] - 1, c.shape[1] - 1
    psi = np.zeros((a.shape[0], n_lags))
    for k in range(n_lags):
        acc = c[:, k].copy() if k <= q else np.zeros(a.shape[0])
        for i in range(1, min(k, p) + 1):
            acc -= a[:, i] * psi[:, k - i]
        psi[:, k] = acc
    return psi[0] if single else psi


def is_stable(ar, margin: float = 0.0) -> np.ndarray:
    """True where every root of ``A(z)`` lies strictly inside ``|z| < 1 - margin``."""
    a, single = _as_batch(ar, "ar")
    if a.shape[1] == 1:
        out = np.ones(a.shape[0], dtype=bool)
    else:
        # companion matrices of z^p A(z⁻¹), eigenvalues batched
        p = a.shape[1] - 1
        comp = np.zeros((a.shape[0], p, p))
        comp[:, 0, :] = -a[:, 1:]
        if p > 1:
            comp[:, np.arange(1, p), np.arange(p - 1)] = 1.0
        radius = np.abs(np.linalg.eigvals(comp)).max(axis=1)
        out = radius < 1.0 - margin
    return out[0] if single else out


def sum_psi_squared(ar, ma=None) -> np.ndarray:
    """Exact ``Σ_{i≥0} ψ_i²`` (the variance of ``y`` for unit innovation variance).

    Solved from the first ``p + 1`` autocovariance equations of the ARMA
    process, ``γ_k + Σ α_i γ_{|k-i|} = Σ_{j≥k} c_j ψ_{j-k}``, so no truncation of
    the infinite sum is involved. Unstable models give ``inf``.
    """
    a, c, single = _pair(ar, ma)
    bsz, p, q = a.shape[0], a.shape[1] - 1, c.shape[1] - 1
    psi = impulse_response(a, c, q + 1)
    if p == 0:
        out = np.sum(c**2, axis=1)
    else:
        mat = np.zeros((bsz, p + 1, p + 1))
        for k in range(p + 1):
            for i in range(p + 1):
                mat[:, k, abs(k - i)] += a[:, i]
        rhs = np.zeros((bsz, p + 1))
        for k in range(min(p, q) + 1):
            rhs[:, k] = np.sum(c[:, k:] * psi[:, : q + 1 - k], axis=1)
        stable = is_stable(a)
        out = np.full(bsz, np.inf)
        if stable.any():
            gam = np.linalg.solve(mat[stable], rhs[stable][..., None])[..., 0]
            out[stable] = gam[:, 0]
    return out[0] if single else out


def _check_delay(delay_samples: int) -> int:
    if int(delay_samples) != delay_samples or delay_samples < 1:
        raise InvalidParameterError(
            f"delay_samples (Harris horizon b, SPEC §0) must be an integer >= 1, got {delay_samples!r}"
        )
    return int(delay_samples)


def harris_index(ar, ma=None, delay_samples: int = 1) -> np.ndarray:
    """Harris index ``ξ = Σψ² / Σ_{i<b} ψ²`` (≥ 1; 1 is minimum variance), T2.4–T2.5.

    ``η = 1/ξ`` is the normalised form most plant tools show.
    """
    b = _check_delay(delay_samples)
    total = sum_psi_squared(ar, ma)
    head = np.sum(impulse_response(ar, ma, b) ** 2, axis=-1)
    return total / head


def minimum_variance(ar, ma=None, sigma2=1.0, delay_samples: int = 1) -> np.ndarray:
    """Minimum achievable output variance ``σ_a² Σ_{i<b} ψ_i²`` (T2.3)."""
    b = _check_delay(delay_samples)
    return np.asarray(sigma2) * np.sum(impulse_response(ar, ma, b) ** 2, axis=-1)


def settling_time(
    ar,
    ma=None,
    threshold: float = 0.3,
    max_lag: int = SETTLING_REJECT_SAMPLES,
) -> np.ndarray:
    """Closed-loop settling time ``τ_s = min{k : ψ_i² ≤ ε_s² ∀ i ≥ k}`` (T2.6), 0-based lags.

    The tail beyond the computed horizon is bounded exactly: with ``n = max_lag + 1``
    coefficients computed, ``Σ_{i≥n} ψ_i² = Σψ² − Σ_{i<n} ψ_i²``; when that remainder is
    ≤ ε_s² no later coefficient can exceed the threshold, so the result is proven.
    Where it cannot be proven, or ``τ_s > max_lag``, the result is ``-1`` (flagged:
    SPEC §1 rejects settling times beyond 300 samples).

    Returns
    -------
    ndarray of int, shape () or (B,)
    """
    if not threshold > 0:
        raise InvalidParameterError(f"threshold (ε_s) must be > 0, got {threshold!r}")
    a, c, single = _pair(ar, ma)
    n = int(max_lag) + 1
    psi = impulse_response(a, c, n)
    total = sum_psi_squared(a, c)
    remainder = total - np.sum(psi**2, axis=1)
    above = psi**2 > threshold**2
    # index of the last exceedance + 1; 0 when none
    last = np.where(above.any(axis=1), n - np.argmax(above[:, ::-1], axis=1), 0)
    proven = np.isfinite(total) & (remainder <= threshold**2 * (1 + 1e-9) + 1e-15)
    tau = np.where(proven & (last <= max_lag), last, -1).astype(int)
    return tau[0] if single else tau
