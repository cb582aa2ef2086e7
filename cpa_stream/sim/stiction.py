"""Choudhury's two-parameter data-driven valve stiction model (S, J).

Choudhury, Thornhill & Shah, "Modelling valve stiction", Control Engineering
Practice 13 (2005) 641–658. ``S`` is the dead band plus stick band and ``J`` the
slip jump, both in the units of the controller output (% of valve travel for a
valve). The valve sticks when its input stops or reverses; it moves again once
the input has travelled ``S`` from the sticking point after a reversal, or ``J``
when it keeps the direction it had before it stopped. A moving valve follows its
input ``x`` as ``x − d (S − J)/2`` with ``d`` the direction of travel, so every
slip is a jump of ``J`` and ``S = J = 0`` is a linear valve.

:class:`ChoudhuryValve` plugs into the closed-loop simulator
(``simulate(..., valve=ChoudhuryValve(s, j))``, see :mod:`cpa_stream.sim.loop`);
:func:`apply_stiction` runs a recorded controller output through it open loop.

Examples
--------
>>> import numpy as np
>>> op = 10 * np.sin(2 * np.pi * np.arange(400) / 100)
>>> mv = apply_stiction(op, s=4.0, j=1.0)
>>> float(mv[100:].max()), float(mv[100:].min())     # ±(10 − (S − J)/2)
(8.5, -8.5)
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal

from cpa_stream.errors import InvalidParameterError
from cpa_stream.sim.controllers import pi_controller
from cpa_stream.sim.loop import ClosedLoop, run_signals
from cpa_stream.sim.plant import DisturbanceModel, TFMatrix
from cpa_stream.sim.transfer import ContinuousTF, fopdt

__all__ = ["ChoudhuryValve", "ValveState", "apply_stiction", "pi_fopdt_loop", "pi_level_loop", "simulate_valve_loop"]


class ValveState:
    """Per-sample state of a batch of sticky valves (one per element of ``u``).

    Call it with the controller output of one sample, shape ``(reps, n_inputs)``
    (or any fixed shape); it returns the valve positions of that sample. ``s`` and
    ``j`` may be arrays that broadcast against it (one valve per candidate, as the
    stiction-size fit runs them). ``direction`` = ±1 starts the valves moving that
    way instead of stuck at the first input.
    """

    def __init__(self, s, j, direction: float = 0.0):
        self.s, self.j = np.asarray(s, dtype=float), np.asarray(j, dtype=float)
        self._direction = float(direction)
        self._x_prev = None

    def _start(self, x: np.ndarray) -> None:
        shape = np.broadcast_shapes(x.shape, self.s.shape, self.j.shape)
        x = np.broadcast_to(x, shape)
        self._x_prev = x.copy()
        self.position = x - self._direction * (self.s - self.j) / 2.0
        self._stuck = np.full(shape, self._direction == 0)
        self._x_ss = x.copy()
        self._d_stop = np.zeros(shape)
        self._d_move = np.full(shape, self._direction)

    def __call__(self, u) -> np.ndarray:
        x = np.asarray(u, dtype=float)
        if self._x_prev is None:
            self._start(x)
            return self.position.copy()
        d = np.sign(x - self._x_prev)
        # a moving valve that stops or reverses sticks where its input was
        stop = ~self._stuck & ((d == 0) | (d != self._d_move))
        self._x_ss = np.where(stop, self._x_prev, self._x_ss)
        self._d_stop = np.where(stop, self._d_move, self._d_stop)
        stuck = self._stuck | stop
        delta = x - self._x_ss
        ddir = np.sign(delta)
        same = (ddir == self._d_stop) & (self._d_stop != 0)
        slip = stuck & (np.abs(delta) > np.where(same, self.j, self.s))
        go = ~stuck | slip
        direction = np.where(slip, ddir, d)
        self.position = np.where(go, x - direction * (self.s - self.j) / 2.0, self.position)
        self._d_move = np.where(go, direction, self._d_move)
        self._stuck = stuck & ~slip
        self._x_prev = x.copy()
        return self.position.copy()


@dataclass(frozen=True)
class ChoudhuryValve:
    """A sticky valve for :func:`cpa_stream.sim.loop.simulate` (``valve=`` argument).

    Attributes
    ----------
    s : float
        Dead band plus stick band (controller-output units, >= 0).
    j : float
        Slip jump (>= 0).

    Examples
    --------
    >>> import numpy as np
    >>> step = ChoudhuryValve(s=2.0, j=0.5).start(1, 1)
    >>> [float(step(np.array([[x]]))[0, 0]) for x in (0.0, 1.0, 2.5, 3.0)]
    [0.0, 0.0, 1.75, 2.25]
    """

    s: float
    j: float

    def __post_init__(self):
        for name in ("s", "j"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise InvalidParameterError(f"{name}: expected a finite value >= 0, got {v!r}")

    def start(self, reps: int, n_inputs: int) -> ValveState:
        """A fresh per-sample valve state for ``(reps, n_inputs)`` controller outputs."""
        return ValveState(self.s, self.j)


def apply_stiction(op, s: float, j: float, axis: int = -1) -> np.ndarray:
    """Run controller outputs through the (S, J) valve model, batched over other axes.

    Parameters
    ----------
    op : array_like
        Controller output; time along ``axis``.
    s, j : float
        See :class:`ChoudhuryValve`.

    Returns
    -------
    ndarray, like ``op``: the valve positions (the valve starts at ``op[0]``, stuck).
    """
    valve = ChoudhuryValve(s, j).start(1, 1)
    x = np.moveaxis(np.asarray(op, dtype=float), axis, 0)
    out = np.empty_like(x)
    for t in range(x.shape[0]):
        out[t] = valve(x[t])
    return np.moveaxis(out, 0, axis)


def pi_fopdt_loop(gain: float = 1.0, tau_s: float = 10.0, dead_time_s: float = 2.0, *, kc: float = 0.6,
                  ti_s: float = 10.0, ts_s: float = 1.0, noise_variance: float = 0.01,
                  disturbance_tau_s: float = 5.0):
    """A SISO PI loop on a FOPDT plant ``K e^{−θs}/(τs+1)`` with a first-order noise disturbance.

    The test bed for the diagnostics: add ``valve=ChoudhuryValve(s, j)`` to
    :func:`~cpa_stream.sim.loop.simulate` for a sticky valve with known S and J.

    Examples
    --------
    >>> from cpa_stream.sim.loop import simulate
    >>> res = simulate(pi_fopdt_loop(), 500, seed=0, valve=ChoudhuryValve(3.0, 1.0))
    >>> res.u.shape, res.y.shape
    ((1, 500), (1, 500))
    """
    plant = TFMatrix.from_continuous([[fopdt(gain, tau_s, dead_time_s)]], ts_s, ("y",), ("u",))
    dist = DisturbanceModel.diagonal([fopdt(1.0, disturbance_tau_s)], noise_variance, ts_s, ("y",))
    return ClosedLoop(plant, plant, pi_controller(kc, ti_s, ts_s), dist)


def pi_level_loop(gain: float = 0.1, dead_time_s: float = 2.0, *, kc: float = 1.0, ti_s: float = 40.0,
                  ts_s: float = 1.0, noise_variance: float = 0.01, disturbance_tau_s: float = 5.0):
    """A SISO PI loop on an integrating plant ``K e^{−θs}/s`` (a level): the integrating twin of
    :func:`pi_fopdt_loop`. The default tuning is SIMC's for ``τ_c = 8 s``: ``K_c = 1/(K(τ_c + θ))``,
    ``T_i = 4(τ_c + θ)``.

    Examples
    --------
    >>> from cpa_stream.sim.loop import closed_loop_radius
    >>> closed_loop_radius(pi_level_loop()) < 1
    True
    """
    plant = TFMatrix.from_continuous([[ContinuousTF((gain,), (1.0, 0.0), dead_time_s)]], ts_s, ("y",), ("u",))
    # PI feeds back y, not a model's prediction: the model is zero, since an integrating Ĝ run open loop
    # (ŷ = Ĝu) would put a mode on the unit circle into a loop that is itself stable
    none = TFMatrix.from_continuous([[ContinuousTF((0.0,), (1.0,))]], ts_s, ("y",), ("u",))
    dist = DisturbanceModel.diagonal([fopdt(1.0, disturbance_tau_s)], noise_variance, ts_s, ("y",))
    return ClosedLoop(plant, none, pi_controller(kc, ti_s, ts_s), dist)


def simulate_valve_loop(s: float = 0.0, j: float = 0.0, n_samples: int = 2000, *, reps: int = 1, seed=None,
                        loop=None, noise_std: float = 0.05, walk_std: float = 0.02, sine_amplitude: float = 0.0,
                        sine_period_samples: float = 100.0, setpoint: float = 1.0,
                        burn_in: int = 500) -> dict[str, np.ndarray]:
    """A PI loop with a (S, J) valve, coloured noise, a random-walk load and an optional sinusoidal load.

    The disturbance at the output is ``AR(1, 0.8)`` noise of standard deviation
    ``noise_std`` plus a random walk with steps of ``walk_std`` (a drifting load
    keeps the integrator, hence a sticky valve, moving) plus
    ``sine_amplitude · sin(2πt/sine_period_samples + φ)`` with a random phase (the
    classic external oscillation). The set-point is 0 for 50 samples, then
    ``setpoint``; ``burn_in`` samples are dropped.

    Returns
    -------
    dict with ``"pv"``, ``"op"``, ``"mv"`` (valve position), ``"sp"``, each
    ``(reps, n_samples)``.

    Examples
    --------
    >>> out = simulate_valve_loop(3.0, 1.0, 1000, reps=2, seed=0)
    >>> out["pv"].shape, bool((np.diff(out["mv"], axis=1) == 0).mean() > 0.5)
    ((2, 1000), True)
    """
    loop = pi_fopdt_loop() if loop is None else loop
    rng = np.random.default_rng(seed)
    n = int(n_samples) + int(burn_in)
    e = rng.standard_normal((reps, 1, n))
    v = signal.lfilter([1.0], [1.0, -0.8], e, axis=-1) * noise_std * np.sqrt(1 - 0.64)
    v += np.cumsum(rng.standard_normal((reps, 1, n)), axis=-1) * walk_std
    if sine_amplitude:
        phase = rng.uniform(0, 2 * np.pi, (reps, 1, 1))
        v += sine_amplitude * np.sin(2 * np.pi * np.arange(n) / sine_period_samples + phase)
    r = np.zeros_like(v)
    r[..., 50:] = setpoint
    out = run_signals(loop, v, r, np.zeros_like(v), valve=ChoudhuryValve(s, j))
    keep = slice(int(burn_in), None)
    return {"pv": out["y"][:, 0, keep], "op": out["u"][:, 0, keep], "mv": out["mv"][:, 0, keep],
            "sp": r[:, 0, keep]}
