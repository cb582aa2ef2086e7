"""Measured closed-loop data for the workflow, and the model's prediction error on it.

Conventions (docs/methods.md#mismatch-structure and the simulator's documented ``yhat = Ĝ u``): ``u`` is
the *total* manipulated variable, dither included, and the prediction error is
``eps = y − Ĝ u``. With that ``u`` the identity ``eps = θ u + v`` holds exactly,
so ``eps`` can be recomputed offline for any candidate model without re-running
the plant. (A controller that fed only its own move ``u_c`` into its prediction
would see ``eps = θ u + Ĝ u_d + v`` instead; cpa-stream does not assume that.)

Signals are deviation variables: the means of ``y`` and ``u`` are removed
before filtering, and the first ``warmup`` samples, where the model's unknown
initial state still shows, are left out of every statistic.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cpa_stream.errors import InsufficientDataError, InvalidParameterError, NonFiniteDataError

__all__ = ["WorkflowData", "prediction_error"]


def _block(x, n_ch: int, n: int, name: str) -> np.ndarray | None:
    if x is None:
        return None
    arr = np.asarray(x, dtype=float)
    arr = arr[None] if arr.ndim == 1 else arr
    if arr.shape != (n_ch, n):
        raise InvalidParameterError(f"{name}: expected shape ({n_ch}, {n}), got {np.shape(x)}")
    if not np.isfinite(arr).all():
        raise NonFiniteDataError(f"{name}: {int((~np.isfinite(arr)).sum())} non-finite value(s); the workflow needs gap-free data")
    return arr


@dataclass(frozen=True)
class WorkflowData:
    """Aligned closed-loop signals on one grid.

    Attributes
    ----------
    y : ndarray, shape (n_out, N)
    u : ndarray, shape (n_in, N)
        Total manipulated variable, dither included.
    ud : ndarray, shape (n_in, N) or None
        Input dither.
    rd : ndarray, shape (n_out, N) or None
        Set-point dither.
    eps : ndarray, shape (n_out, N) or None
        Measured prediction error of the running controller (recomputed when None).
    ts_s : float
    t0_s : float
        Time of the first sample.
    """

    y: np.ndarray
    u: np.ndarray
    ud: np.ndarray | None
    rd: np.ndarray | None
    eps: np.ndarray | None
    ts_s: float
    t0_s: float = 0.0

    @classmethod
    def from_arrays(cls, y, u, *, ud=None, rd=None, eps=None, ts_s: float, t0_s: float = 0.0) -> WorkflowData:
        yy = np.asarray(y, dtype=float)
        yy = yy[None] if yy.ndim == 1 else yy
        uu = np.asarray(u, dtype=float)
        uu = uu[None] if uu.ndim == 1 else uu
        if yy.ndim != 2 or uu.ndim != 2 or yy.shape[1] != uu.shape[1]:
            raise InvalidParameterError(f"y, u: expected (n_out, N) and (n_in, N) with the same N, got {np.shape(y)}, {np.shape(u)}")
        ny, n = yy.shape
        nu = uu.shape[0]
        if not (math.isfinite(ts_s) and ts_s > 0):
            raise InvalidParameterError(f"ts_s: expected a sample time > 0, got {ts_s!r}")
        blocks = {k: _block(v, c, n, k) for k, v, c in (("y", yy, ny), ("u", uu, nu), ("ud", ud, nu), ("rd", rd, ny), ("eps", eps, ny))}
        if blocks["ud"] is not None and not np.ptp(blocks["ud"], axis=1).any():
            blocks["ud"] = None  # all zero: no input dither at all
        if blocks["rd"] is not None and not np.ptp(blocks["rd"], axis=1).any():
            blocks["rd"] = None
        if blocks["ud"] is None and blocks["rd"] is None:
            raise InvalidParameterError("ud, rd: the workflow needs an input dither (ud) or a set-point dither (rd); got neither")
        return cls(**blocks, ts_s=float(ts_s), t0_s=float(t0_s))

    @property
    def n(self) -> int:
        return self.y.shape[1]

    @property
    def dither_kind(self) -> str:
        """``"input"`` when an input dither exists (preferred: it gives pairs directly), else ``"setpoint"``."""
        return "input" if self.ud is not None else "setpoint"

    @property
    def dither(self) -> np.ndarray:
        return self.ud if self.ud is not None else self.rd


def prediction_error(model_tf, y: np.ndarray, u: np.ndarray) -> np.ndarray:
    """``eps = y − Ĝ u`` in deviation variables (means removed), filtered from the first sample.

    Examples
    --------
    >>> import numpy as np
    >>> from cpa_stream.sim.plant import TFMatrix
    >>> from cpa_stream.sim.transfer import DiscreteTF
    >>> g = TFMatrix.siso(DiscreteTF(np.r_[0, 0.5], np.r_[1.0]), 1.0)
    >>> u = np.random.default_rng(0).standard_normal((1, 50))
    >>> y = 0.5 * np.r_[0.0, u[0, :-1]][None]
    >>> bool(np.allclose(prediction_error(g, y, u)[0, 1:], 0.0, atol=0.05))
    True
    """
    yd = y - y.mean(axis=1, keepdims=True)
    ud = u - u.mean(axis=1, keepdims=True)
    return yd - model_tf.apply(ud)


def check_split(n: int, warmup: int, holdout: float, need: int) -> tuple[int, int]:
    """``(start, split)`` of the estimation segment ``[start, split)``; the rest is held out."""
    if not 0 <= holdout < 0.9:
        raise InvalidParameterError(f"holdout: expected a fraction in [0, 0.9), got {holdout!r}")
    split = n - int(round(holdout * (n - warmup)))
    if split - warmup < need:
        raise InsufficientDataError(
            f"data: {n} samples, {warmup} warm-up and {n - split} held out leave {split - warmup} for estimation, "
            f"but {need} are needed"
        )
    return warmup, split
