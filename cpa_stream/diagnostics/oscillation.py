"""Regular oscillations: Thornhill, Huang & Zhang (2003) ACF zero crossings, Hägglund (1995).

Thornhill, Huang & Zhang, "Detection of multiple oscillations in control loops",
J. Process Control 13 (2003) 91–100: the autocorrelation function (ACF) of an
oscillating signal oscillates with the same period while the noise is confined
to the first lags, so the zero crossings of the ACF give the period. With
``z_0 < z_1 < …`` the (interpolated) zero-crossing lags, every ``T_i = z_{i+2} − z_i``
is one full period; the oscillation is *regular* when

    r = mean(T) / (3 std(T)) > 1.

(Full periods between alternate crossings rather than twice the half-period
intervals, so a skewed wave, e.g. a stick-slip cycle, is not penalised.)

Hägglund, "A control-loop performance monitor", Control Eng. Practice 3 (1995)
1543–1551: the integrated absolute error between successive zero crossings of
the control error exceeding ``a T_u / π`` is a *load disturbance*; more than
``n_lim`` of them in ``50 T_u`` means the loop oscillates.

Examples
--------
>>> import numpy as np
>>> t = np.arange(2000)
>>> res = detect_oscillation(np.sin(2 * np.pi * t / 40), ts_s=3.0)
>>> res.oscillating, round(res.period_samples, 2), round(res.period_s, 1)
(True, 40.0, 120.0)
>>> detect_oscillation(np.random.default_rng(0).standard_normal(2000)).oscillating
False
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import scipy.fft as sfft

from cpa_stream.errors import InsufficientDataError, InvalidParameterError

__all__ = ["OscillationResult", "HagglundResult", "PeriodGroup", "autocorrelation", "zero_crossings", "band_filter",
           "detect_oscillation", "detect_oscillations", "hagglund_oscillation", "group_by_period"]

#: Fewest samples a window needs for the ACF test.
MIN_SAMPLES = 64


@dataclass(frozen=True)
class OscillationResult:
    """One window's oscillation verdict.

    Attributes
    ----------
    oscillating : bool
        ``regularity > threshold`` with at least ``min_periods`` periods and a
        significant ACF swing.
    period_samples, period_s : float
        Mean of the full periods ``z_{i+2} − z_i`` (NaN when no period was found).
    regularity : float
        ``r = mean(T) / (3 std(T))`` (inf for identical periods, NaN when < 2 periods).
    n_periods : int
        Periods used.
    acf_swing : float
        Largest ``|ACF|`` between the first and the last zero crossing used (how
        strong the oscillation is against the noise; white noise gives ~2/√N).
    reason : str
        One line when not oscillating.
    """

    oscillating: bool
    period_samples: float
    period_s: float
    regularity: float
    n_periods: int
    acf_swing: float
    reason: str = ""

    def to_dict(self) -> dict:
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in self.__dict__.items()}


def _as_rows(y, name: str = "y") -> np.ndarray:
    arr = np.asarray(y, dtype=float)
    arr = arr[None, :] if arr.ndim == 1 else arr
    if arr.ndim != 2:
        raise InvalidParameterError(f"{name}: expected shape (N,) or (B, N), got {np.shape(y)}")
    if arr.shape[1] < MIN_SAMPLES:
        raise InsufficientDataError(f"{name}: {arr.shape[1]} samples, the ACF test needs at least {MIN_SAMPLES}")
    if not np.all(np.isfinite(arr)):
        raise InvalidParameterError(f"{name}: contains NaN or inf; check validity first")
    return arr


def band_filter(y: np.ndarray, band: tuple[float, float]) -> np.ndarray:
    """Zero the FFT bins outside ``band`` (cycles/sample, ``0 ≤ lo < hi ≤ 0.5``), per row."""
    lo, hi = band
    if not 0 <= lo < hi <= 0.5:
        raise InvalidParameterError(f"band: expected 0 <= lo < hi <= 0.5 cycles/sample, got {band}")
    spec = sfft.rfft(y, axis=-1)
    f = sfft.rfftfreq(y.shape[-1])
    spec[..., (f < lo) | (f > hi)] = 0.0
    return sfft.irfft(spec, n=y.shape[-1], axis=-1)


def autocorrelation(y, max_lag: int | None = None) -> np.ndarray:
    """Biased sample ACF of every row (``ρ_0 = 1``), lags ``0..max_lag``, by FFT.

    A constant row gives NaN.

    >>> autocorrelation(np.array([1.0, -1.0] * 50), 2).round(2).tolist()
    [[1.0, -0.99, 0.98]]
    """
    x = np.atleast_2d(np.asarray(y, dtype=float))
    n = x.shape[1]
    max_lag = n - 1 if max_lag is None else int(min(max_lag, n - 1))
    x = x - x.mean(axis=1, keepdims=True)
    nfft = sfft.next_fast_len(2 * n)
    c = sfft.irfft(np.abs(sfft.rfft(x, nfft, axis=1)) ** 2, nfft, axis=1)[:, : max_lag + 1]
    with np.errstate(invalid="ignore", divide="ignore"):
        return c / c[:, :1]


def zero_crossings(x: np.ndarray, hysteresis: float = 0.0) -> np.ndarray:
    """Linearly interpolated positions where a 1-D sequence changes sign.

    With ``hysteresis > 0`` a sign change counts only once the sequence has gone
    beyond ``±hysteresis`` on the other side; the wiggles of a noisy sequence
    around zero in between collapse to the midpoint of their first and last
    crossing.

    >>> zero_crossings(np.array([1.0, 0.5, -0.5, -1.0, 1.0])).tolist()
    [1.5, 3.5]
    >>> np.round(zero_crossings(np.array([1.0, -0.01, 0.01, -1.0]), hysteresis=0.1), 6).tolist()
    [1.5]
    """
    s = np.signbit(x)
    k = np.flatnonzero(s[:-1] != s[1:])
    raw = k + x[k] / (x[k] - x[k + 1])
    if hysteresis <= 0 or raw.size == 0:
        return raw
    big = np.flatnonzero(np.abs(x) > hysteresis)
    change = np.flatnonzero(np.diff(x[big] > 0))            # consecutive excursions of opposite sign
    lo = np.searchsorted(raw, big[change], side="right")     # crossings strictly between the two
    hi = np.searchsorted(raw, big[change + 1], side="left")
    ok = hi > lo
    return 0.5 * (raw[lo[ok]] + raw[hi[ok] - 1])


def _significant_crossings(acf: np.ndarray, z: np.ndarray, bound: float) -> np.ndarray:
    """Leading crossings whose following half-cycle swings beyond ``bound`` (the ACF tail is noise)."""
    ends = np.r_[np.ceil(z).astype(int), acf.size]
    keep = 1
    for i in range(z.size):
        lo, hi = ends[i], max(ends[i + 1], ends[i] + 1)
        if np.max(np.abs(acf[lo:hi])) <= bound:
            break
        keep = i + 2
    return z[: min(keep, z.size)]


def _one(acf: np.ndarray, n: int, ts_s: float, threshold: float, max_crossings: int, min_periods: int,
         min_period_samples: float) -> OscillationResult:
    nan = float("nan")
    z0 = zero_crossings(acf)
    if z0.size == 0:
        return OscillationResult(False, nan, nan, nan, 0, nan, "the ACF never crosses zero")
    # Bartlett: var ρ_k ≈ (1 + 2 Σ_{j<k} ρ_j²)/N, summed over the lags before the first crossing
    head = acf[1 : int(z0[0]) + 1]
    se = math.sqrt((1.0 + 2.0 * float(np.sum(head ** 2))) / n)
    bound = 3.0 * se
    z0 = zero_crossings(acf, hysteresis=se)        # noise wiggles around zero are one crossing
    if z0.size == 0:
        return OscillationResult(False, nan, nan, nan, 0, nan, "the ACF never crosses zero beyond its noise")
    z = _significant_crossings(acf, z0, bound)[:max_crossings]
    if z.size < min_periods + 2:
        return OscillationResult(False, nan, nan, nan, max(z.size - 2, 0), nan,
                                 f"{z.size} significant ACF zero crossings, {min_periods + 2} needed for {min_periods} periods")
    periods = z[2:] - z[:-2]
    mean = float(periods.mean())
    sd = float(periods.std(ddof=1)) if periods.size > 1 else nan
    r = math.inf if sd == 0 else mean / (3 * sd)
    swing = float(np.max(np.abs(acf[int(np.ceil(z[0])) : int(z[-1]) + 1])))
    fast = mean < min_period_samples
    ok = bool(r > threshold) and not fast
    reason = ("" if ok else f"irregular: r = {r:.2f} <= {threshold}" if not r > threshold
              else f"period {mean:.2f} samples, below {min_period_samples:g}: at the Nyquist limit (aliasing or noise); sample faster")
    return OscillationResult(bool(ok), mean, mean * ts_s, r, int(periods.size), swing, reason)


def detect_oscillations(y, *, ts_s: float = 1.0, threshold: float = 1.0, max_crossings: int = 11,
                        min_periods: int = 3, band: tuple[float, float] | None = None,
                        max_lag_fraction: float = 0.6, min_period_samples: float = 3.0) -> tuple[OscillationResult, ...]:
    """:func:`detect_oscillation` on every row of ``y`` (shape ``(B, N)``); one ACF FFT for all."""
    x = _as_rows(y)
    if band is not None:
        x = band_filter(x - x.mean(axis=1, keepdims=True), band)
    n = x.shape[1]
    acf = autocorrelation(x, int(max_lag_fraction * n))
    out = []
    for row in acf:
        if not np.isfinite(row[0]):
            nan = float("nan")
            out.append(OscillationResult(False, nan, nan, nan, 0, nan, "constant signal"))
        else:
            out.append(_one(row, n, float(ts_s), threshold, max_crossings, min_periods, min_period_samples))
    return tuple(out)


def detect_oscillation(y, *, ts_s: float = 1.0, threshold: float = 1.0, max_crossings: int = 11,
                       min_periods: int = 3, band: tuple[float, float] | None = None,
                       max_lag_fraction: float = 0.6, min_period_samples: float = 3.0) -> OscillationResult:
    """Regular oscillation in one window by the ACF zero-crossing test (Thornhill et al. 2003).

    Parameters
    ----------
    y : array_like, shape (N,)
        The signal (control error or PV; mean removed here), N >= 64.
    ts_s : float
        Sample time, for ``period_s``.
    threshold : float
        Regularity above which the oscillation is regular (paper: 1).
    max_crossings : int
        ACF zero crossings used (paper: the first ~10 intervals).
    min_periods : int
        Fewest full periods before a verdict.
    band : (lo, hi), optional
        Band-pass (cycles/sample) to isolate one of several oscillations.
    max_lag_fraction : float
        ACF lags searched, as a fraction of N.
    min_period_samples : float
        Shorter periods are reported (``period_samples``, ``regularity``) but not
        called oscillating: a cycle of 2–3 samples is aliasing or noise.

    Returns
    -------
    OscillationResult
    """
    arr = np.asarray(y, dtype=float)
    if arr.ndim != 1:
        raise InvalidParameterError(f"y: expected shape (N,), got {arr.shape}; use detect_oscillations for a batch")
    return detect_oscillations(arr, ts_s=ts_s, threshold=threshold, max_crossings=max_crossings,
                               min_periods=min_periods, band=band, max_lag_fraction=max_lag_fraction,
                               min_period_samples=min_period_samples)[0]


@dataclass(frozen=True)
class HagglundResult:
    """Hägglund (1995) load-disturbance count.

    Attributes
    ----------
    n_loads : int
        Half-cycles of the error whose IAE exceeded ``iae_limit``.
    rate_per_supervision : float
        ``n_loads`` scaled to a supervision time of ``50 T_u``.
    oscillating : bool
        ``rate_per_supervision > n_limit``.
    iae_limit : float
    """

    n_loads: int
    rate_per_supervision: float
    oscillating: bool
    iae_limit: float


def hagglund_oscillation(e, *, ts_s: float, ultimate_period_s: float, amplitude: float,
                         n_limit: int = 10) -> HagglundResult:
    """Hägglund's IAE-between-zero-crossings oscillation detector on the control error ``e``.

    ``IAE_lim = 2a/ω_u = a T_u/π`` with ``a`` the acceptable error amplitude and
    ``T_u`` the ultimate period (Hägglund suggests ``T_i`` when ``T_u`` is unknown).

    >>> import numpy as np
    >>> t = np.arange(3000)
    >>> hagglund_oscillation(np.sin(2*np.pi*t/50), ts_s=1, ultimate_period_s=50, amplitude=0.1).oscillating
    True
    """
    x = np.asarray(e, dtype=float)
    if x.ndim != 1 or x.size < 3:
        raise InvalidParameterError(f"e: expected a 1-D error signal of >= 3 samples, got shape {x.shape}")
    if not (ultimate_period_s > 0 and amplitude > 0 and ts_s > 0):
        raise InvalidParameterError("ts_s, ultimate_period_s, amplitude: expected values > 0, got "
                                    f"{ts_s}, {ultimate_period_s}, {amplitude}")
    limit = amplitude * ultimate_period_s / math.pi
    s = np.signbit(x)
    edges = np.r_[0, np.flatnonzero(s[:-1] != s[1:]) + 1, x.size]
    iae = np.add.reduceat(np.abs(x), edges[:-1]) * ts_s
    n_loads = int(np.sum(iae[1:-1] > limit))          # the partial first and last half-cycles are not counted
    rate = n_loads * 50 * ultimate_period_s / (x.size * ts_s)
    return HagglundResult(n_loads, float(rate), bool(rate > n_limit), float(limit))


@dataclass(frozen=True)
class PeriodGroup:
    """Loops that oscillate with one period (candidates for a common root cause).

    Attributes
    ----------
    names : tuple of str
        Loop names, in ascending order of period.
    period_s : float
        Median period of the members.
    """

    names: tuple[str, ...]
    period_s: float


def group_by_period(periods_s: Mapping[str, float | None], *, rel_tol: float = 0.1,
                    min_size: int = 2) -> tuple[PeriodGroup, ...]:
    """Group loops whose oscillation periods agree within ``rel_tol`` (plant-wide analysis).

    Periods are sorted and a group takes every next period within ``1 + rel_tol``
    of its *smallest* member, so no two members differ by more than the tolerance.
    ``None``/NaN periods (not oscillating) are skipped.

    >>> g = group_by_period({"FIC101": 720.0, "LIC204": 700.0, "TIC3": 95.0, "PIC9": None})
    >>> [(x.names, x.period_s) for x in g]
    [(('LIC204', 'FIC101'), 710.0)]
    """
    if not rel_tol >= 0:
        raise InvalidParameterError(f"rel_tol: expected >= 0, got {rel_tol!r}")
    items = sorted((float(p), str(k)) for k, p in periods_s.items() if p is not None and math.isfinite(p) and p > 0)
    groups, current = [], []
    for p, k in items:
        if current and p > current[0][0] * (1 + rel_tol):
            groups.append(current)
            current = []
        current.append((p, k))
    if current:
        groups.append(current)
    return tuple(PeriodGroup(tuple(k for _, k in g), float(np.median([p for p, _ in g])))
                 for g in groups if len(g) >= min_size)
