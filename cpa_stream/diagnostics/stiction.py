"""Valve stiction from routine OP/PV data, by independent methods.

* :func:`horch_test` — Horch, "A simple method for detection of stiction in
  control valves", Control Eng. Practice 7 (1999) 1221–1231. In an oscillating
  loop on a self-regulating process the OP–PV cross-correlation is *odd* (zero at
  lag 0) when a sticky valve causes the cycle and *even* (extremum at lag 0) when
  the cycle is linear. With ``τ_l < 0 ≤ τ_r`` the CCF zero crossings nearest to
  lag 0 (after removing a known dead time), the oddness
  ``|τ_r + τ_l| / (τ_r − τ_l)`` is 0 for an even and 1 for an odd CCF (for a
  sinusoidal CCF it is the phase away from even, over 90°). Not for integrating
  processes (levels), and a slow external oscillation (below the integral
  corner) is odd too: the classic false alarm.
* :func:`curve_fit_test` — He, Wang, Pottmann & Qin, "A curve fitting method for
  detecting valve stiction in oscillating control loops", Ind. Eng. Chem. Res.
  46 (2007) 4549–4560. Each half cycle of the OP (self-regulating) or PV
  (integrating) is fitted with a half sine and with a triangle; the stiction
  index ``SI = MSE_sine / (MSE_sine + MSE_triangle)``, averaged over half cycles,
  is > 0.6 for stiction and < 0.4 for none. Where it finds stiction it also
  gives the *OP cycle span*, twice the median half-cycle amplitude of the
  band-limited OP: in a stick-slip cycle the OP travels the dead band plus stick
  band ``S`` between a reversal and the slip (the (S, J) model of
  :mod:`cpa_stream.sim.stiction`), so the span estimates ``S`` (self-regulating
  loops).
* :func:`bicoherence_test` — Choudhury, Shah & Thornhill (2004) NGI/NLI on the
  control error, then the ellipse fitted to the band-limited PV–OP plot gives the
  apparent stiction (Choudhury et al. 2006), see :mod:`.bicoherence`.

:func:`detect_stiction` runs the three and returns one :class:`StictionResult`;
where stiction is likely on a self-regulating loop it also fits the valve's
(S, J) by :func:`cpa_stream.diagnostics.stiction_size.fit_stiction_size`
(Jelali 2008), the only estimate here of the slip jump J.

Examples
--------
>>> import numpy as np
>>> t = np.arange(3000)
>>> pv = np.sign(np.sin(2 * np.pi * t / 100))          # square PV ...
>>> op = -np.cumsum(pv) / 25; op -= op.mean()          # ... triangular OP: a stick-slip cycle
>>> horch_test(op, pv).verdict, curve_fit_test(op).verdict
('stiction', 'stiction')
>>> horch_test(np.sin(2 * np.pi * t / 100), -np.sin(2 * np.pi * t / 100)).verdict   # linear: even CCF
'no stiction'
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from cpa_stream.errors import InvalidParameterError
from cpa_stream.diagnostics.bicoherence import apparent_stiction, nonlinearity_test
from cpa_stream.diagnostics.oscillation import OscillationResult, band_filter, detect_oscillation, zero_crossings
from cpa_stream.diagnostics.stiction_size import StictionSizeFit, fit_stiction_size

__all__ = ["Verdict", "MethodResult", "StictionResult", "cross_correlation", "horch_test", "curve_fit_test",
           "bicoherence_test", "detect_stiction"]

Verdict = Literal["stiction", "no stiction", "undetermined"]


@dataclass(frozen=True)
class MethodResult:
    """One method's answer.

    Attributes
    ----------
    method : str
        "horch1999", "he2007" or "choudhury2004".
    verdict : {"stiction", "no stiction", "undetermined"}
    score : float
        The method's statistic (oddness, stiction index, NLI), larger = more stiction-like.
    apparent_stiction : float
        Dead band + stick band estimate in OP units (NaN where the method gives none).
    reason : str
        Why the verdict is undetermined, or the numbers behind it.
    """

    method: str
    verdict: Verdict
    score: float
    apparent_stiction: float = float("nan")
    reason: str = ""

    def to_dict(self) -> dict:
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in self.__dict__.items()}


@dataclass(frozen=True)
class StictionResult:
    """All methods on one loop window.

    Attributes
    ----------
    methods : tuple of MethodResult
    likely : bool
        The curve fit (He) says "stiction" and the cross-correlation (Horch) does
        not say "no stiction" (or ``votes_needed`` methods say "stiction"). The
        bicoherence verdict is reported but not voted: a symmetric stick-slip
        cycle has no even harmonics, hence no bispectrum, and the test misses it
        (``docs/diagnostics.md``).
    n_stiction, n_no_stiction : int
        Votes.
    dead_band : float
        The OP cycle span of the curve fit (He) when stiction is likely: an
        estimate of ``S``, dead band plus stick band, in OP units (NaN otherwise).
    apparent_stiction : float
        Chord along OP through the centre of the ellipse fitted to the band-limited
        PV–OP plot (Choudhury et al. 2006), OP units; computed when the loop
        oscillates regularly or stiction is likely (NaN otherwise). Close to the dead band for flow
        loops, where PV follows the valve position; an upper bound elsewhere.
    period_samples : float
        The regular oscillation period of the control error (NaN: none regular).
    size : StictionSizeFit or None
        The Hammerstein (S, J) fit with its intervals, when stiction is likely and
        ``estimate_size`` was asked (None otherwise); an integrating loop's fit
        regresses on the valve position, not its change.
    """

    methods: tuple[MethodResult, ...]
    likely: bool
    n_stiction: int
    n_no_stiction: int
    apparent_stiction: float
    period_samples: float
    dead_band: float = float("nan")
    size: StictionSizeFit | None = None

    def method(self, name: str) -> MethodResult:
        """The result of one method by name."""
        for m in self.methods:
            if m.method == name:
                return m
        raise KeyError(name)

    def to_dict(self) -> dict:
        out = {k: v for k, v in self.__dict__.items() if k not in ("methods", "size")}
        out = {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in out.items()}
        out["methods"] = [m.to_dict() for m in self.methods]
        out["size"] = None if self.size is None else self.size.to_dict()
        return out


def _pair(op, pv) -> tuple[np.ndarray, np.ndarray]:
    u, y = np.asarray(op, dtype=float), np.asarray(pv, dtype=float)
    if u.ndim != 1 or u.shape != y.shape:
        raise InvalidParameterError(f"op, pv: expected two 1-D arrays of one length, got shapes {u.shape}, {y.shape}")
    if u.size < 64 or not (np.all(np.isfinite(u)) and np.all(np.isfinite(y))):
        raise InvalidParameterError(f"op, pv: expected >= 64 finite samples each, got {u.size} (check validity first)")
    return u - u.mean(), y - y.mean()


def cross_correlation(op, pv, max_lag: int) -> tuple[np.ndarray, np.ndarray]:
    """``(lags, ρ)`` with ``ρ(τ) = corr(op_t, pv_{t+τ})`` for ``τ = −max_lag..max_lag`` (biased, by FFT).

    >>> lags, r = cross_correlation(np.r_[1.0, 0, 0, -1, 0, 0] * 10, np.r_[0, 1.0, 0, 0, -1, 0] * 10, 2)
    >>> int(lags[np.argmax(r)])
    1
    """
    u, y = (np.asarray(a, dtype=float) - np.mean(a) for a in (op, pv))
    n = u.size
    nfft = 1 << int(np.ceil(np.log2(2 * n)))
    c = np.fft.irfft(np.conj(np.fft.rfft(u, nfft)) * np.fft.rfft(y, nfft), nfft)
    lags = np.arange(-max_lag, max_lag + 1)
    denom = np.sqrt(np.sum(u * u) * np.sum(y * y))
    with np.errstate(invalid="ignore", divide="ignore"):
        return lags, c[lags % nfft] / denom


def horch_test(op, pv, *, delay_samples: int = 0, max_lag: int | None = None,
               threshold: float = 0.5) -> MethodResult:
    """Horch (1999) odd/even cross-correlation test (see module docstring).

    ``threshold``: the oddness above which the verdict is stiction (0.5: halfway
    between even and odd, a 45° phase).
    """
    u, y = _pair(op, pv)
    max_lag = u.size // 4 if max_lag is None else int(max_lag)
    lags, r = cross_correlation(u, y, max_lag)
    r = np.interp(lags + delay_samples, lags, r)          # remove the known dead time
    z = zero_crossings(r) - max_lag                       # crossings in lag units
    left, right = z[z < 0], z[z >= 0]
    if left.size == 0 or right.size == 0:
        return MethodResult("horch1999", "undetermined", float("nan"),
                            reason="the cross-correlation has no zero crossing on both sides of lag 0")
    tl, tr = float(left[-1]), float(right[0])
    odd = abs(tr + tl) / (tr - tl)
    verdict: Verdict = "stiction" if odd > threshold else "no stiction"
    return MethodResult("horch1999", verdict, float(odd), reason=f"oddness {odd:.2f} (zeros at {tl:.1f}, {tr:.1f})")


def _half_cycle_fits(x: np.ndarray, z: np.ndarray) -> np.ndarray:
    """``(MSE sine, MSE triangle, amplitude)`` of every half cycle of >= 4 samples, shape ``(n, 3)``.

    All half cycles at once: each fit ``amp = (shape·seg)/(shape·shape)`` leaves
    ``MSE = (Σ seg² − (shape·seg)²/(shape·shape)) / n`` (sums per half cycle by ``reduceat``).
    """
    a, b = z[:-1], z[1:]
    lo, hi = np.ceil(a).astype(int), np.floor(b).astype(int)
    keep = hi - lo + 1 >= 4
    a, b, lo, count = a[keep], b[keep], lo[keep], (hi - lo + 1)[keep]
    if count.size == 0:
        return np.empty((0, 3))
    starts = np.r_[0, np.cumsum(count)[:-1]]
    seg_id = np.repeat(np.arange(count.size), count)
    k = lo[seg_id] + np.arange(count.sum()) - starts[seg_id]
    seg = x[k]
    s = (k - a[seg_id]) / (b - a)[seg_id]                 # s in [0, 1] across each half cycle
    mag = np.abs(seg)
    amp = np.maximum.reduceat(mag, starts)
    first = np.flatnonzero(mag == amp[seg_id])
    _, at = np.unique(seg_id[first], return_index=True)   # first maximum of each half cycle, like argmax
    peak = s[first[at]][seg_id]
    tri = np.where(s <= peak, s / np.maximum(peak, 1e-9), (1 - s) / np.maximum(1 - peak, 1e-9))
    energy = np.add.reduceat(seg * seg, starts)
    mse = []
    for shape in (np.sin(np.pi * s), tri):
        num, den = np.add.reduceat(shape * seg, starts), np.add.reduceat(shape * shape, starts)
        mse.append(np.maximum(energy - num * num / den, 0.0) / count)
    return np.column_stack([mse[0], mse[1], amp])


def curve_fit_test(x, *, period_samples: float | None = None, low: float = 0.4, high: float = 0.6) -> MethodResult:
    """He et al. (2007) sine-versus-triangle fit of each half cycle of ``x``.

    ``x`` is the OP of a self-regulating loop, the PV of an integrating one. When
    ``period_samples`` is given the signal is band-limited to ``[f₀/2, 5f₀]`` first
    (keeps the triangle's harmonics, drops the noise).
    """
    x = np.asarray(x, dtype=float)
    if x.ndim != 1 or x.size < 64 or not np.all(np.isfinite(x)):
        raise InvalidParameterError(f"x: expected >= 64 finite samples in a 1-D array, got shape {x.shape}")
    x = x - x.mean()
    if period_samples is not None and np.isfinite(period_samples):
        f0 = 1.0 / period_samples
        x = band_filter(x, (0.5 * f0, min(5 * f0, 0.5)))
    z = zero_crossings(x)
    fits = _half_cycle_fits(x, z)
    if len(fits) < 4:
        return MethodResult("he2007", "undetermined", float("nan"),
                            reason=f"{len(fits)} half cycles of >= 4 samples, 4 needed")
    ms, mt, amp = fits.T
    with np.errstate(invalid="ignore", divide="ignore"):
        si = float(np.nanmean(np.where(ms + mt > 0, ms / (ms + mt), 0.5)))
    verdict: Verdict = "stiction" if si > high else "no stiction" if si < low else "undetermined"
    span = 2.0 * float(np.median(amp)) if verdict == "stiction" else float("nan")
    return MethodResult("he2007", verdict, si, span, reason=f"stiction index {si:.2f} over {len(fits)} half cycles")


def bicoherence_test(op, pv, sp=None, *, period_samples: float | None = None) -> MethodResult:
    """Choudhury et al. (2004, 2006): NGI/NLI of the control error, then the PV–OP ellipse.

    The error is ``sp − pv`` (``−pv`` without a set-point). When the error is
    non-Gaussian and nonlinear and an oscillation period is known, the band-limited
    (``[f₀/2, 2f₀]``) OP and PV are fitted with an ellipse whose chord along OP
    is the apparent stiction.
    """
    u, y = _pair(op, pv)
    e = -y if sp is None else np.asarray(sp, dtype=float) - np.asarray(pv, dtype=float)
    try:
        nl = nonlinearity_test(e, period_samples=period_samples)
    except InvalidParameterError as exc:            # too short after decimation
        return MethodResult("choudhury2004", "undetermined", float("nan"), reason=str(exc))
    if not nl.nonlinear:
        why = "Gaussian" if not nl.nongaussian else "non-Gaussian but linear"
        return MethodResult("choudhury2004", "no stiction", nl.nli,
                            reason=f"{why}: NGI {nl.ngi:.3g}, NLI {nl.nli:.3g}")
    width = float("nan")
    if period_samples is not None and np.isfinite(period_samples):
        f0 = 1.0 / period_samples
        band = (0.5 * f0, min(2 * f0, 0.5))
        width, _ = apparent_stiction(band_filter(u, band), band_filter(y, band))
    return MethodResult("choudhury2004", "stiction", nl.nli, width,
                        reason=f"nonlinear: NGI {nl.ngi:.3g}, NLI {nl.nli:.3g}")


def detect_stiction(op, pv, sp=None, *, delay_samples: int = 0, integrating: bool = False,
                    votes_needed: int = 2, irregular_high: float = 0.6,
                    estimate_size: bool = True, oscillation: OscillationResult | None = None) -> StictionResult:
    """Horch, He and Choudhury on one window of a loop with OP and PV.

    Parameters
    ----------
    op, pv : array_like, shape (N,)
        Controller output and process variable (N >= 64, finite).
    sp : array_like, optional
        Set-point (for the control error).
    delay_samples : int
        Known dead time, removed from the cross-correlation.
    integrating : bool
        Integrating process (level): Horch's CCF test does not apply and the
        curve fit uses the PV.
    votes_needed : int
        "stiction" votes that make ``likely`` whatever the curve fit says.
    irregular_high : float
        He's stiction-index threshold when the error has no *regular* oscillation
        (a random-walk load makes stick-slip cycles irregular; the methods then
        work with any ACF period). Default the paper's 0.6; 0.62–0.65 trades
        detection for fewer false alarms on noisy linear loops (docs/diagnostics.md).
    estimate_size : bool
        Fit (S, J) where stiction is likely on a loop of >= 200 samples (about
        1–2 s a window; see :mod:`.stiction_size`).
    oscillation : OscillationResult, optional
        :func:`detect_oscillation` of the control error when the caller already has it
        (its sign does not matter: the ACF is the same).

    Returns
    -------
    StictionResult
    """
    u, y = _pair(op, pv)
    e = -y if sp is None else np.asarray(sp, dtype=float) - np.asarray(pv, dtype=float)
    osc = detect_oscillation(e) if oscillation is None else oscillation
    if osc.oscillating:
        period, high = osc.period_samples, 0.6
    else:   # a drifting load makes stick-slip cycles irregular: use any ACF period
        loose = detect_oscillation(e, threshold=0.0, min_periods=1)
        period, high = loose.period_samples, irregular_high
    lag = int(min(u.size // 4, 2 * period)) if np.isfinite(period) else None
    methods = [MethodResult("horch1999", "undetermined", float("nan"), reason="integrating process")
               if integrating else horch_test(u, y, delay_samples=delay_samples, max_lag=lag),
               curve_fit_test(y if integrating else u, period_samples=period if np.isfinite(period) else None,
                              high=high),
               bicoherence_test(u, y, sp, period_samples=period if np.isfinite(period) else None)]
    work = period
    period = osc.period_samples if osc.oscillating else float("nan")
    n_s = sum(m.verdict == "stiction" for m in methods)
    n_n = sum(m.verdict == "no stiction" for m in methods)
    likely = bool(n_s >= votes_needed
                  or (methods[1].verdict == "stiction" and methods[0].verdict != "no stiction"))
    width = float("nan")
    if np.isfinite(work) and (osc.oscillating or likely):
        band = (0.5 / work, min(2.0 / work, 0.5))
        width, _ = apparent_stiction(band_filter(u, band), band_filter(y, band))
    dead_band = methods[1].apparent_stiction if likely else float("nan")
    size = (fit_stiction_size(op, pv, integrating=integrating) if likely and estimate_size and u.size >= 200
            else None)
    return StictionResult(tuple(methods), likely, int(n_s), int(n_n), width, period, dead_band, size)
