"""Discrete PI control in velocity form, one loop per output–input pair.

``Δu_t = K_c[(e_t − e_{t−1}) + (T_s/T_i) e_t]``, ``e = r − y``, i.e. the transfer
function ``K_c[(1 + T_s/T_i) − z⁻¹]/(1 − z⁻¹)`` (integral action, no windup
logic: the simulator is unconstrained).

Examples
--------
>>> ctl = pi_controller(kc=0.5, ti_s=10.0, ts_s=1.0)
>>> ctl.k[0, 0].num, ctl.k[0, 0].den
(array([ 0.55, -0.5 ]), array([ 1., -1.]))
"""
from __future__ import annotations

import numpy as np

from cpa_stream.errors import InvalidParameterError
from cpa_stream.sim.plant import TFMatrix
from cpa_stream.sim.transfer import DiscreteTF
from cpa_stream.sim.controllers.base import TransferController

__all__ = ["pi_controller"]


def pi_controller(kc, ti_s, ts_s: float, pairing=None) -> TransferController:
    """Decentralised PI controllers.

    Parameters
    ----------
    kc, ti_s : float or sequence of float
        Proportional gain and integral time (seconds, > 0) per loop.
    ts_s : float
        Sample time.
    pairing : sequence of (output, input) index pairs, optional
        Loop ``k`` maps output ``pairing[k][0]`` to input ``pairing[k][1]``;
        default: output ``k`` → input ``k``.

    Returns
    -------
    TransferController with ``feedback="y"``.
    """
    kc = np.atleast_1d(np.asarray(kc, dtype=float))
    ti = np.broadcast_to(np.asarray(ti_s, dtype=float), kc.shape)
    if np.any(ti <= 0) or not np.all(np.isfinite(ti)):
        raise InvalidParameterError(f"ti_s: expected integral times > 0, got {ti.tolist()}")
    n = kc.size
    pairing = [(k, k) for k in range(n)] if pairing is None else [tuple(p) for p in pairing]
    if len(pairing) != n:
        raise InvalidParameterError(f"pairing: expected {n} (output, input) pairs, got {len(pairing)}")
    ny = max(p[0] for p in pairing) + 1
    nu = max(p[1] for p in pairing) + 1
    rows = [[None] * ny for _ in range(nu)]
    for (i, j), g, t in zip(pairing, kc, ti):
        rows[j][i] = DiscreteTF(g * np.array([1.0 + ts_s / t, -1.0]), np.array([1.0, -1.0]), ts_s)
    return TransferController(TFMatrix(tuple(map(tuple, rows)), ts_s), feedback="y", name="pi")
