"""The controller contract: every controller is a linear state-space map once realised.

A controller is a frozen spec; :meth:`realise` turns it, for a given model ``Ĝ``
and a set of held inputs, into :class:`ControllerSS`

    s⁺ = A s + B w,   u_c = C s + D w,   w = [r; y; eps]   (3·n_outputs inputs)

where ``u_c`` is the controller's own output (the dither is added after it,
docs/methods.md#harris-horizon-b). The engine (:mod:`cpa_stream.sim.loop`) knows nothing else about
controllers. Held inputs (docs/methods.md#hold-experiments) get zero rows in ``C`` and ``D``: the input is
frozen at its operating point and the controller must not count on moving it.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from cpa_stream.errors import InvalidParameterError
from cpa_stream.sim.plant import TFMatrix

__all__ = ["ControllerSS", "TransferController", "Feedback"]

Feedback = Literal["y", "eps"]


@dataclass(frozen=True)
class ControllerSS:
    """A realised controller (see module docstring)."""

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray

    @property
    def n_states(self) -> int:
        return self.a.shape[0]


def _check_hold(hold, n_inputs: int) -> tuple[int, ...]:
    hold = tuple(sorted(set(int(j) for j in hold)))
    if any(not 0 <= j < n_inputs for j in hold):
        raise InvalidParameterError(f"hold: expected input indices in 0..{n_inputs - 1}, got {hold}")
    return hold


@dataclass(frozen=True)
class TransferController:
    """``u_c = K(z⁻¹) (r − f)`` with ``f = y`` (classical feedback) or ``f = eps`` (IMC).

    Attributes
    ----------
    k : TFMatrix, shape (n_inputs, n_outputs)
        The controller transfer matrix (for IMC this is ``Q``).
    feedback : {"y", "eps"}
    name : str

    Examples
    --------
    >>> import numpy as np
    >>> from cpa_stream.sim.transfer import DiscreteTF
    >>> c = DiscreteTF(np.array([0.7, -0.47]), np.array([0.33, -0.1, 0, 0, -0.23]))
    >>> ctl = TransferController(TFMatrix.siso(c, 1.0), feedback="y")
    >>> ctl.realise(None).d.shape      # w = [r; y; eps]
    (1, 3)
    """

    k: TFMatrix
    feedback: Feedback = "y"
    name: str = "transfer"

    def __post_init__(self):
        if self.feedback not in ("y", "eps"):
            raise InvalidParameterError(f"feedback: expected 'y' or 'eps', got {self.feedback!r}")

    def realise(self, model: TFMatrix | None, hold=()) -> ControllerSS:
        nu, ny = self.k.shape
        if model is not None and model.shape != (ny, nu):
            raise InvalidParameterError(f"model: controller K is {nu}x{ny}, so the model must be {ny}x{nu}, got {model.shape}")
        k = self.k
        for j in _check_hold(hold, nu):
            for i in range(ny):
                k = k.replace(j, i, None)
        ss = k.to_ss()
        # e = r − f: w = [r; y; eps] → e = [I, −I, 0] w (y feedback) or [I, 0, −I] w
        sel = np.zeros((ny, 3 * ny))
        sel[:, :ny] = np.eye(ny)
        off = ny if self.feedback == "y" else 2 * ny
        sel[:, off : off + ny] = -np.eye(ny)
        return ControllerSS(ss.a, ss.b @ sel, ss.c, ss.d @ sel)
