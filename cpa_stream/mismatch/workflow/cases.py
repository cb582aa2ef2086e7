"""Hidden-effect cases: a seeded plant that differs from a model by zero, one or two effects, and its data.

The workflow is handed only ``case.model`` and ``case.data``; ``case.truth``
is for the checker. Kinds drawn: every entry of the effect vocabulary (docs/methods.md#effect-vocabulary) on any
pair, SISO (IMC) and 2×2 MIMO (DMC), "no mismatch" and "disturbance model
changed only". Unstable draws are redrawn from the same generator.

Examples
--------
>>> case = draw_case(3, n_samples=600)
>>> case.data.y.shape[1], len(case.truth) <= 2
(600, True)
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from cpa_stream.errors import InvalidParameterError, UnstableModelError
from cpa_stream.config.model_file import ControllerSpec, ElementSpec, ProcessModel
from cpa_stream.sim.loop import closed_loop_radius, simulate
from cpa_stream.mismatch.workflow.data import WorkflowData
from cpa_stream.mismatch.workflow.loop import build_loop

__all__ = ["HiddenEffect", "Case", "draw_case", "KINDS", "siso_model", "mimo_model"]

KINDS = ("none", "disturbance", "gain", "dead_time", "time_constant", "missing_interaction", "unmodelled_dynamics", "two")


@dataclass(frozen=True)
class HiddenEffect:
    """One effect the plant has and the model lacks. ``value``: ratio, samples, or plant gain (missing)."""

    i: int
    j: int
    effect: str
    value: float
    direction: str


@dataclass(frozen=True)
class Case:
    kind: str
    seed: int
    model: ProcessModel
    plant: ProcessModel
    data: WorkflowData
    truth: tuple[HiddenEffect, ...]
    description: str


def siso_model() -> ProcessModel:
    el = {(0, 0): ElementSpec(gain=2.0, tau_s=(8.0,), dead_time_s=2.0)}
    return ProcessModel(1.0, ("y",), ("u",), el, ControllerSpec("imc", (("lambda_s", 6.0),)))


def mimo_model() -> ProcessModel:
    el = {(0, 0): ElementSpec(gain=2.0, tau_s=(8.0,), dead_time_s=2.0), (0, 1): ElementSpec(gain=0.8, tau_s=(10.0,), dead_time_s=3.0),
          (1, 0): ElementSpec(gain=0.6, tau_s=(9.0,), dead_time_s=3.0), (1, 1): ElementSpec(gain=1.5, tau_s=(6.0,), dead_time_s=1.0)}
    ctl = ControllerSpec("dmc", (("control_horizon", 3), ("move_suppression", 1.01), ("prediction_horizon", 30)))
    return ProcessModel(1.0, ("y1", "y2"), ("u1", "u2"), el, ctl)


def _ratio(rng) -> float:
    return float(rng.choice([-1, 1]) * rng.uniform(np.log(1.35), np.log(1.7)))


def _modify(plant: ProcessModel, model: ProcessModel, kind: str, i: int, j: int, rng):
    """Apply one effect to ``plant`` (and, for a missing interaction, remove ``Ĝ_ij`` from ``model``)."""
    e = plant.elements[(i, j)]
    if kind == "gain":
        r = float(np.exp(_ratio(rng)))
        return plant.with_element(i, j, replace(e, gain=e.gain * r)), model, HiddenEffect(i, j, kind, r, "under" if r > 1 else "over")
    if kind == "dead_time":
        k = int(rng.choice([-1, 2, 3, 4])) if e.dead_time_s >= 2 else int(rng.choice([2, 3, 4]))
        return (plant.with_element(i, j, replace(e, dead_time_s=e.dead_time_s + k * plant.ts_s)), model,
                HiddenEffect(i, j, kind, k, "under" if k > 0 else "over"))
    if kind == "time_constant":
        r = float(rng.choice([rng.uniform(0.45, 0.6), rng.uniform(1.7, 2.2)]))
        return (plant.with_element(i, j, replace(e, tau_s=tuple(r * t for t in e.tau_s))), model,
                HiddenEffect(i, j, kind, r, "under" if r > 1 else "over"))
    if kind == "missing_interaction":
        return plant, model.with_element(i, j, None), HiddenEffect(i, j, kind, e.gain, "missing")
    # unmodelled dynamics: an inverse response (1 − βs)/(1 + βs/2) no first-order-plus-dead-time family has
    beta = float(rng.uniform(3.0, 5.0))
    num, den = np.array([-beta * e.gain, e.gain]), np.array([1.0])
    for t in e.tau_s + (beta / 2,):
        den = np.polymul(den, [t, 1.0])
    spec = ElementSpec(num=tuple(float(v) for v in num), den=tuple(float(v) for v in den), dead_time_s=e.dead_time_s)
    return plant.with_element(i, j, spec), model, HiddenEffect(i, j, "unmodelled_dynamics", float("nan"), "additive")


def _draw(kind: str, rng):
    mimo = bool(rng.integers(0, 2)) if kind != "missing_interaction" else True
    model = mimo_model() if mimo else siso_model()
    plant, truth = model, []
    ny, nu = model.shape
    if kind in ("none", "disturbance"):
        return model, plant, ()
    if kind == "two":
        if mimo and rng.integers(0, 2):
            pairs = [tuple(int(v) for v in p) for p in rng.permutation([(0, 0), (0, 1), (1, 0), (1, 1)])[:2]]
            kinds = list(rng.choice(["gain", "dead_time", "time_constant"], size=2))
        else:
            pairs = [(int(rng.integers(0, ny)), int(rng.integers(0, nu)))] * 2
            kinds = list(rng.permutation(["gain", "dead_time", "time_constant"])[:2])
    elif kind == "missing_interaction":
        pairs, kinds = [[(0, 1), (1, 0)][int(rng.integers(0, 2))]], [kind]
    else:
        pairs, kinds = [(int(rng.integers(0, ny)), int(rng.integers(0, nu)))], [kind]
    for (i, j), k in zip(pairs, kinds):
        plant, model, t = _modify(plant, model, str(k), i, j, rng)
        truth.append(t)
    return model, plant, tuple(truth)


def draw_case(seed: int, *, kind: str | None = None, n_samples: int = 3000, input_dither_variance: float = 1.0,
              dither: str = "input") -> Case:
    """A seeded case: plant, model, closed-loop data with dither, and the hidden truth.

    ``dither="setpoint"`` puts a white set-point dither of ``input_dither_variance``
    on every output instead of the input dither (thesis §3.5 style).
    """
    if dither not in ("input", "setpoint"):
        raise InvalidParameterError(f"dither: expected 'input' or 'setpoint', got {dither!r}")
    rng = np.random.default_rng(seed)
    kind = str(rng.choice(KINDS)) if kind is None else kind
    for _ in range(20):
        model, plant, truth = _draw(kind, rng)
        tau_d = float(rng.uniform(15.0, 40.0)) if kind == "disturbance" else 5.0
        noise = float(rng.uniform(0.3, 0.6)) if kind == "disturbance" else 0.1
        var = {"input_dither_variance": 0.0, "setpoint_dither_variance": input_dither_variance} if dither == "setpoint" else \
            {"input_dither_variance": input_dither_variance}
        loop = build_loop(model, plant, noise_variance=noise, disturbance_tau_s=tau_d, **var)
        try:
            if closed_loop_radius(loop) < 0.995:
                break
        except UnstableModelError:  # pragma: no cover - radius itself does not raise
            pass
    else:  # pragma: no cover
        raise UnstableModelError(f"seed {seed}: no stable {kind!r} draw in 20 tries")
    res = simulate(loop, n_samples, seed=rng)
    data = WorkflowData.from_arrays(res.y, res.u, ud=res.ud if dither == "input" else None,
                                    rd=res.rd if dither == "setpoint" else None, ts_s=res.ts_s)
    desc = "; ".join(f"{model.label(t.i, t.j) if (t.i, t.j) in plant.elements else ''} {t.effect} {t.value:.3g}" for t in truth) or kind
    return Case(kind, seed, model, plant, data, truth, desc)
