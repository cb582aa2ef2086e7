"""Internal model control: ``u_c = Q (r − eps)``, ``eps = y − Ĝ u`` (docs/methods.md#mismatch-structure).

Two designs, both made in continuous time and ZOH-discretised (step-invariant,
so the steady-state gain ``K_Q = 1/K_Ĝ`` is kept exactly, which the gain result of docs/methods.md#siso-mismatch
result relies on):

* :func:`imc_fopdt` — thesis Eq 3.13: ``Q = (τ̂s + 1)/(K̂(λs + 1))``.
* :func:`imc_invert` — invert the minimum-phase part of any rational model
  (dead time dropped, right-half-plane zeros mirrored) and add a filter
  ``1/(λs + 1)ⁿ`` with ``n`` the relative degree, so ``Q`` is biproper
  (thesis Eq 3.28–3.31); at least ``n = 1``, so ``λ`` sets the speed of the
  loop for a biproper model (a pure gain with dead time) too.

Examples
--------
>>> from cpa_stream.sim.transfer import lags
>>> ctl = imc_invert(lags(1.3, (12, 5, 3), (2,), 2.0), lambda_s=3.0, ts_s=0.5)
>>> round(ctl.k[0, 0].gain * 1.3, 9)
1.0
"""
from __future__ import annotations

import numpy as np

from cpa_stream.errors import InvalidParameterError
from cpa_stream.sim.plant import TFMatrix
from cpa_stream.sim.transfer import ContinuousTF, discretise
from cpa_stream.sim.controllers.base import TransferController

__all__ = ["imc_fopdt", "imc_invert", "imc_q"]


def _check_lambda(lambda_s: float) -> float:
    if not (np.isfinite(lambda_s) and lambda_s > 0):
        raise InvalidParameterError(f"lambda_s: expected an IMC filter time constant > 0, got {lambda_s!r}")
    return float(lambda_s)


def imc_q(model: ContinuousTF, lambda_s: float, filter_order: int | None = None) -> ContinuousTF:
    """The continuous IMC controller ``Q = G_-⁻¹ / (λs + 1)ⁿ`` for ``model``."""
    lam = _check_lambda(lambda_s)
    num = np.asarray(model.num, dtype=float)
    num = num[np.flatnonzero(num)[0] :]
    zeros = np.roots(num)
    mirrored = np.where(zeros.real > 0, -zeros, zeros)
    num_mp = np.real(np.poly(mirrored)) * num[0] if zeros.size else num
    num_mp = num_mp * (num[-1] / num_mp[-1])  # keep the gain when zeros were mirrored
    rel = len(model.den) - len(num_mp)
    # at least a first-order filter: a biproper model (a pure gain, a lead-lag) would
    # otherwise get Q = Ĝ⁻¹ with λ ignored, a loop as fast as the model allows
    n = max(rel, 1) if filter_order is None else int(filter_order)
    if n < rel:
        raise InvalidParameterError(f"filter_order: Q must be proper, so it needs >= {rel} (the model's relative degree), got {n}")
    filt = np.array([1.0])
    for _ in range(n):
        filt = np.convolve(filt, [lam, 1.0])
    return ContinuousTF(tuple(np.asarray(model.den, float)), tuple(np.convolve(num_mp, filt)), 0.0)


def imc_invert(model: ContinuousTF, lambda_s: float, ts_s: float, filter_order: int | None = None) -> TransferController:
    """SISO IMC controller inverting the minimum-phase part of ``model``."""
    q = discretise(imc_q(model, lambda_s, filter_order), ts_s)
    return TransferController(TFMatrix.siso(q, ts_s), feedback="eps", name="imc")


def imc_fopdt(gain: float, tau_s: float, lambda_s: float, ts_s: float) -> TransferController:
    """Thesis Eq 3.13: ``Q = (τ̂s + 1)/(K̂(λs + 1))`` for a FOPDT model ``K̂e^{-θ̂s}/(τ̂s + 1)``."""
    if gain == 0 or not np.isfinite(gain):
        raise InvalidParameterError(f"gain: expected a finite non-zero model gain, got {gain!r}")
    lam = _check_lambda(lambda_s)
    q = ContinuousTF((tau_s / gain, 1.0 / gain), (lam, 1.0), 0.0)
    return TransferController(TFMatrix.siso(discretise(q, ts_s), ts_s), feedback="eps", name="imc")
