"""Named, parameterised closed-loop scenarios (the thesis examples and a few more).

``get_scenario(name, mismatch=..., disturbance=..., **params)`` builds a
:class:`Scenario`; ``list_scenarios()`` names them. Every scenario is defined by
its *model* ``Ĝ`` and controller; ``mismatch`` (see :mod:`.mismatch`) makes the
plant differ from it, and ``disturbance`` (a :class:`DisturbanceModel`) replaces
the default disturbance without touching the process. Common parameters of
every scenario: ``noise_variance``, ``setpoint_dither_variance``,
``input_dither_variance``, ``dither_kind`` ("white" | "prbs"),
``dither_clock_samples``.

Examples
--------
>>> sc = get_scenario("shell-dmc", mismatch="shell-example-1")
>>> round(sc.loop.plant[1, 0].gain, 9), round(sc.loop.model[1, 0].gain, 9)
(6.1, 5.39)
>>> res = sc.simulate(duration_s=200.0, seed=3)
>>> res.y.shape
(3, 20)
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from cpa_stream.errors import InvalidParameterError
from cpa_stream.sim.controllers import (
    DMCController,
    TransferController,
    imc_fopdt,
    imc_invert,
)
from cpa_stream.sim.dither import DitherSpec
from cpa_stream.sim.loop import ClosedLoop, simulate
from cpa_stream.sim.mismatch import Mismatch, apply_mismatch, parse_mismatch
from cpa_stream.sim.plant import DisturbanceModel, TFMatrix
from cpa_stream.sim.results import SimulationResult
from cpa_stream.sim.transfer import DiscreteTF, fopdt, lags

__all__ = ["Scenario", "get_scenario", "list_scenarios", "SCENARIOS"]


@dataclass(frozen=True)
class Scenario:
    """A ready-to-run closed loop with its provenance.

    Attributes
    ----------
    name, description : str
    loop : ClosedLoop
    mismatch : tuple of Mismatch
        What was applied to the nominal plant (empty: plant = model unless the
        scenario itself has a built-in mismatch, like "higher-order-imc").
    params : tuple of (str, value)
        Every parameter value used, defaults included.
    """

    name: str
    description: str
    loop: ClosedLoop
    mismatch: tuple[Mismatch, ...] = ()
    params: tuple[tuple[str, object], ...] = ()

    @property
    def ts_s(self) -> float:
        return self.loop.ts_s

    def simulate(self, n_samples: int | None = None, *, duration_s: float | None = None, **kwargs) -> SimulationResult:
        """Run it: give ``n_samples`` or ``duration_s`` (plant seconds); other
        arguments as :func:`cpa_stream.sim.loop.simulate`."""
        if (n_samples is None) == (duration_s is None):
            raise InvalidParameterError("n_samples, duration_s: give exactly one of them")
        if n_samples is None:
            n_samples = int(round(float(duration_s) / self.ts_s))
            if n_samples < 1:
                raise InvalidParameterError(f"duration_s: {duration_s} s is shorter than one sample ({self.ts_s} s)")
        return simulate(self.loop, n_samples, scenario=self.name, **kwargs)


@dataclass(frozen=True)
class _Spec:
    """What a builder returns: nominal element grids (continuous or discrete) and the rest."""

    ts_s: float
    plant: list
    model: list
    controller: Callable[[list, TFMatrix], object]
    disturbance: list          # one filter (continuous/discrete) per output
    noise_variance: float
    setpoint_dither: float = 0.0
    input_dither: float = 0.0
    outputs: tuple[str, ...] | None = None
    inputs: tuple[str, ...] | None = None


_COMMON = {"noise_variance": None, "setpoint_dither_variance": None, "input_dither_variance": None,
           "dither_kind": "white", "dither_clock_samples": 1}


# --------------------------------------------------------------------------- builders
def _harris(p) -> _Spec:
    """The worked example (thesis Eq 2.22–2.24; docs/methods.md#worked-example), discrete, Ts = 1."""
    g = DiscreteTF(np.r_[0, 0, 0, 0, 0.33], np.r_[1, -0.67], 1.0)
    gd = DiscreteTF(np.r_[1, -0.4], np.r_[1, -0.67], 1.0)
    c = DiscreteTF(np.r_[0.7, -0.47], np.r_[0.33, -0.1, 0, 0, -0.23], 1.0)
    ctl = lambda _m, _g: TransferController(TFMatrix.siso(c, 1.0), feedback="y", name="harris-c")
    return _Spec(1.0, [[g]], [[g]], ctl, [gd], 0.36)


def _siso_imc(model_ct, lam, ts, kind):
    def make(model_grid, _tf):
        m = model_grid[0][0]
        if m is None:
            raise InvalidParameterError("mismatch: a SISO IMC scenario cannot have a zero model (missing_interaction)")
        if kind == "fopdt":
            return imc_fopdt(m.gain, m.den[0] / m.den[1], lam, ts)
        return imc_invert(m, lam, ts)
    return make


def _fopdt_imc(p) -> _Spec:
    """Thesis Eq 3.13 loop: FOPDT plant = model, IMC ``Q = (τ̂s+1)/(K̂(λs+1))``."""
    m = fopdt(p["gain"], p["tau_s"], p["dead_time_s"])
    return _Spec(p["ts_s"], [[m]], [[m]], _siso_imc(m, p["lambda_s"], p["ts_s"], "fopdt"),
                 [fopdt(1.0, p["disturbance_tau_s"])], 0.1, setpoint_dither=0.5)


def _higher_order_imc(p) -> _Spec:
    """Reference C (thesis Eq 3.28–3.31): built-in gain, dead-time and dynamics mismatch."""
    plant = lags(1.0, (10, 7, 3), (2,), 8.0)
    model = lags(1.3, (12, 5, 3), (2,), 2.0)
    return _Spec(0.5, [[plant]], [[model]], _siso_imc(model, p["lambda_s"], 0.5, "invert"),
                 [fopdt(1.0, 4.0)], 0.1, setpoint_dither=0.5)


def _third_order_fopdt(p) -> _Spec:
    """Third-order process, FOPDT model by Skogestad's half rule (thesis Eq 3.33–3.34 in spirit)."""
    taus = (p["tau1_s"], p["tau2_s"], p["tau3_s"])
    plant = lags(p["gain"], taus, (), p["dead_time_s"])
    tau_hat = taus[0] + taus[1] / 2
    theta_hat = p["dead_time_s"] + taus[1] / 2 + taus[2]
    model = fopdt(p["gain"], tau_hat, theta_hat)
    return _Spec(p["ts_s"], [[plant]], [[model]], _siso_imc(model, p["lambda_s"], p["ts_s"], "fopdt"),
                 [fopdt(1.0, p["disturbance_tau_s"])], 0.1, setpoint_dither=0.5)


SHELL = [
    [fopdt(4.05, 50, 27), fopdt(1.77, 60, 28), fopdt(5.88, 50, 27)],
    [fopdt(5.39, 50, 18), fopdt(5.72, 60, 14), fopdt(6.90, 40, 15)],
    [fopdt(4.38, 33, 20), fopdt(4.42, 44, 22), fopdt(7.20, 19, 0)],
]


def _dmc(p):
    return lambda _grid, _tf: DMCController(p["prediction_horizon"], p["control_horizon"], p["move_suppression"])


def _shell_dmc(p) -> _Spec:
    """Shell heavy-oil fractionator (Prett & Morari 1987) top-left 3×3 block under DMC."""
    return _Spec(10.0, SHELL, SHELL, _dmc(p), [fopdt(1.0, p["disturbance_tau_s"])] * 3, 0.1, input_dither=1.0)


MIMO3 = [
    [fopdt(2.0, 10, 2), fopdt(0.8, 15, 4), None],
    [fopdt(0.6, 12, 3), fopdt(1.5, 8, 2), fopdt(0.5, 10, 5)],
    [None, fopdt(0.7, 14, 3), fopdt(1.8, 6, 1)],
]


def _mimo3(p) -> _Spec:
    """A documented 3×3 FOPDT example under DMC (stand-in for thesis Eq 3.47)."""
    return _Spec(1.0, MIMO3, MIMO3, _dmc(p), [fopdt(1.0, p["disturbance_tau_s"])] * 3, 0.1, input_dither=1.0)


_DMC_DEFAULTS = {"prediction_horizon": 50, "control_horizon": 3, "move_suppression": 1.01, "disturbance_tau_s": 20.0}

SCENARIOS: dict[str, tuple[Callable[[dict], _Spec], dict, str]] = {
    "harris-example": (_harris, {}, "thesis worked example: 0.33z⁻⁴/(1−0.67z⁻¹), G_d=(1−0.4z⁻¹)/(1−0.67z⁻¹), a~N(0,0.36); ξ=1.516"),
    "fopdt-imc": (_fopdt_imc, {"gain": 2.0, "tau_s": 10.0, "dead_time_s": 5.0, "lambda_s": 5.0, "ts_s": 1.0,
                               "disturbance_tau_s": 5.0},
                  "FOPDT 2e^{-5s}/(10s+1), Ts=1 s, IMC λ=5 s (thesis Eq 3.13); rd var 0.5, v=1/(5s+1) on var 0.1"),
    "higher-order-imc": (_higher_order_imc, {"lambda_s": 4.0},
                         "reference C: plant (2s+1)e^{-8s}/((10s+1)(7s+1)(3s+1)), model 1.3(2s+1)e^{-2s}/((12s+1)(5s+1)(3s+1)), Ts=0.5"),
    "third-order-fopdt": (_third_order_fopdt, {"gain": 1.0, "tau1_s": 10.0, "tau2_s": 5.0, "tau3_s": 2.0, "dead_time_s": 3.0,
                                               "lambda_s": 8.0, "ts_s": 1.0, "disturbance_tau_s": 5.0},
                          "third-order e^{-3s}/((10s+1)(5s+1)(2s+1)) with half-rule FOPDT model e^{-8.5s}/(12.5s+1), IMC"),
    "shell-dmc": (_shell_dmc, dict(_DMC_DEFAULTS),
                  "Shell fractionator 3×3 under DMC, Ts=10, P=50, M=3, move suppression 1.01, ud var 1"),
    "mimo-3x3": (_mimo3, {**_DMC_DEFAULTS, "prediction_horizon": 30, "disturbance_tau_s": 10.0},
                 "documented 3×3 FOPDT example (G13 = G31 = 0) under DMC, Ts=1 s, ud var 1"),
}


def list_scenarios() -> tuple[str, ...]:
    """Names accepted by :func:`get_scenario`."""
    return tuple(SCENARIOS)


def _params(name: str, given: dict) -> dict:
    own = SCENARIOS[name][1]
    allowed = {**_COMMON, **own}
    unknown = sorted(set(given) - set(allowed))
    if unknown:
        raise InvalidParameterError(f"{name}: unknown parameter(s) {unknown}; expected some of {sorted(allowed)}")
    return {**allowed, **given}


def _dither(var: float, p: dict) -> DitherSpec | None:
    return DitherSpec(p["dither_kind"], var, int(p["dither_clock_samples"])) if var > 0 else None


def _to_tf(grid, ts_s: float, extra: dict, outputs, inputs) -> TFMatrix:
    tf = TFMatrix.from_continuous(grid, ts_s, outputs, inputs)
    for (i, j), d in extra.items():
        tf = tf.replace(i, j, tf[i, j].delayed(d))
    return tf


def get_scenario(name: str, *, mismatch=None, disturbance: DisturbanceModel | None = None, **params) -> Scenario:
    """Build the named scenario.

    Parameters
    ----------
    name : str
        One of :func:`list_scenarios`.
    mismatch : str, Mismatch or sequence, optional
        Preset name, text spec (see :mod:`.mismatch`) or :class:`Mismatch` objects.
    disturbance : DisturbanceModel, optional
        Replaces the scenario's disturbance (the process is unchanged).
    **params
        Scenario parameters (see ``SCENARIOS[name][1]``) and the common ones.
    """
    if name not in SCENARIOS:
        raise InvalidParameterError(f"name: unknown scenario {name!r}; expected one of {list(SCENARIOS)}")
    builder, _, description = SCENARIOS[name]
    p = _params(name, params)
    spec = builder(p)
    ny, nu = len(spec.plant), len(spec.plant[0])
    outputs = spec.outputs or tuple(f"y{k + 1}" for k in range(ny)) if ny > 1 else ("y",)
    inputs = spec.inputs or tuple(f"u{k + 1}" for k in range(nu)) if nu > 1 else ("u",)
    mism = parse_mismatch(mismatch)
    plant_grid, model_grid, extra = apply_mismatch(spec.plant, spec.model, mism, outputs, inputs)
    plant = _to_tf(plant_grid, spec.ts_s, extra, outputs, inputs)
    model = _to_tf(model_grid, spec.ts_s, {}, outputs, inputs)
    for key, default in (("noise_variance", spec.noise_variance), ("setpoint_dither_variance", spec.setpoint_dither),
                         ("input_dither_variance", spec.input_dither)):
        p[key] = default if p[key] is None else float(p[key])
    if disturbance is None:
        disturbance = DisturbanceModel.diagonal(spec.disturbance, p["noise_variance"], spec.ts_s, outputs)
    loop = ClosedLoop(
        plant, model, spec.controller(model_grid, model), disturbance,
        setpoint_dither=_dither(p["setpoint_dither_variance"], p),
        input_dither=_dither(p["input_dither_variance"], p),
    )
    return Scenario(name, description, loop, mism, tuple(sorted(p.items())))
