"""Closed-loop impulse response and the indices computed from it.

Definitions: docs/methods.md#harris-index and docs/methods.md#settling-time.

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

from dataclasses import dataclass

import numpy as np

from cpa_stream.errors import InvalidParameterError
from cpa_stream.models.lagpoly import as_lag_batch, step_down

__all__ = [
    "impulse_response",
    "sum_psi_squared",
    "harris_index",
    "minimum_variance",
    "settling_time",
    "closed_loop_indices",
    "ClosedLoopIndices",
    "SETTLING_REJECT_SAMPLES",
    "SETTLING_REJECTED",
]

#: A settling time beyond this many samples is flagged, not reported (docs/methods.md#settling-time).
SETTLING_REJECT_SAMPLES = 300
#: the flag a window carries when its settling time is beyond the limit or cannot be proved
SETTLING_REJECTED = f"settling_time rejected: tau_s > {SETTLING_REJECT_SAMPLES} samples or not provable"


def _pair(ar, ma) -> tuple[np.ndarray, np.ndarray, bool]:
    a, single_a = as_lag_batch(ar, "ar")
    c, single_c = as_lag_batch(ma, "ma")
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
    psi = _psi(a, c, n_lags)
    return psi[0] if single else psi


def _psi(a: np.ndarray, c: np.ndarray, n_lags: int, start: np.ndarray | None = None) -> np.ndarray:
    """ψ of (B, p+1) / (B, q+1) polynomials: one multiply-add over the batch per lag.

    ``start`` continues a previous call (its columns are the first lags).
    """
    bsz, p, q = a.shape[0], a.shape[1] - 1, c.shape[1] - 1
    done = 0 if start is None else start.shape[1]
    buf = np.zeros((bsz, p + n_lags))  # p leading zeros hold ψ_{<0}
    if done:
        buf[:, p : p + done] = start
    neg_rev = -a[:, :0:-1]  # [-α_p, …, -α_1] lines up with ψ_{k-p} … ψ_{k-1}
    for k in range(done, n_lags):
        acc = c[:, k].copy() if k <= q else np.zeros(bsz)
        if p:
            acc += np.einsum("bi,bi->b", neg_rev, buf[:, k : k + p])
        buf[:, p + k] = acc
    return buf[:, p:]


def sum_psi_squared(ar, ma=None) -> np.ndarray:
    """Exact ``Σ_{i≥0} ψ_i²`` (the variance of ``y`` for unit innovation variance).

    Solved from the first ``p + 1`` autocovariance equations of the ARMA
    process, ``γ_k + Σ α_i γ_{|k-i|} = Σ_{j≥k} c_j ψ_{j-k}``, so no truncation of
    the infinite sum is involved. Unstable models give ``inf``.
    """
    a, c, single = _pair(ar, ma)
    out = _sum_psi_squared(a, c)
    return out[0] if single else out


def _sum_psi_squared(a: np.ndarray, c: np.ndarray) -> np.ndarray:
    bsz, p, q = a.shape[0], a.shape[1] - 1, c.shape[1] - 1
    if p == 0:
        return np.sum(c**2, axis=1)
    ks = step_down(a)
    stable = np.all(np.abs(ks) < 1.0, axis=1)
    out = np.full(bsz, np.inf)
    if q == 0:
        with np.errstate(divide="ignore", invalid="ignore"):
            out[stable] = 1.0 / np.prod(1.0 - ks[stable] ** 2, axis=1)
        return out
    a_s, c_s = a[stable], c[stable]
    psi = _psi(a_s, c_s, q + 1)
    rows = np.arange(p + 1)
    mat = np.zeros((a_s.shape[0], p + 1, p + 1))
    for i in range(p + 1):
        mat[:, rows, np.abs(rows - i)] += a_s[:, [i]]  # (k, |k-i|) distinct for fixed i
    rhs = np.zeros((a_s.shape[0], p + 1))
    for k in range(min(p, q) + 1):
        rhs[:, k] = np.sum(c_s[:, k:] * psi[:, : q + 1 - k], axis=1)
    if a_s.shape[0]:
        out[stable] = np.linalg.solve(mat, rhs[..., None])[:, 0, 0]
    return out


def _check_delay(delay_samples: int) -> int:
    if int(delay_samples) != delay_samples or delay_samples < 1:
        raise InvalidParameterError(
            f"delay_samples (Harris horizon b: samples of dead time + 1) must be an integer >= 1, got {delay_samples!r}"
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


def _settling(psi_head: np.ndarray, a, c, total, threshold: float, max_lag: int) -> np.ndarray:
    """τ_s from ψ, extending ψ in blocks only for rows whose tail is not yet bounded."""
    n_max = int(max_lag) + 1
    eps2 = threshold**2 * (1 + 1e-9) + 1e-15
    psi = psi_head
    while True:
        remainder = total - np.sum(psi**2, axis=1)
        proven = np.isfinite(total) & (remainder <= eps2)
        if proven.all() or psi.shape[1] >= n_max:
            break
        psi = _psi(a, c, min(n_max, 2 * psi.shape[1]), start=psi)
    n = psi.shape[1]
    above = psi**2 > threshold**2
    last = np.where(above.any(axis=1), n - np.argmax(above[:, ::-1], axis=1), 0)
    return np.where(proven & (last <= max_lag), last, -1).astype(int)


def settling_time(
    ar,
    ma=None,
    threshold: float = 0.3,
    max_lag: int = SETTLING_REJECT_SAMPLES,
) -> np.ndarray:
    """Closed-loop settling time ``τ_s = min{k : ψ_i² ≤ ε_s² ∀ i ≥ k}`` (T2.6), 0-based lags.

    The tail beyond the computed coefficients is bounded exactly: with ``n``
    coefficients computed, ``Σ_{i≥n} ψ_i² = Σψ² − Σ_{i<n} ψ_i²``; once that remainder is
    ≤ ε_s² no later coefficient can exceed the threshold, so the result is proven.
    Where it cannot be proven within ``max_lag + 1`` coefficients, or ``τ_s > max_lag``,
    the result is ``-1`` (flagged: settling times beyond 300 samples are rejected, docs/methods.md#settling-time).

    Returns
    -------
    ndarray of int, shape () or (B,)
    """
    if not threshold > 0:
        raise InvalidParameterError(f"threshold (ε_s) must be > 0, got {threshold!r}")
    a, c, single = _pair(ar, ma)
    total = _sum_psi_squared(a, c)
    tau = _settling(_psi(a, c, min(32, int(max_lag) + 1)), a, c, total, threshold, max_lag)
    return tau[0] if single else tau


@dataclass(frozen=True)
class ClosedLoopIndices:
    """Every index of a batch of closed-loop models, from one pass over ψ."""

    xi: np.ndarray  #: Harris index ξ (inf where unstable)
    eta: np.ndarray  #: 1/ξ (0 where unstable)
    settling_time: np.ndarray  #: τ_s in samples, -1 where flagged
    sum_psi_squared: np.ndarray  #: Σψ² (output variance per unit innovation variance)
    stable: np.ndarray  #: bool


def closed_loop_indices(
    ar,
    ma=None,
    *,
    delay_samples: int,
    threshold: float = 0.3,
    max_lag: int = SETTLING_REJECT_SAMPLES,
) -> ClosedLoopIndices:
    """ξ, η, τ_s and Σψ² together, sharing the stability test, Σψ² and ψ (the bootstrap hot path).

    Examples
    --------
    >>> r = closed_loop_indices([1.0, -0.5], delay_samples=1)
    >>> float(r.xi), int(r.settling_time)
    (1.3333333333333333, 2)
    """
    b = _check_delay(delay_samples)
    if not threshold > 0:
        raise InvalidParameterError(f"threshold (ε_s) must be > 0, got {threshold!r}")
    a, c, single = _pair(ar, ma)
    total = _sum_psi_squared(a, c)
    psi = _psi(a, c, max(b, min(32, int(max_lag) + 1)))
    with np.errstate(divide="ignore", invalid="ignore"):
        xi = total / np.sum(psi[:, :b] ** 2, axis=1)
    tau = _settling(psi, a, c, total, threshold, max_lag)
    out = ClosedLoopIndices(xi=xi, eta=1.0 / xi, settling_time=tau, sum_psi_squared=total, stable=np.isfinite(total))
    if single:
        out = ClosedLoopIndices(*(np.asarray(getattr(out, f))[0] for f in ("xi", "eta", "settling_time", "sum_psi_squared", "stable")))
    return out
