"""The closed-loop engine: plant ``G``, model ``Ĝ``, controller, disturbance, dither.

Signal flow (docs/methods.md#conventions-and-signals, docs/methods.md#mismatch-structure)::

    y    = G u + v,          v = G_d a
    yhat = Ĝ u               (total input, dither included)
    eps  = y − yhat
    u_c  = controller(r, y, eps)       r = setpoint + rd
    u    = u_c + ud                    (held inputs: u_j = 0, ud_j = 0)

Every controller is linear once realised (:mod:`.controllers.base`), so the whole
loop is one LTI system ``z⁺ = A z + B e`` driven by ``e = [r; v; ud]``. The engine
checks its spectral radius (an unstable loop raises
:class:`~cpa_stream.errors.UnstableModelError` instead of returning overflow),
then either

* steps the state through time vectorised over replicates (``(reps, n_z)``
  matrix products per sample; any controller, MIMO, held inputs), or
* for a SISO transfer-function controller, filters whole ``(reps, N)`` blocks with
  :func:`scipy.signal.lfilter` through the closed-loop transfer functions
  (``method="filter"``; the fast path the Monte Carlo validation uses). "auto"
  takes it for classical ``y``-feedback loops (Harris example, PI), where it
  agrees with stepping to ~1e-15. For IMC the closed-loop polynomial contains
  ``θ = G − Ĝ`` with clustered poles and is ill-conditioned (reference C: 6e-7
  absolute difference), so "auto" steps; ``method="filter"`` forces it (and
  still steps if the closed-loop polynomial's computed roots leave the unit
  circle, which the state-space check says is a conditioning artefact).

Both start from rest (deviation variables: the operating point is 0) and the
first ``burn_in`` samples are discarded.

A nonlinear ``valve`` (e.g. :class:`~cpa_stream.sim.stiction.ChoudhuryValve`) may sit
between the controller output ``u`` and the plant: the plant is then driven by the
valve position ``mv = valve(u)`` while ``u`` (the OP) is what is recorded and what
the model ``Ĝ`` sees; the engine steps plant, model and controller states
separately (``run_signals`` also returns ``"mv"``). Without a valve nothing changes.

Examples
--------
>>> from cpa_stream.sim.scenarios import get_scenario
>>> res = get_scenario("harris-example").simulate(n_samples=200, seed=1, reps=3)
>>> res.y.shape
(3, 1, 200)
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, Protocol

import numpy as np
from scipy import linalg, signal

from cpa_stream.errors import InvalidParameterError, UnstableModelError
from cpa_stream.sim.controllers.base import ControllerSS, TransferController
from cpa_stream.sim.dither import DitherSpec
from cpa_stream.sim.plant import DisturbanceModel, TFMatrix
from cpa_stream.sim.results import SimulationResult

__all__ = ["ClosedLoop", "Controller", "Valve", "simulate", "run_signals", "closed_loop_radius"]

Method = Literal["auto", "step", "filter"]


class Controller(Protocol):
    name: str

    def realise(self, model: TFMatrix, hold=()) -> ControllerSS: ...


class Valve(Protocol):
    """Between controller output and plant input: ``start(reps, n_inputs)`` returns a
    per-sample map from ``u`` of shape ``(reps, n_inputs)`` to the valve positions."""

    def start(self, reps: int, n_inputs: int): ...


@dataclass(frozen=True)
class ClosedLoop:
    """Everything that defines a closed loop (no run settings).

    Attributes
    ----------
    plant, model : TFMatrix, shape (n_outputs, n_inputs)
        True process ``G`` and the controller's model ``Ĝ`` (strictly proper).
    controller : Controller
    disturbance : DisturbanceModel, n_outputs rows
    setpoint_dither, input_dither : DitherSpec or None
    """

    plant: TFMatrix
    model: TFMatrix
    controller: Controller
    disturbance: DisturbanceModel
    setpoint_dither: DitherSpec | None = None
    input_dither: DitherSpec | None = None

    def __post_init__(self):
        if self.plant.shape != self.model.shape:
            raise InvalidParameterError(f"model: expected the plant's shape {self.plant.shape}, got {self.model.shape}")
        if not math.isclose(self.plant.ts_s, self.model.ts_s):
            raise InvalidParameterError(f"model: sample time {self.model.ts_s} s differs from the plant's {self.plant.ts_s} s")
        if self.disturbance.filters.shape[0] != self.plant.shape[0]:
            raise InvalidParameterError(
                f"disturbance: expected {self.plant.shape[0]} output rows, got {self.disturbance.filters.shape[0]}"
            )
        for what, g in (("plant", self.plant), ("model", self.model)):
            if not g.is_strictly_proper():
                raise InvalidParameterError(f"{what}: every element must be strictly proper (b >= 1 samples, the ZOH sample counted), got delays {g.delay_samples().tolist()}")

    @property
    def ts_s(self) -> float:
        return self.plant.ts_s

    def hold_indices(self, hold) -> tuple[int, ...]:
        """Input indices for names or indices in ``hold``."""
        names = self.plant.input_names
        out = []
        for h in hold:
            if isinstance(h, str):
                if h not in names:
                    raise InvalidParameterError(f"hold: unknown input {h!r}; inputs are {list(names)}")
                out.append(names.index(h))
            else:
                out.append(int(h))
        return tuple(sorted(set(out)))

    def simulate(self, n_samples: int, **kwargs) -> SimulationResult:
        """Shortcut for :func:`simulate`."""
        return simulate(self, n_samples, **kwargs)


@dataclass(frozen=True)
class _Realised:
    a: np.ndarray      # closed-loop state matrix
    b: np.ndarray      # exogenous input matrix, e = [r; v; ud]
    c: np.ndarray      # outputs [y; yhat; u]
    d: np.ndarray
    radius: float


def _realise(loop: ClosedLoop, hold: tuple[int, ...]) -> _Realised:
    ny, nu = loop.plant.shape
    p, m = loop.plant.to_ss(), loop.model.to_ss()
    k = loop.controller.realise(loop.model, hold)
    npx, nmx, nk = p.n_states, m.n_states, k.n_states
    nz = npx + nmx + nk
    cp = np.hstack([p.c, np.zeros((ny, nmx + nk))])
    cm = np.hstack([np.zeros((ny, npx)), m.c, np.zeros((ny, nk))])
    wz = np.vstack([np.zeros((ny, nz)), cp, cp - cm])          # w = [r; y; eps]
    we = np.zeros((3 * ny, 2 * ny + nu))
    we[:ny, :ny] = np.eye(ny)
    we[ny:2 * ny, ny:2 * ny] = np.eye(ny)
    we[2 * ny:, ny:2 * ny] = np.eye(ny)
    uz = np.hstack([np.zeros((nu, npx + nmx)), k.c]) + k.d @ wz
    ue = k.d @ we
    ue[:, 2 * ny:] += np.eye(nu)
    feed_u = np.vstack([p.b, m.b, np.zeros((nk, nu))])
    feed_w = np.vstack([np.zeros((npx + nmx, 3 * ny)), k.b])
    a = linalg.block_diag(p.a, m.a, k.a) + feed_u @ uz + feed_w @ wz
    b = feed_u @ ue + feed_w @ we
    y_e = np.zeros((ny, 2 * ny + nu))
    y_e[:, ny:2 * ny] = np.eye(ny)                              # y = C x + v
    c = np.vstack([cp, cm, uz])                                 # outputs [y; yhat; u]
    d = np.vstack([y_e, np.zeros((ny, 2 * ny + nu)), ue])
    radius = float(np.max(np.abs(np.linalg.eigvals(a)))) if nz else 0.0
    return _Realised(a, b, c, d, radius)


def closed_loop_radius(loop: ClosedLoop, hold=()) -> float:
    """Spectral radius of the closed-loop state matrix (< 1: stable)."""
    return _realise(loop, loop.hold_indices(hold)).radius


def _step(real: _Realised, exo: np.ndarray) -> np.ndarray:
    """Outputs ``(N, reps, 2ny+nu)`` from exogenous ``(N, reps, ne)``, state from rest."""
    n, reps, _ = exo.shape
    at, bt, ct, dt = real.a.T.copy(), real.b.T.copy(), real.c.T.copy(), real.d.T.copy()
    z = np.zeros((reps, real.a.shape[0]))
    out = np.empty((n, reps, real.c.shape[0]))
    for t in range(n):
        out[t] = z @ ct + exo[t] @ dt
        z = z @ at + exo[t] @ bt
    return out


def _filter_siso(loop: ClosedLoop, r, v, ud):
    """SISO transfer-function controller: closed-loop transfer functions + lfilter."""
    g, gm, k = loop.plant[0, 0], loop.model[0, 0], loop.controller.k[0, 0]
    if k is None:
        k_num, k_den = np.zeros(1), np.ones(1)
    else:
        k_num, k_den = k.num, k.den
    path = g if loop.controller.feedback == "y" else (g - gm)  # what the feedback "sees" of u
    p_num, p_den = (np.zeros(1), np.ones(1)) if path is None else (path.num, path.den)
    n = max(len(k_den) + len(p_den), len(k_num) + len(p_num)) - 1
    den = np.pad(np.convolve(k_den, p_den), (0, n - len(k_den) - len(p_den) + 1))
    den = den + np.pad(np.convolve(k_num, p_num), (0, n - len(k_num) - len(p_num) + 1))
    if den.size > 1 and np.max(np.abs(np.roots(den))) >= 1.0:
        return None  # polynomial form too ill-conditioned for this loop: step instead
    # u_c (1 + K P) = K (r − v) − K P ud
    uc = signal.lfilter(np.convolve(k_num, p_den), den, r - v, axis=-1)
    uc -= signal.lfilter(np.convolve(k_num, p_num), den, ud, axis=-1)
    u = uc + ud
    y = g.filter(u, axis=-1) + v
    yhat = gm.filter(u, axis=-1)
    return y, yhat, u


def _step_valve(loop: ClosedLoop, hold: tuple[int, ...], r, v, ud, valve: Valve):
    """Step plant, model and controller states apart, the plant fed through ``valve``."""
    p, m = loop.plant.to_ss(), loop.model.to_ss()
    k = loop.controller.realise(loop.model, hold)
    reps, ny, n = v.shape
    nu = ud.shape[1]
    xp, xm, s = np.zeros((reps, p.n_states)), np.zeros((reps, m.n_states)), np.zeros((reps, k.n_states))
    step = valve.start(reps, nu)
    y, yhat = np.empty((reps, ny, n)), np.empty((reps, ny, n))
    u, mv = np.empty((reps, nu, n)), np.empty((reps, nu, n))
    for t in range(n):   # plant and model strictly proper: no direct feed-through to resolve
        y[:, :, t] = xp @ p.c.T + v[:, :, t]
        yhat[:, :, t] = xm @ m.c.T
        w = np.concatenate([r[:, :, t], y[:, :, t], y[:, :, t] - yhat[:, :, t]], axis=1)
        u[:, :, t] = s @ k.c.T + w @ k.d.T + ud[:, :, t]
        mv[:, :, t] = step(u[:, :, t])
        xp = xp @ p.a.T + mv[:, :, t] @ p.b.T
        xm = xm @ m.a.T + u[:, :, t] @ m.b.T
        s = s @ k.a.T + w @ k.b.T
    return {"y": y, "yhat": yhat, "eps": y - yhat, "u": u, "mv": mv}


def run_signals(loop: ClosedLoop, v: np.ndarray, r: np.ndarray, ud: np.ndarray, hold=(), method: Method = "auto",
                valve: Valve | None = None) -> dict:
    """Deterministic core: given ``v (reps, ny, N)``, ``r (reps, ny, N)``, ``ud (reps, nu, N)``.

    Returns ``{"y", "yhat", "eps", "u"}`` over all ``N`` samples (nothing discarded).
    ``ud`` of held inputs must already be zero. With a ``valve`` (see :class:`Valve`)
    the states are stepped whatever ``method`` says and ``"mv"``, the valve
    positions that drove the plant, is returned too.
    """
    ny, nu = loop.plant.shape
    v, r, ud = (np.asarray(x, dtype=float) for x in (v, r, ud))
    if v.ndim != 3 or v.shape[1] != ny or r.shape != v.shape or ud.shape != (v.shape[0], nu, v.shape[2]):
        raise InvalidParameterError(
            f"v, r, ud: expected shapes (reps, {ny}, N), (reps, {ny}, N), (reps, {nu}, N), got {v.shape}, {r.shape}, {ud.shape}"
        )
    hold = loop.hold_indices(hold)
    real = _realise(loop, hold)
    if not real.radius < 1.0:
        raise UnstableModelError(
            f"closed loop: spectral radius {real.radius:.6g} >= 1 with controller {loop.controller.name!r}"
            f"{' and held inputs ' + str(hold) if hold else ''}; the loop is unstable"
        )
    siso_tf = (ny, nu) == (1, 1) and isinstance(loop.controller, TransferController) and not hold
    if method not in ("auto", "step", "filter"):
        raise InvalidParameterError(f"method: expected 'auto', 'step' or 'filter', got {method!r}")
    if method == "filter" and not siso_tf:
        raise InvalidParameterError("method: 'filter' needs a SISO loop with a transfer-function controller and no held inputs")
    if valve is not None:
        return _step_valve(loop, hold, r, v, ud, valve)
    filtered = None
    if method == "filter" or (method == "auto" and siso_tf and loop.controller.feedback == "y"):
        filtered = _filter_siso(loop, r, v, ud)   # None: polynomial form ill-conditioned, step instead
    if filtered is not None:
        y, yhat, u = filtered
    else:
        exo = np.concatenate([r, v, ud], axis=1).transpose(2, 0, 1).copy()
        out = _step(real, exo).transpose(1, 2, 0)
        y, yhat, u = out[:, :ny], out[:, ny:2 * ny], out[:, 2 * ny:]
    return {"y": y, "yhat": yhat, "eps": y - yhat, "u": u}


def _auto_burn_in(radius: float) -> int:
    """Samples for the slowest closed-loop mode to decay to 1e-10 (50 ≤ … ≤ 20 000)."""
    if radius <= 0:
        return 50
    if radius >= 1.0:                                    # a mode on the unit circle (an integrator) never decays
        return 20_000
    return int(min(max(math.ceil(math.log(1e-10) / math.log(radius)), 50), 20_000))


def _setpoint_block(setpoint, ny: int, n: int, burn: int) -> np.ndarray:
    r = np.zeros((ny, burn + n))
    if setpoint is not None:
        sp = np.asarray(setpoint, dtype=float)
        if sp.ndim == 1 and sp.size == ny:
            sp = sp[:, None]
        try:
            r[:, burn:] = np.broadcast_to(sp, (ny, n))
        except ValueError:
            raise InvalidParameterError(f"setpoint: expected an array broadcastable to ({ny}, {n}), got shape {sp.shape}") from None
    return r


def simulate(
    loop: ClosedLoop,
    n_samples: int,
    *,
    reps: int | None = None,
    seed=None,
    burn_in: int | Literal["auto"] = "auto",
    setpoint=None,
    hold=(),
    method: Method = "auto",
    scenario: str = "",
    valve: Valve | None = None,
) -> SimulationResult:
    """Simulate ``loop`` for ``n_samples`` kept samples.

    Parameters
    ----------
    loop : ClosedLoop
    n_samples : int
        Samples returned (after burn-in).
    reps : int, optional
        Replicate runs simulated together; ``None`` returns 2-D arrays.
    seed : int, SeedSequence or Generator, optional
        Passed to :func:`numpy.random.default_rng`. Draw order: innovations ``a``,
        set-point dither, input dither, each as one ``(reps, n, burn_in + N)`` block.
    burn_in : int or "auto"
        Discarded start-up samples; "auto": until the slowest closed-loop mode has
        decayed to 1e-10.
    setpoint : array_like, optional
        Base set-point, broadcastable to ``(n_outputs, n_samples)`` (0 in burn-in).
    hold : sequence of str or int
        Inputs held at their operating point for the whole run, dither zeroed (docs/methods.md#hold-experiments).
    method : {"auto", "step", "filter"}
    scenario : str
        Recorded in the result.
    valve : Valve, optional
        A nonlinear valve between controller output and plant input (e.g.
        :class:`~cpa_stream.sim.stiction.ChoudhuryValve`); ``u`` in the result is
        the controller output (OP). The burn-in is the linear loop's.

    Returns
    -------
    SimulationResult
    """
    if int(n_samples) != n_samples or n_samples < 1:
        raise InvalidParameterError(f"n_samples: expected an integer >= 1, got {n_samples!r}")
    if reps is not None and (int(reps) != reps or reps < 1):
        raise InvalidParameterError(f"reps: expected None or an integer >= 1, got {reps!r}")
    ny, nu = loop.plant.shape
    held = loop.hold_indices(hold)
    burn = _auto_burn_in(closed_loop_radius(loop, held)) if burn_in == "auto" else int(burn_in)
    if burn < 0:
        raise InvalidParameterError(f"burn_in: expected 'auto' or an integer >= 0, got {burn_in!r}")
    n_tot, lead = burn + int(n_samples), (1 if reps is None else int(reps),)
    rng = np.random.default_rng(seed)
    a = loop.disturbance.innovations(rng, lead, n_tot)
    v = loop.disturbance.apply(a)
    zero_y, zero_u = np.zeros(lead + (ny, n_tot)), np.zeros(lead + (nu, n_tot))
    rd = loop.setpoint_dither.generate(rng, zero_y.shape) if loop.setpoint_dither else zero_y
    ud = loop.input_dither.generate(rng, zero_u.shape) if loop.input_dither else zero_u
    ud[:, list(held), :] = 0.0
    r = _setpoint_block(setpoint, ny, int(n_samples), burn) + rd
    out = run_signals(loop, v, r, ud, held, method, valve=valve)
    out.pop("mv", None)
    keep = slice(burn, None)
    sig = {"r": r, "rd": rd, "ud": ud, "v": v, "a": a, **out}
    sig = {k: (x[..., keep] if reps is not None else x[0, ..., keep]).copy() for k, x in sig.items()}
    return SimulationResult(
        **sig,
        ts_s=loop.ts_s,
        output_names=loop.plant.output_names,
        input_names=loop.plant.input_names,
        plant=loop.plant,
        model=loop.model,
        controller=loop.controller.name,
        held_inputs=tuple(loop.plant.input_names[j] for j in held),
        burn_in_samples=burn,
        seed=seed if isinstance(seed, (int, np.integer)) or seed is None else None,
        scenario=scenario,
    )
