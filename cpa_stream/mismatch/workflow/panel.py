"""A hidden-effect panel simulated by its own sample-by-sample closed loop (independent of :mod:`cpa_stream.sim.loop`).

The stepper composes the state-space forms of the plant, the controller's
model and the controller, and runs them one sample at a time, so it can put
a *valve* between the controller output and the plant (backlash, stiction)
and give the DMC a prediction that *sees its dither* (its model copy is
driven by the total input ``u_c + u_d``, as in an MPC whose dither is added
upstream of its own bookkeeping). Everything else follows the conventions of :mod:`.data`: ``u`` is
the measured total input (dither included), ``eps = y − Ĝu``.

Cases: SISO first order plus dead time under IMC (and under a dither-seeing
DMC), the Shell 3×3 (Prett & Morari 1987) at ``Ts = 10 s`` under a plain and
a dither-seeing DMC. Each case has a ``truth`` the checker reads and the
workflow never sees, and an independent ``test`` record (same plant, other
seed) on which a written correction must not make the prediction worse.

Examples
--------
>>> case = panel_case("siso-gain-1.25", 0, n_samples=400)
>>> case.data.y.shape, case.truth[0].effect
((1, 400), 'gain')
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from cpa_stream.errors import InvalidParameterError
from cpa_stream.config.model_file import ControllerSpec, ElementSpec, ProcessModel
from cpa_stream.sim.controllers import DMCController, imc_invert
from cpa_stream.sim.transfer import discretise, fopdt
from cpa_stream.mismatch.workflow.cases import HiddenEffect
from cpa_stream.mismatch.workflow.data import WorkflowData

__all__ = ["PanelCase", "PANEL", "QUICK", "panel_case", "simulate_panel_loop", "backlash", "stiction"]


@dataclass(frozen=True)
class PanelCase:
    name: str
    seed: int
    model: ProcessModel
    plant: ProcessModel
    data: WorkflowData
    test: WorkflowData
    truth: tuple[HiddenEffect, ...]
    nonlinear_inputs: tuple[int, ...]


class backlash:
    """Valve with a dead band of width ``b``: the stem follows the command only after the slack is taken up."""

    def __init__(self, width: float):
        self.width, self.pos = float(width), None

    def __call__(self, u: float) -> float:
        if self.pos is None:
            self.pos = u
        h = self.width / 2
        if u > self.pos + h:
            self.pos = u - h
        elif u < self.pos - h:
            self.pos = u + h
        return self.pos


class stiction:
    """Two-parameter stiction (Choudhury et al. 2005 in its simplest form): stick until the command moves ``s``, then jump ``j`` short."""

    def __init__(self, s: float, j: float):
        self.s, self.j, self.pos, self.stuck_at = float(s), float(j), None, None

    def __call__(self, u: float) -> float:
        if self.pos is None:
            self.pos, self.stuck_at = u, u
        if abs(u - self.stuck_at) > self.s:
            self.pos = u - np.sign(u - self.stuck_at) * (self.s - self.j)
            self.stuck_at = u
        return self.pos


def _siso_model(controller: str) -> ProcessModel:
    el = {(0, 0): ElementSpec(gain=2.0, tau_s=(8.0,), dead_time_s=2.0)}
    ctl = ControllerSpec("imc", (("lambda_s", 6.0),)) if controller == "imc" else \
        ControllerSpec("dmc", (("control_horizon", 3), ("move_suppression", 1.01), ("prediction_horizon", 30)))
    return ProcessModel(1.0, ("y",), ("u",), el, ctl)


SHELL = [[(4.05, 50, 27), (1.77, 60, 28), (5.88, 50, 27)],
         [(5.39, 50, 18), (5.72, 60, 14), (6.90, 40, 15)],
         [(4.38, 33, 20), (4.42, 44, 22), (7.20, 19, 0)]]


def _shell_model() -> ProcessModel:
    el = {(i, j): ElementSpec(gain=float(k), tau_s=(float(t),), dead_time_s=float(d))
          for i, row in enumerate(SHELL) for j, (k, t, d) in enumerate(row)}
    ctl = ControllerSpec("dmc", (("control_horizon", 3), ("move_suppression", 1.01), ("prediction_horizon", 50)))
    return ProcessModel(10.0, ("y1", "y2", "y3"), ("u1", "u2", "u3"), el, ctl)


def _controller(pm: ProcessModel, model_tf):
    p = dict(pm.controller.params)
    if pm.controller.kind == "imc":
        (elem,) = pm.elements.values()
        return imc_invert(elem.continuous(), float(p["lambda_s"]), pm.ts_s).realise(model_tf)
    return DMCController(int(p["prediction_horizon"]), int(p["control_horizon"]), float(p["move_suppression"])).realise(model_tf)


def simulate_panel_loop(model: ProcessModel, plant: ProcessModel, n_samples: int, rng, *, dmc_sees_dither: bool = False,
                        valves=None, noise_variance: float = 0.1, disturbance_tau_s: float = 5.0,
                        dither_variance: float = 1.0, burn_in: int = 300) -> WorkflowData:
    """One closed-loop record (module docstring); ``valves``: a callable per input or None."""
    g, gm = plant.tf_matrix(), model.tf_matrix()
    p, m = g.to_ss(), gm.to_ss()
    k = _controller(model, gm)
    ny, nu = model.shape
    n = burn_in + n_samples
    v = discretise(fopdt(1.0, disturbance_tau_s), model.ts_s).filter(
        np.sqrt(noise_variance) * rng.standard_normal((ny, n)), axis=-1)
    ud = np.sqrt(dither_variance) * rng.standard_normal((nu, n))
    b_ud = np.zeros((k.n_states, nu))
    if dmc_sees_dither:
        if model.controller.kind != "dmc":
            raise InvalidParameterError("dmc_sees_dither: needs a DMC controller")
        b_ud[: m.n_states] = m.b
    valves = [None] * nu if valves is None else list(valves)
    xp, xm, xk = np.zeros(p.n_states), np.zeros(m.n_states), np.zeros(k.n_states)
    y_out, u_out = np.zeros((ny, n)), np.zeros((nu, n))
    r = np.zeros(ny)
    for t in range(n):
        y = p.c @ xp + v[:, t]
        eps = y - m.c @ xm
        w = np.concatenate([r, y, eps])
        u = k.c @ xk + k.d @ w + ud[:, t]
        uv = np.array([f(x) if f is not None else x for f, x in zip(valves, u)])
        xp = p.a @ xp + p.b @ uv
        xm = m.a @ xm + m.b @ u
        xk = k.a @ xk + k.b @ w + b_ud @ ud[:, t]
        y_out[:, t], u_out[:, t] = y, u
    keep = slice(burn_in, None)
    return WorkflowData.from_arrays(y_out[:, keep], u_out[:, keep], ud=ud[:, keep], ts_s=model.ts_s)


def _el(pm, i, j, **kw) -> ElementSpec:
    return replace(pm.elements[(i, j)], **kw)


def _spec(name: str):
    """``(model, plant, truth, options)`` of a panel case."""
    siso_dmc = name.startswith("siso-dmcd-")
    sys_name = name.split("-")[0]
    opts = {}
    if sys_name == "siso":
        model = _siso_model("dmc" if siso_dmc else "imc")
        opts["dmc_sees_dither"] = siso_dmc
        eff = name.split("-", 2)[2] if siso_dmc else name.split("-", 1)[1]
        e = model.elements[(0, 0)]
        plant, truth = model, ()
        if eff.startswith("gain-"):
            r = float(eff.split("-")[1])
            plant, truth = model.with_element(0, 0, _el(model, 0, 0, gain=e.gain * r)), (HiddenEffect(0, 0, "gain", r, "under" if r > 1 else "over"),)
        elif eff.startswith("dead-"):
            k = float(eff.split("-")[1])
            plant = model.with_element(0, 0, _el(model, 0, 0, dead_time_s=e.dead_time_s + k * model.ts_s))
            truth = (HiddenEffect(0, 0, "dead_time", k, "under" if k > 0 else "over"),)
        elif eff.startswith("tau-"):
            r = float(eff.split("-")[1])
            plant = model.with_element(0, 0, _el(model, 0, 0, tau_s=tuple(r * t for t in e.tau_s)))
            truth = (HiddenEffect(0, 0, "time_constant", r, "under" if r > 1 else "over"),)
        elif eff.startswith("gaindead-"):
            _, r, k = eff.split("-")
            plant = model.with_element(0, 0, _el(model, 0, 0, gain=e.gain * float(r), dead_time_s=e.dead_time_s + float(k)))
            truth = (HiddenEffect(0, 0, "gain", float(r), "under" if float(r) > 1 else "over"),
                     HiddenEffect(0, 0, "dead_time", float(k), "under" if float(k) > 0 else "over"))
        elif eff == "lag2":
            plant = model.with_element(0, 0, _el(model, 0, 0, tau_s=e.tau_s + (4.0,)))
            truth = (HiddenEffect(0, 0, "unmodelled_dynamics", float("nan"), "additive"),)
        elif eff.startswith("backlash-"):
            opts["valves"] = ("backlash", float(eff.split("-")[1]))
            truth = (HiddenEffect(0, 0, "nonlinear", float(eff.split("-")[1]), "valve"),)
        elif eff.startswith("stiction-"):
            opts["valves"] = ("stiction", float(eff.split("-")[1]))
            truth = (HiddenEffect(0, 0, "nonlinear", float(eff.split("-")[1]), "valve"),)
        elif eff == "disturbance":
            opts.update(noise_variance=0.4, disturbance_tau_s=30.0)
        elif eff != "none":
            raise InvalidParameterError(f"panel case: unknown effect {eff!r} in {name!r}")
        return model, plant, truth, opts
    if sys_name != "shell":
        raise InvalidParameterError(f"panel case: unknown system in {name!r}")
    model = _shell_model()
    parts = name.split("-")
    opts["dmc_sees_dither"] = parts[1] == "dmcd"
    eff = "-".join(parts[2:])
    plant, truth = model, ()
    if eff == "ex1":   # thesis Eq 3.41: G21 = 6.1 e^{-21s}/(45s + 1) against the model's 5.39 e^{-18s}/(50s + 1)
        plant = model.with_element(1, 0, ElementSpec(gain=6.1, tau_s=(45.0,), dead_time_s=21.0))
        truth = (HiddenEffect(1, 0, "gain", 6.1 / 5.39, "under"), HiddenEffect(1, 0, "time_constant", 0.9, "over"),
                 HiddenEffect(1, 0, "dead_time", 0.3, "under"))
    elif eff == "g13":
        model = model.with_element(0, 2, None)
        truth = (HiddenEffect(0, 2, "missing_interaction", 5.88, "missing"),)
    elif eff.startswith("gain-"):
        r = float(eff.split("-")[1])
        plant = model.with_element(2, 1, _el(model, 2, 1, gain=4.42 * r))
        truth = (HiddenEffect(2, 1, "gain", r, "under" if r > 1 else "over"),)
    elif eff == "disturbance":
        opts.update(noise_variance=0.4, disturbance_tau_s=200.0)
    elif eff != "none":
        raise InvalidParameterError(f"panel case: unknown effect {eff!r} in {name!r}")
    opts.setdefault("disturbance_tau_s", 50.0)
    return model, plant, truth, opts


PANEL = (
    "siso-none", "siso-disturbance", "siso-gain-1.25", "siso-gain-0.8", "siso-dead-3", "siso-dead-1.5", "siso-dead-0.4",
    "siso-tau-0.7", "siso-tau-1.5", "siso-gaindead-1.3-2", "siso-lag2", "siso-backlash-0.2", "siso-backlash-0.5",
    "siso-stiction-0.4", "siso-dmcd-none", "siso-dmcd-gain-1.25",
    "shell-dmc-none", "shell-dmc-disturbance", "shell-dmc-ex1", "shell-dmcd-none", "shell-dmcd-ex1", "shell-dmcd-g13",
    "shell-dmcd-gain-1.3",
)
QUICK = ("siso-none", "siso-gain-1.25", "siso-dead-1.5", "siso-tau-0.7", "siso-backlash-0.5", "shell-dmcd-none",
         "shell-dmcd-ex1", "shell-dmcd-g13")


def panel_case(name: str, seed: int, *, n_samples: int = 3000, n_test: int = 3000) -> PanelCase:
    """The named case for ``seed``: estimation record, independent test record, truth."""
    model, plant, truth, opts = _spec(name)
    valve_spec = opts.pop("valves", None)
    nu = model.shape[1]

    def valves():
        if valve_spec is None:
            return None
        kind, size = valve_spec
        return [backlash(size) if kind == "backlash" else stiction(size, size / 2)] + [None] * (nu - 1)

    ss = np.random.SeedSequence([seed, sum(map(ord, name))])
    r1, r2 = (np.random.default_rng(s) for s in ss.spawn(2))
    data = simulate_panel_loop(model, plant, n_samples, r1, valves=valves(), **opts)
    test = simulate_panel_loop(model, plant, n_test, r2, valves=valves(), **opts)
    return PanelCase(name, seed, model, plant, data, test, truth, (0,) if valve_spec else ())
