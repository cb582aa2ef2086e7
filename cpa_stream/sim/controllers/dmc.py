"""Unconstrained dynamic matrix control (SISO and MIMO), realised as a linear controller.

At each sample the controller predicts ``y`` over ``P`` samples from its *own*
past moves (a copy of ``Ĝ`` driven by ``u_c``, never by the input dither: the
dither enters the plant, not the optimiser's prediction — reference D), adds the
current prediction error ``eps = y − Ĝu`` as a constant bias, and applies the
first of ``M`` moves minimising ``‖r − ŷ‖²`` with the diagonal of ``AᵀA`` scaled by
``move_suppression`` (thesis: 1.01):

    Δu = K_1 (r − free − eps),   K = (AᵀA ∘ diag-scaling)⁻¹ Aᵀ,  A the dynamic matrix.

Because ``eps`` uses the *total* input ``u`` while the free response uses ``u_c``,
the loop has exactly the IMC structure (docs/methods.md#mismatch-structure) with respect to the dither:
with a perfect model ``eps = v`` and the controller does not react to ``u_d``.
The free response is computed exactly from the model state (no truncated step
model). Held inputs (docs/methods.md#hold-experiments) are removed from the dynamic matrix.

Examples
--------
>>> from cpa_stream.sim.plant import TFMatrix
>>> from cpa_stream.sim.transfer import fopdt
>>> g = TFMatrix.from_continuous([[fopdt(1.0, 5.0, 2.0)]], ts_s=1.0)
>>> DMCController(20, 2).realise(g).c.shape      # states: model copy (3) + last move
(1, 4)
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cpa_stream.errors import InvalidParameterError
from cpa_stream.sim.plant import TFMatrix
from cpa_stream.sim.controllers.base import ControllerSS, _check_hold

__all__ = ["DMCController"]


@dataclass(frozen=True)
class DMCController:
    """Unconstrained DMC spec.

    Attributes
    ----------
    prediction_horizon : int
        ``P`` samples.
    control_horizon : int
        ``M ≤ P`` moves.
    move_suppression : float
        Factor (≥ 1) multiplying the diagonal of ``AᵀA``.
    """

    prediction_horizon: int = 50
    control_horizon: int = 3
    move_suppression: float = 1.01
    name: str = "dmc"

    def __post_init__(self):
        p, m = self.prediction_horizon, self.control_horizon
        if int(p) != p or int(m) != m or not 1 <= m <= p:
            raise InvalidParameterError(f"control_horizon, prediction_horizon: expected integers 1 <= M <= P, got M={m!r}, P={p!r}")
        if not (np.isfinite(self.move_suppression) and self.move_suppression >= 1.0):
            raise InvalidParameterError(f"move_suppression: expected a factor >= 1, got {self.move_suppression!r}")

    def _predictors(self, ss):
        """Free-response maps ``O`` (P·ny × nx), ``S`` (P·ny × nu) and step coefficients."""
        p = self.prediction_horizon
        ny, nu = ss.c.shape[0], ss.b.shape[1]
        obs, steps = np.zeros((p, ny, ss.n_states)), np.zeros((p + 1, ny, nu))
        ca = ss.c.copy()
        for i in range(1, p + 1):
            steps[i] = steps[i - 1] + ca @ ss.b
            ca = ca @ ss.a
            obs[i - 1] = ca
        return obs.reshape(p * ny, -1), steps

    def _gain(self, steps: np.ndarray, free_inputs: np.ndarray) -> np.ndarray:
        """First-move gain ``K_1`` (nu × P·ny), zero rows for held inputs."""
        p, m = self.prediction_horizon, self.control_horizon
        _, ny, nu = steps.shape
        dyn = np.zeros((p, ny, m, nu))
        for l in range(m):
            dyn[l:, :, l, :] = steps[1 : p - l + 1]
        dyn = dyn[:, :, :, free_inputs].reshape(p * ny, m * free_inputs.size)
        h = dyn.T @ dyn
        h[np.diag_indices_from(h)] *= self.move_suppression
        k = np.linalg.solve(h, dyn.T)
        k1 = np.zeros((nu, p * ny))
        k1[free_inputs] = k[: free_inputs.size]
        return k1

    def realise(self, model: TFMatrix, hold=()) -> ControllerSS:
        if model is None:
            raise InvalidParameterError("model: DMC needs the controller's process model Ĝ, got None")
        ss = model.to_ss()
        if np.any(ss.d):
            raise InvalidParameterError("model: DMC needs a strictly proper model (every b_ij >= 1, the ZOH sample counted)")
        ny, nu = model.shape
        held = _check_hold(hold, nu)
        free = np.array([j for j in range(nu) if j not in held], dtype=int)
        obs, steps = self._predictors(ss)
        k1 = self._gain(steps, free)
        g_r = k1 @ np.tile(np.eye(ny), (self.prediction_horizon, 1))
        s_stack = steps[1:].reshape(self.prediction_horizon * ny, nu)
        # state [x̂; u_prev]; u_c = u_prev + K1(r − O x̂ − S u_prev − eps)
        c = np.hstack([-k1 @ obs, np.eye(nu) - k1 @ s_stack])
        d = np.hstack([g_r, np.zeros((nu, ny)), -g_r])
        c[list(held)], d[list(held)] = 0.0, 0.0   # held inputs stay at the operating point
        nx = ss.n_states
        a0 = np.zeros((nx + nu, nx + nu))
        a0[:nx, :nx] = ss.a
        feed = np.vstack([ss.b, np.eye(nu)])
        return ControllerSS(a0 + feed @ c, feed @ d, c, d)
