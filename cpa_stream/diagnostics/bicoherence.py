"""Higher-order statistics for valve diagnosis (Choudhury, Shah & Thornhill 2004, 2006).

* :func:`bicoherence` — squared bicoherence over the principal domain, segment
  averaged (Kim & Powers normalisation, bounded by 1).
* :func:`nonlinearity_test` — non-Gaussianity and nonlinearity indices:
  under a Gaussian (hence linear) signal ``2K bic²(f₁, f₂)`` is χ²(2) per
  bifrequency (``K`` non-overlapping segments), so over the ``L`` bifrequencies of
  the principal domain ``NGI = mean(bic²) − χ²_α(2L)/(2KL)`` (> 0: non-Gaussian),
  and ``NLI = max(bic²) − c_max`` with ``c_max = −ln(1 − (1 − α)^{1/L})/K`` the
  level the largest of ``L`` null values exceeds with probability ``α`` (> 0: a
  bifrequency couples beyond chance: nonlinear). This is the NGI/NLI pair of
  Choudhury, Shah & Thornhill with both thresholds taken from the χ² null
  distribution (the paper's NLI compares the maximum with a robust mean + 2σ of
  the bicoherence, which any maximum of many values exceeds). Choudhury, Shah & Thornhill, "Diagnosis of poor control-loop performance using
  higher-order statistics", Automatica 40 (2004) 1719–1728.
* :func:`fit_ellipse` and :func:`apparent_stiction` — the PV–OP plot of the
  band-limited signals fitted with an ellipse; the apparent stiction is the
  ellipse's chord through its centre along the OP axis, ``2mn/√(m² sin²α + n² cos²α)``
  (Choudhury, Shah, Thornhill & Shook, "Automatic detection and quantification of
  stiction in control valves", Control Eng. Practice 14 (2006) 1395–1412).

Examples
--------
>>> import numpy as np
>>> rng = np.random.default_rng(0)
>>> nonlinearity_test(rng.standard_normal(4096)).nonlinear
False
>>> t = np.arange(4096) * 2 * np.pi / 32
>>> x = np.cos(t) + np.cos(2 * t) + np.cos(3 * t) + 0.1 * rng.standard_normal(4096)   # phase-coupled harmonics
>>> nonlinearity_test(x).nonlinear
True
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal, stats

from cpa_stream.errors import InsufficientDataError, InvalidParameterError

__all__ = ["Bicoherence", "NonlinearityResult", "bicoherence", "nonlinearity_test", "fit_ellipse",
           "apparent_stiction"]


@dataclass(frozen=True)
class Bicoherence:
    """Squared bicoherence on the principal domain ``0 < f₂ ≤ f₁, f₁ + f₂ < 1/2``.

    Attributes
    ----------
    f1, f2 : ndarray
        Bifrequencies (cycles/sample), one per value.
    bic2 : ndarray
        Squared bicoherence at ``(f1, f2)``.
    segments : int
        ``K``, the number of averaged segments.
    """

    f1: np.ndarray
    f2: np.ndarray
    bic2: np.ndarray
    segments: int


def bicoherence(x, *, nfft: int = 128, overlap: float = 0.5) -> Bicoherence:
    """Segment-averaged squared bicoherence of a 1-D signal (mean and linear trend removed).

    ``bic² = |E[X(f₁)X(f₂)X*(f₁+f₂)]|² / (E|X(f₁)X(f₂)|² · E|X(f₁+f₂)|²)``, Hann window.
    """
    x = np.asarray(x, dtype=float)
    if x.ndim != 1:
        raise InvalidParameterError(f"x: expected a 1-D signal, got shape {x.shape}")
    step = max(1, int(round(nfft * (1 - overlap))))
    if x.size < nfft + step:
        raise InsufficientDataError(f"x: {x.size} samples, the bicoherence needs at least {nfft + step} "
                                    f"(two segments of nfft = {nfft})")
    x = signal.detrend(x)
    scale = float(np.max(np.abs(x)))
    if scale > 0:                                        # bic² is scale-free; fourth powers of 1e80 overflow
        x = x / scale
    starts = np.arange(0, x.size - nfft + 1, step)
    seg = x[starts[:, None] + np.arange(nfft)]
    seg = signal.detrend(seg, axis=1, type="constant") * np.hanning(nfft)
    spec = np.fft.fft(seg, axis=1)
    i, j = np.meshgrid(np.arange(1, nfft // 2), np.arange(1, nfft // 2), indexing="ij")
    keep = (j <= i) & (i + j < nfft // 2)
    i, j = i[keep], j[keep]
    x12 = spec[:, i] * spec[:, j]
    x3 = spec[:, i + j]
    num = np.abs(np.mean(x12 * np.conj(x3), axis=0)) ** 2
    den = np.mean(np.abs(x12) ** 2, axis=0) * np.mean(np.abs(x3) ** 2, axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        bic2 = np.where(den > 0, num / den, 0.0)
    return Bicoherence(i / nfft, j / nfft, bic2, int(starts.size))


@dataclass(frozen=True)
class NonlinearityResult:
    """Choudhury's indices for one signal (see module docstring).

    Attributes
    ----------
    ngi, nli : float
        Non-Gaussianity and nonlinearity indices.
    tnli : float
        Total nonlinearity: the sum of the bic² values above the per-bin critical value.
    nongaussian, nonlinear : bool
        ``ngi > 0``; ``ngi > 0 and nli > 0``.
    bic2_crit : float
        Per-bin critical value ``χ²_α(2)/(2K)``.
    segments, decimation : int
        ``K``, and the factor the signal was decimated by first.
    """

    ngi: float
    nli: float
    tnli: float
    nongaussian: bool
    nonlinear: bool
    bic2_crit: float
    segments: int
    decimation: int = 1


def nonlinearity_test(x, *, nfft: int = 64, overlap: float = 0.0, alpha: float = 0.05,
                      period_samples: float | None = None) -> NonlinearityResult:
    """NGI / NLI bicoherence test (Choudhury et al. 2004) of one signal (the control error, say).

    ``period_samples``: an oscillation period; when it is long the signal is
    decimated (``scipy.signal.decimate``) so that the period spans ~12 samples and
    its harmonics fall inside the segment's frequency grid.
    """
    x = np.asarray(x, dtype=float)
    q = 1
    if period_samples is not None and np.isfinite(period_samples):
        q = max(1, int(period_samples // 12))
        if q > 1:
            x = signal.decimate(x, q, ftype="fir", zero_phase=True) if x.size > 30 * q else x[::q]
    nfft_eff = int(min(nfft, 2 ** np.floor(np.log2(max(x.size // 4, 16)))))
    b = bicoherence(x, nfft=nfft_eff, overlap=overlap)
    k, n_bins = b.segments, b.bic2.size
    crit_bin = stats.chi2.ppf(1 - alpha, 2) / (2 * k)
    crit_mean = stats.chi2.ppf(1 - alpha, 2 * n_bins) / (2 * k * n_bins)
    ngi = float(b.bic2.mean() - crit_mean)
    crit_max = -np.log1p(-(1 - alpha) ** (1.0 / n_bins)) / k
    nli = float(b.bic2.max() - crit_max)
    tnli = float(np.sum(b.bic2[b.bic2 > crit_bin]))
    return NonlinearityResult(ngi, nli, tnli, ngi > 0, bool(ngi > 0 and nli > 0), float(crit_bin), k, q)


def fit_ellipse(x, y) -> np.ndarray:
    """Direct least-squares ellipse fit (Fitzgibbon et al. 1999; Halir & Flusser 1998).

    Returns the conic ``[a, b, c, d, e, f]`` of ``a x² + b xy + c y² + d x + e y + f = 0``
    (normalised to unit norm), or NaNs when no ellipse fits.

    >>> t = np.linspace(0, 2 * np.pi, 200)
    >>> con = fit_ellipse(3 + 2 * np.cos(t), -1 + np.sin(t))
    >>> np.round(con / con[0], 6).tolist()   # (x−3)²/4 + (y+1)² = 1  →  x² + 4y² − 6x + 8y + 9 = 0
    [1.0, 0.0, 4.0, -6.0, 8.0, 9.0]
    """
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    sx, sy = x.std() or 1.0, y.std() or 1.0
    mx, my = x.mean(), y.mean()
    u, v = (x - mx) / sx, (y - my) / sy               # conditioning; undone below
    d1 = np.column_stack([u * u, u * v, v * v])
    d2 = np.column_stack([u, v, np.ones_like(u)])
    s1, s2, s3 = d1.T @ d1, d1.T @ d2, d2.T @ d2
    try:
        t = -np.linalg.solve(s3, s2.T)
    except np.linalg.LinAlgError:
        return np.full(6, np.nan)
    m = s1 + s2 @ t
    m = np.array([m[2] / 2, -m[1], m[0] / 2])
    w, vecs = np.linalg.eig(m)
    vecs = np.real(vecs)
    cond = 4 * vecs[0] * vecs[2] - vecs[1] ** 2
    ok = np.flatnonzero(cond > 0)
    if ok.size == 0:
        return np.full(6, np.nan)
    a1 = vecs[:, ok[0]]
    a, b, c, d, e, f = np.r_[a1, t @ a1]
    # back to x, y: u = (x − mx)/sx, v = (y − my)/sy
    A, B, C = a / sx**2, b / (sx * sy), c / sy**2
    D = d / sx - 2 * A * mx - B * my
    E = e / sy - 2 * C * my - B * mx
    F = f + A * mx**2 + B * mx * my + C * my**2 - d * mx / sx - e * my / sy
    con = np.array([A, B, C, D, E, F])
    return con / np.linalg.norm(con)


def apparent_stiction(op, pv) -> tuple[float, float]:
    """Ellipse fitted to the PV–OP plot: (chord through the centre along OP, full OP extent).

    The first is Choudhury et al.'s (2006) apparent stiction; NaN when no ellipse fits.

    >>> t = np.linspace(0, 2 * np.pi, 400)
    >>> [round(w, 6) for w in apparent_stiction(np.cos(t), np.cos(t - np.pi / 6))]   # 2 sin(30°), 2
    [1.0, 2.0]
    """
    a, b, c, d, e, f = fit_ellipse(op, pv)
    if not np.isfinite(a) or 4 * a * c - b * b <= 0:
        return float("nan"), float("nan")
    x0, y0 = np.linalg.solve([[2 * a, b], [b, 2 * c]], [-d, -e])
    f0 = a * x0**2 + b * x0 * y0 + c * y0**2 + d * x0 + e * y0 + f
    chord = 2 * np.sqrt(max(-f0 / a, 0.0))
    extent = 2 * np.sqrt(max(-4 * c * f0 / (4 * a * c - b * b), 0.0))
    return float(chord), float(extent)
