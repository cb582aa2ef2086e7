"""SISO transfer functions: continuous ``G(s) e^{-θs}`` and discrete ``B(z⁻¹)/A(z⁻¹)``.

Discrete transfer functions are stored in *ascending powers of z⁻¹* (``num[k]``
multiplies ``z⁻ᵏ``), the form :func:`scipy.signal.lfilter` takes; leading zeros
of ``num`` are the delay. The Harris horizon ``b`` (whole samples from a change
in ``u`` to the first response in ``y``, ZOH sample included;
docs/methods.md#harris-horizon-b) is :attr:`DiscreteTF.delay_samples`.

:func:`discretise` is the zero-order-hold equivalent with *exact* dead time:
``θ = (d + f)·Ts`` with ``0 ≤ f < 1``; the whole part is ``z^{-d}``, the
fractional part is discretised exactly (modified z-transform) by splitting the
sample interval at ``(1 − f)·Ts`` — over one sample the delayed input is
``u_{k-1}`` for ``f·Ts`` seconds and ``u_k`` for the rest, so

    x_{k+1} = e^{AT} x_k + Γ(1−f) u_k + e^{A(1−f)T} Γ(f) u_{k−1},
    Γ(c) = ∫₀^{cT} e^{Aσ} dσ B     (both from scipy's ``cont2discrete``).

Examples
--------
>>> g = discretise(fopdt(4.05, 50.0, 27.0), ts_s=10.0)
>>> g.delay_samples            # 27 s = 2.7 samples: first response at k = 3
3
>>> round(g.gain, 12)
4.05
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
from scipy import signal

from cpa_stream.errors import InvalidParameterError

__all__ = ["ContinuousTF", "DiscreteTF", "fopdt", "lags", "second_order", "discretise"]

_TINY = 1e-12


def _trim(poly: np.ndarray) -> np.ndarray:
    """Drop trailing (highest-power) zeros: they do not change a z⁻¹ polynomial."""
    poly = np.atleast_1d(np.asarray(poly, dtype=float))
    nz = np.flatnonzero(np.abs(poly) > 0)
    return poly[: nz[-1] + 1] if nz.size else poly[:1] * 0.0


def _padd(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    n = max(len(p), len(q))
    return np.pad(p, (0, n - len(p))) + np.pad(q, (0, n - len(q)))


@dataclass(frozen=True)
class ContinuousTF:
    """``num(s)/den(s) · e^{-θs}``, polynomials in *descending* powers of ``s`` (scipy order).

    Attributes
    ----------
    num, den : tuple of float
    dead_time_s : float
        Pure dead time ``θ`` in seconds (≥ 0).
    """

    num: tuple[float, ...]
    den: tuple[float, ...]
    dead_time_s: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "num", tuple(float(x) for x in self.num))
        object.__setattr__(self, "den", tuple(float(x) for x in self.den))
        object.__setattr__(self, "dead_time_s", float(self.dead_time_s))
        if self.dead_time_s < 0 or not math.isfinite(self.dead_time_s):
            raise InvalidParameterError(f"dead_time_s must be finite and >= 0, got {self.dead_time_s!r}")
        if len(self.den) == 0 or self.den[0] == 0:
            raise InvalidParameterError(f"den: expected a polynomial with non-zero leading coefficient, got {self.den!r}")
        if len(self.num) > len(self.den):
            raise InvalidParameterError(
                f"num: an improper transfer function (num degree {len(self.num) - 1} > den degree {len(self.den) - 1}) cannot be simulated"
            )

    @property
    def gain(self) -> float:
        """Steady-state gain ``G(0)``."""
        return float(self.num[-1] / self.den[-1])


def lags(gain: float, tau_s=(), lead_s=(), dead_time_s: float = 0.0) -> ContinuousTF:
    """``gain · Π(lead·s + 1) / Π(τ·s + 1) · e^{-θs}`` (first-order lags and lead terms).

    Examples
    --------
    >>> lags(1.3, tau_s=(12, 5, 3), lead_s=(2,), dead_time_s=2).den
    (180.0, 111.0, 20.0, 1.0)
    """
    num = np.array([float(gain)])
    for t in lead_s:
        num = np.convolve(num, [float(t), 1.0])
    den = np.array([1.0])
    for t in tau_s:
        den = np.convolve(den, [float(t), 1.0])
    return ContinuousTF(tuple(num), tuple(den), float(dead_time_s))


def fopdt(gain: float, tau_s: float, dead_time_s: float = 0.0) -> ContinuousTF:
    """First order plus dead time ``K e^{-θs}/(τs + 1)``."""
    return lags(gain, (tau_s,), (), dead_time_s)


def second_order(gain: float, tau_s: float, zeta: float, dead_time_s: float = 0.0, lead_s=()) -> ContinuousTF:
    """``gain · Π(lead·s + 1) / (τ²s² + 2ζτs + 1) · e^{-θs}`` (underdamped for ζ < 1).

    Examples
    --------
    >>> second_order(2.0, 5.0, 0.5).den
    (25.0, 5.0, 1.0)
    """
    if not (tau_s > 0 and zeta > 0):
        raise InvalidParameterError(f"tau_s, zeta: expected both > 0, got {tau_s!r}, {zeta!r}")
    num = np.array([float(gain)])
    for t in lead_s:
        num = np.convolve(num, [float(t), 1.0])
    return ContinuousTF(tuple(num), (tau_s**2, 2.0 * zeta * tau_s, 1.0), float(dead_time_s))


@dataclass(frozen=True)
class DiscreteTF:
    """``num(z⁻¹)/den(z⁻¹)``, ascending powers of ``z⁻¹``, ``den[0] = 1``.

    Attributes
    ----------
    num, den : ndarray
    ts_s : float or None
        Sample time the coefficients belong to (None: unspecified).
    """

    num: np.ndarray
    den: np.ndarray
    ts_s: float | None = None

    def __post_init__(self):
        num, den = np.asarray(self.num, dtype=float), np.asarray(self.den, dtype=float)
        if num.ndim != 1 or den.ndim != 1 or den.size == 0 or num.size == 0:
            raise InvalidParameterError(f"num, den: expected 1-D coefficient arrays, got shapes {num.shape}, {den.shape}")
        if den[0] == 0:
            raise InvalidParameterError(f"den[0]: the z⁰ coefficient must be non-zero (causal filter), got {den!r}")
        if not (np.all(np.isfinite(num)) and np.all(np.isfinite(den))):
            raise InvalidParameterError("num, den: coefficients must be finite")
        object.__setattr__(self, "num", _trim(num / den[0]))
        object.__setattr__(self, "den", _trim(den / den[0]))

    # -- properties -----------------------------------------------------------
    @property
    def delay_samples(self) -> int | None:
        """``b``: index of the first non-zero numerator coefficient (None for G = 0)."""
        scale = np.max(np.abs(self.num))
        nz = np.flatnonzero(np.abs(self.num) > _TINY * scale) if scale > 0 else []
        return int(nz[0]) if len(nz) else None

    @property
    def gain(self) -> float:
        """Steady-state gain ``B(1)/A(1)`` (inf for an integrator)."""
        a = float(np.sum(self.den))
        return float(np.sum(self.num)) / a if a != 0 else math.inf

    @property
    def is_zero(self) -> bool:
        return not np.any(self.num)

    def poles(self) -> np.ndarray:
        """Roots of ``z^n A(z⁻¹)``."""
        return np.roots(self.den) if self.den.size > 1 else np.array([])

    # -- responses ------------------------------------------------------------
    def filter(self, x, axis: int = -1) -> np.ndarray:
        """Apply to a signal from rest (``scipy.signal.lfilter`` along ``axis``)."""
        return signal.lfilter(self.num, self.den, x, axis=axis)

    def impulse_response(self, n: int) -> np.ndarray:
        """Coefficients ``g_0..g_{n-1}``."""
        return self.filter(np.r_[1.0, np.zeros(n - 1)])

    def step_response(self, n: int) -> np.ndarray:
        """Response to a unit step applied at ``k = 0``, samples ``0..n-1``."""
        return self.filter(np.ones(n))

    # -- algebra (no cancellation: exact polynomial arithmetic) ---------------
    def _other(self, other) -> DiscreteTF:
        if isinstance(other, DiscreteTF):
            return other
        return DiscreteTF(np.array([float(other)]), np.array([1.0]), self.ts_s)

    def __mul__(self, other) -> DiscreteTF:
        o = self._other(other)
        return DiscreteTF(np.convolve(self.num, o.num), np.convolve(self.den, o.den), self.ts_s)

    __rmul__ = __mul__

    def __add__(self, other) -> DiscreteTF:
        o = self._other(other)
        if np.array_equal(self.den, o.den):
            return DiscreteTF(_padd(self.num, o.num), self.den, self.ts_s)
        num = _padd(np.convolve(self.num, o.den), np.convolve(o.num, self.den))
        return DiscreteTF(num, np.convolve(self.den, o.den), self.ts_s)

    __radd__ = __add__

    def __neg__(self) -> DiscreteTF:
        return DiscreteTF(-self.num, self.den, self.ts_s)

    def __sub__(self, other) -> DiscreteTF:
        return self + (-self._other(other))

    def __rsub__(self, other) -> DiscreteTF:
        return (-self) + other

    def delayed(self, samples: int) -> DiscreteTF:
        """``z^{-samples}`` times this transfer function (``samples`` may be negative
        as long as only leading zeros are removed)."""
        if samples >= 0:
            return DiscreteTF(np.r_[np.zeros(samples), self.num], self.den, self.ts_s)
        b = self.delay_samples or 0
        if -samples > b:
            raise InvalidParameterError(f"samples: cannot advance by {-samples} samples a transfer function with delay {b}")
        return DiscreteTF(self.num[-samples:], self.den, self.ts_s)

    def to_ss(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """A state-space realisation ``(A, B, C, D)`` (``scipy.signal.tf2ss``)."""
        n = max(len(self.num), len(self.den))
        if n == 1:
            return np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.array([[self.num[0]]])
        with warnings.catch_warnings():  # leading zeros of num are the delay, not bad coefficients
            warnings.simplefilter("ignore", signal.BadCoefficients)
            return signal.tf2ss(np.pad(self.num, (0, n - len(self.num))), np.pad(self.den, (0, n - len(self.den))))


def _ss_to_dtf(a, b, c, d, ts_s: float) -> DiscreteTF:
    num, den = signal.ss2tf(a, b, c, d)
    num = num[0]
    num[np.abs(num) < _TINY * max(np.max(np.abs(num)), 1e-300)] = 0.0
    return DiscreteTF(num, den, ts_s)


def discretise(g: ContinuousTF, ts_s: float) -> DiscreteTF:
    """Zero-order-hold equivalent of ``g`` at sample time ``ts_s``, exact dead time.

    Parameters
    ----------
    g : ContinuousTF
    ts_s : float
        Sample time in seconds (> 0).

    Returns
    -------
    DiscreteTF
        Its step response equals the continuous step response sampled at
        ``k·ts_s`` (the ZOH is exact for a step). A strictly proper ``g`` with
        ``θ = (d + f)·Ts`` has ``delay_samples = d + 1``.

    Examples
    --------
    >>> discretise(fopdt(1.0, 10.0, 18.0), 10.0).delay_samples   # 1.8 samples
    2
    >>> discretise(fopdt(1.0, 10.0, 20.0), 10.0).delay_samples   # exactly 2
    3
    """
    if not (ts_s > 0 and math.isfinite(ts_s)):
        raise InvalidParameterError(f"ts_s must be a finite sample time > 0, got {ts_s!r}")
    ratio = g.dead_time_s / ts_s
    whole = math.floor(ratio + 1e-9)
    frac = ratio - whole
    if frac < 1e-9:
        frac = 0.0
    num, den = np.trim_zeros(np.asarray(g.num, float), "f"), np.trim_zeros(np.asarray(g.den, float), "f")
    if den.size == 1 and num.size <= 1:
        # a static gain: scipy's tf2ss realises it with one state (A = B = C = 0), whose
        # ZOH pole at z = 1 would stay in the discrete transfer function, cancelled
        # but counted by every closed-loop stability check
        gain = float(num[0] / den[0]) if num.size else 0.0
        return DiscreteTF(np.r_[np.zeros(whole + (frac > 0)), gain], np.array([1.0]), ts_s)
    a, b, c, d = signal.tf2ss(num, den)
    if frac == 0.0:
        ad, bd, cd, dd, _ = signal.cont2discrete((a, b, c, d), ts_s, method="zoh")
        return _ss_to_dtf(ad, bd, cd, dd, ts_s).delayed(whole)
    phi_a, gam0, *_ = signal.cont2discrete((a, b, c, d), (1.0 - frac) * ts_s, method="zoh")
    phi_f, gam_f, *_ = signal.cont2discrete((a, b, c, d), frac * ts_s, method="zoh")
    n = a.shape[0]
    # augmented state [x_k; u_{k-1}]; y_k = C x_k + D u(kT − fT) = C x_k + D u_{k−1}
    a_aug = np.block([[phi_a @ phi_f, phi_a @ gam_f], [np.zeros((1, n)), np.zeros((1, 1))]])
    b_aug = np.vstack([gam0, np.ones((1, 1))])
    c_aug = np.hstack([c, d])
    return _ss_to_dtf(a_aug, b_aug, c_aug, np.zeros((1, 1)), ts_s).delayed(whole)
