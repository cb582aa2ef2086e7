"""The frozen result of a closed-loop simulation run."""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from cpa_stream.sim.plant import TFMatrix

__all__ = ["SimulationResult"]

_SIGNALS = ("r", "rd", "ud", "u", "y", "yhat", "eps", "v", "a")


@dataclass(frozen=True)
class SimulationResult:
    """Signals of one or many closed-loop runs, burn-in removed.

    Arrays are ``(n_channels, N)`` for a single run or ``(reps, n_channels, N)``
    for replicate runs. Channels: ``r, rd, y, yhat, eps, v`` per output;
    ``u, ud`` per input; ``a`` per disturbance innovation.

    Attributes
    ----------
    r : set-point including the set-point dither ``rd``
    rd, ud : set-point and input dither
    u : plant input, dither included (``u = u_c + ud``)
    y : plant output ``G u + v``
    yhat : model prediction ``Ĝ u`` — driven by the *total* input, dither included,
        so ``eps = y − yhat = θu + v`` and the structure of docs/methods.md#mismatch-structure holds
    eps : prediction error ``y − yhat``
    v, a : the disturbance and the white innovations that drove it
    ts_s : sample time (plant seconds)
    output_names, input_names : channel names
    plant, model : the true plant ``G`` and the controller's model ``Ĝ``
    controller : str, controller name
    held_inputs : names of inputs held at their operating point (docs/methods.md#hold-experiments)
    burn_in_samples : samples simulated and discarded before ``t = 0``
    seed : the seed given (None: fresh entropy)
    scenario : scenario name ("" when run directly)
    """

    r: np.ndarray
    rd: np.ndarray
    ud: np.ndarray
    u: np.ndarray
    y: np.ndarray
    yhat: np.ndarray
    eps: np.ndarray
    v: np.ndarray
    a: np.ndarray
    ts_s: float
    output_names: tuple[str, ...]
    input_names: tuple[str, ...]
    plant: TFMatrix
    model: TFMatrix
    controller: str = ""
    held_inputs: tuple[str, ...] = ()
    burn_in_samples: int = 0
    seed: int | None = None
    scenario: str = ""

    @property
    def n_samples(self) -> int:
        return self.y.shape[-1]

    @property
    def reps(self) -> int | None:
        """Number of replicate runs (None for a single run)."""
        return self.y.shape[0] if self.y.ndim == 3 else None

    @property
    def t_s(self) -> np.ndarray:
        """Plant time of each sample, seconds from the end of burn-in."""
        return np.arange(self.n_samples) * self.ts_s

    def replicate(self, k: int) -> SimulationResult:
        """Replicate ``k`` as a single-run result."""
        if self.reps is None:
            raise IndexError("replicate: this result holds a single run")
        return replace(self, **{s: getattr(self, s)[k] for s in _SIGNALS})

    def signals(self) -> dict[str, np.ndarray]:
        """``{signal: array}`` for the signal names of docs/formats.md#signals-and-topics (plus ``v`` and ``a``)."""
        return {s: getattr(self, s) for s in _SIGNALS}
