"""Valve nonlinearity as its own finding: a residual-versus-input test on the dither (outside the linear vocabulary).

A valve with a dead band (backlash) or stiction lags the command whenever the
command reverses: to first order the stem sits at ``u − (b/2)·sign(Δu)``. With
an input dither that dominates the moves, ``sign(Δu_j) ≈ sign(Δu_dj)``, so the
prediction error carries ``Ĝ_ij`` applied to a *nonlinear* function of the
dither. The feature tested is

    n_j,t = sign(u_dj,t − u_dj,t−1) − (its least-squares projection on u_dj,t and u_dj,t−1)

It is a function of ``(u_dj,t, u_dj,t−1)`` only, has mean zero, and is
uncorrelated with ``u_dj,t`` and ``u_dj,t−1`` by construction and with every
other dither sample by independence; hence it is uncorrelated with *every
linear* function of the dither and with the disturbance. Under a linear plant
(any linear mismatch, any linear controller, a DMC that sees its dither
included) ``eps = (linear in u_d) + (linear in v)``, so ``eps`` and ``n`` are
uncorrelated at every lag. A significant cross-correlation is evidence of a
nonlinear path from ``u_j`` to the outputs: "nonlinear: valve dead band/stiction
likely". The decision is the same portmanteau + Holm machinery as the
localisation (:func:`~cpa_stream.mismatch.xcorr.dither_xcorr`), at the
family-wise level the caller gives. A binary (±a) dither makes ``n ≡ 0``: the
test then has no power and never rejects.

The shared plant-data diagnostic (``cpa_stream/diagnostics/stiction.py``,
written elsewhere) can replace :func:`valve_nonlinearity` behind the same result type.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cpa_stream.mismatch.xcorr import dither_xcorr

__all__ = ["NonlinearityResult", "valve_nonlinearity", "sign_feature"]


@dataclass(frozen=True)
class NonlinearityResult:
    """Per input: is there a nonlinear path from it (valve dead band / stiction)?

    Attributes
    ----------
    q, p_adjusted : ndarray, shape (n_out, n_in)
        Portmanteau statistic of ``eps_i`` against ``n_j`` and its family-wise adjusted p-value.
    flagged_inputs : tuple of int
    max_lag : int
    level : float
    """

    q: np.ndarray
    p_adjusted: np.ndarray
    flagged_inputs: tuple[int, ...]
    max_lag: int
    level: float

    def text(self, j: int, name: str) -> str:
        i = int(np.nanargmin(self.p_adjusted[:, j]))
        return (f"nonlinear: valve dead band/stiction likely on {name} (eps vs sign(Δud:{name}) beyond its linear part: "
                f"Q = {self.q[i, j]:.1f} over lags 0..{self.max_lag}, adjusted p = {self.p_adjusted[i, j]:.2g})")


def sign_feature(dither: np.ndarray) -> np.ndarray:
    """``n_j`` of the module docstring for every dither row, shape (n_in, N) (first sample 0)."""
    d = dither - dither.mean(axis=1, keepdims=True)
    out = np.zeros_like(d)
    for j, x in enumerate(d):
        s = np.sign(np.diff(x))
        reg = np.stack([x[1:], x[:-1]], axis=1)
        coef = np.linalg.lstsq(reg, s, rcond=None)[0]
        out[j, 1:] = s - reg @ coef
    return out


def valve_nonlinearity(eps: np.ndarray, dither: np.ndarray, *, max_lag: int, level: float = 0.99) -> NonlinearityResult:
    """Test every input's dither path for a valve nonlinearity (module docstring).

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> d = rng.standard_normal((1, 3000)); v = 0.3 * rng.standard_normal((1, 3000))
    >>> valve_nonlinearity(np.r_[0, 0.5 * d[0, :-1]][None] + v, d, max_lag=10).flagged_inputs   # linear: nothing
    ()
    >>> valve_nonlinearity(np.r_[0, 0.5 * (d[0, :-1] - 0.2 * np.sign(np.diff(np.r_[0, d[0, :-1]])))][None] + v,
    ...                    d, max_lag=10).flagged_inputs
    (0,)
    """
    feat = sign_feature(dither)
    active = np.ptp(feat, axis=1) > 0
    x = dither_xcorr(eps, np.where(active[:, None], feat, 0.0), max_lag, level=level)
    p = np.where(np.isfinite(x.p_adjusted), x.p_adjusted, 1.0)
    flagged = tuple(int(j) for j in range(dither.shape[0]) if active[j] and (p[:, j] < 1 - level).any())
    return NonlinearityResult(q=x.q, p_adjusted=p, flagged_inputs=flagged, max_lag=x.max_lag, level=level)
