"""Dither cross-correlations and the portmanteau localisation of mismatch (T3.42–T3.43; docs/methods.md#dither-cross-correlation-test).

Indices are **0-based** throughout: pair ``(i, j)`` is output ``i`` (``eps[i]``,
topic name ``y{i+1}``) and input ``j`` (``ud[j]``, ``u{j+1}``); thesis model
``G21`` is pair ``(1, 0)`` (:func:`pair_label` converts).

Decision rule. Per pair the Haugh (1976) portmanteau ``Q = N Σ_{k=0}^{L} r_k²``
is compared with ``χ²_{L+1}``; the p-values of all pairs are then corrected for
the family (Holm by default, or Bonferroni) at family-wise level ``1 − level``.
``χ²_{L+1}`` holds when *both* series are white under H0; a coloured ``eps``
(any real disturbance) makes the lags of ``r`` correlated (Bartlett:
``Cov(r_h, r_k) ≈ ρ_εε(h−k)/N``) and the raw statistic over-rejects. Hence
``prewhiten="both"`` (default) filters each ``eps_i`` and each dither by its
own AR model (Yule–Walker, order by AIC) before ``Q`` is formed; ``"eps"`` whitens only
``eps`` (dither known white, e.g. Gaussian or a long PRBS, which is white-ish
only: the reference is then approximate); ``"none"`` is the raw form of T3.42–T3.43,
valid only for white ``eps``. The reported ``r`` and band are always the raw
correlations (what the thesis plots).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy import signal, stats
from statsmodels.tsa.stattools import acovf, levinson_durbin

from cpa_stream.errors import InsufficientDataError, InvalidParameterError
from cpa_stream.mismatch.correlation import _channels, cross_covariance

__all__ = ["DitherXcorrResult", "dither_xcorr", "pair_label"]

Correction = Literal["holm", "bonferroni"]
Prewhiten = Literal["both", "eps", "none"]


def pair_label(i: int, j: int) -> str:
    """Thesis name of 0-based pair ``(i, j)``: ``pair_label(1, 0) == "G21"``."""
    return f"G{i + 1}{j + 1}"


@dataclass(frozen=True)
class DitherXcorrResult:
    """Cross-correlations ``r_{ε_i,u_dj}(k)`` and the family-wise decisions.

    Attributes
    ----------
    r : ndarray, shape (n_out, n_in, L+1)
        Raw sample cross-correlation, ``ε`` lagging the dither by ``k``.
    band : float
        Per-lag band half-width ``z_{1−α/2}/√N`` (display only).
    q : ndarray, shape (n_out, n_in)
        Portmanteau statistic (on the prewhitened series). Columns whose
        dither is constant (a held input, docs/methods.md#hold-experiments) are NaN here, in ``r`` and
        in the p-values, and are left out of the family.
    p_value : ndarray, shape (n_out, n_in)
        ``χ²_{L+1}`` upper tail of ``q``.
    p_adjusted : ndarray, shape (n_out, n_in)
        Holm / Bonferroni adjusted p-values.
    flagged : ndarray of bool, shape (n_out, n_in)
    rows, columns : tuple of int
        Flagged outputs / inputs.
    candidates : frozenset of (int, int)
        Flagged rows × flagged columns.
    level, correction, prewhiten, max_lag, nobs
    """

    r: np.ndarray
    band: float
    q: np.ndarray
    p_value: np.ndarray
    p_adjusted: np.ndarray
    flagged: np.ndarray
    rows: tuple[int, ...]
    columns: tuple[int, ...]
    candidates: frozenset
    level: float
    correction: str
    prewhiten: str
    max_lag: int
    nobs: int

    def labels(self) -> list[str]:
        """Thesis labels of the candidates, sorted (``["G21", …]``)."""
        return sorted(pair_label(i, j) for i, j in self.candidates)


def _adjust(p: np.ndarray, correction: Correction) -> np.ndarray:
    """Holm / Bonferroni adjusted p-values, equal to statsmodels ``multipletests`` (pinned by a test).

    Written out because ``multipletests`` runs ``gc.collect()`` on every call, most
    of a localisation's time (docs/performance-notes.md#multiple-test-correction-cost).
    """
    flat = p.ravel()
    m = flat.size
    if correction == "bonferroni":
        return np.minimum(flat * m, 1.0).reshape(p.shape)
    order = np.argsort(flat)
    adj = np.empty(m)
    adj[order] = np.minimum(np.maximum.accumulate((m - np.arange(m)) * flat[order]), 1.0)
    return adj.reshape(p.shape)


def _whiten(x: np.ndarray, max_order: int) -> np.ndarray:
    """Each row through its own AR whitening filter (Yule–Walker by Levinson–Durbin, order by AIC).

    The first ``max_order`` samples are dropped for all rows so that they stay aligned.
    """
    out = []
    for row in x:
        row = row - row.mean()
        _, _, _, sig, phi = levinson_durbin(acovf(row, nlag=max_order, fft=True), nlags=max_order, isacov=True)
        aic = row.size * np.log(np.r_[np.var(row), sig[1:]]) + 2 * np.arange(max_order + 1)
        p = int(np.argmin(aic))
        a = np.r_[1.0, -phi[1 : p + 1, p]] if p else np.ones(1)
        out.append(signal.lfilter(a, [1.0], row))
    return np.stack(out)[:, max_order:]


def _corr(x: np.ndarray, z: np.ndarray, max_lag: int) -> np.ndarray:
    x = x - x.mean(axis=1, keepdims=True)
    z = z - z.mean(axis=1, keepdims=True)
    c = cross_covariance(x, z, np.arange(max_lag + 1))
    return c / np.sqrt(np.mean(x**2, axis=1)[:, None, None] * np.mean(z**2, axis=1)[None, :, None])


def dither_xcorr(
    eps,
    ud,
    max_lag: int,
    *,
    level: float = 0.95,
    correction: Correction = "holm",
    prewhiten: Prewhiten = "both",
    max_order: int = 20,
) -> DitherXcorrResult:
    """Localise mismatch from the correlation of prediction errors with input dithers.

    Parameters
    ----------
    eps : array_like, shape (N,) or (n_out, N)
        Prediction errors ``y − ŷ``.
    ud : array_like, shape (N,) or (n_in, N)
        Input dithers.
    max_lag : int
        ``L``: lags ``0..L`` enter each statistic (thesis: 50).
    level : float
        ``1 −`` family-wise error rate over all ``n_out·n_in`` pairs.
    correction : {"holm", "bonferroni"}
    prewhiten : {"both", "eps", "none"}
        See the module docstring.
    max_order : int
        Largest AR order of the whitening filters.

    Returns
    -------
    DitherXcorrResult

    Examples
    --------
    >>> import numpy as np
    >>> from scipy import signal
    >>> rng = np.random.default_rng(0)
    >>> ud = rng.standard_normal((2, 2000))
    >>> eps = signal.lfilter([1], [1, -0.8], 0.5 * rng.standard_normal((2, 2000)))
    >>> eps[1] += signal.lfilter([0, 0, 0.3], [1, -0.5], ud[0])   # mismatch in G21
    >>> res = dither_xcorr(eps, ud, max_lag=30)
    >>> res.labels(), res.rows, res.columns
    (['G21'], (1,), (0,))
    """
    if correction not in ("holm", "bonferroni"):
        raise InvalidParameterError(f"correction must be 'holm' or 'bonferroni', got {correction!r}")
    if prewhiten not in ("both", "eps", "none"):
        raise InvalidParameterError(f"prewhiten must be 'both', 'eps' or 'none', got {prewhiten!r}")
    if not 0.5 < level < 1:
        raise InvalidParameterError(f"level must be in (0.5, 1), got {level!r}")
    d = _channels(ud, "ud")
    e = _channels(eps, "eps", d.shape[1])
    n = d.shape[1]
    if int(max_lag) != max_lag or not 0 <= max_lag < n // 10:
        raise InvalidParameterError(f"max_lag must be an integer in [0, N/10) = [0, {n // 10}), got {max_lag!r}")
    if n < 100 + max_order:
        raise InsufficientDataError(f"eps/ud: {n} samples, but at least {100 + max_order} are needed")
    active = np.ptp(d, axis=1) > 0  # a held input's dither is zero: its column is not tested (NaN)
    if not active.any() or np.any(np.ptp(e, axis=1) == 0):
        raise InsufficientDataError("ud/eps: every dither is constant or some eps is constant; nothing can be tested")
    r = np.full((e.shape[0], d.shape[0], max_lag + 1), np.nan)
    r[:, active] = _corr(e, d[active], max_lag)
    ew = _whiten(e, max_order) if prewhiten != "none" else e
    da = d[active]
    dw = _whiten(da, max_order) if prewhiten == "both" else (da[:, max_order:] if prewhiten == "eps" else da)
    nobs = ew.shape[1]
    q = np.full(r.shape[:2], np.nan)
    q[:, active] = nobs * (_corr(ew, dw, max_lag) ** 2).sum(axis=-1)
    p = stats.chi2.sf(q, max_lag + 1)
    p_adj = np.full_like(p, np.nan)
    p_adj[:, active] = _adjust(p[:, active], correction)
    flagged = np.where(np.isnan(p_adj), False, p_adj < 1 - level)
    rows = tuple(int(i) for i in np.flatnonzero(flagged.any(axis=1)))
    cols = tuple(int(j) for j in np.flatnonzero(flagged.any(axis=0)))
    return DitherXcorrResult(
        r=r, band=float(stats.norm.ppf(0.975) / np.sqrt(n)), q=q, p_value=p, p_adjusted=p_adj, flagged=flagged,
        rows=rows, columns=cols, candidates=frozenset((i, j) for i in rows for j in cols),
        level=level, correction=correction, prewhiten=prewhiten, max_lag=int(max_lag), nobs=nobs,
    )
