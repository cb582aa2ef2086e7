"""Process model files (docs/formats.md#process-model-file): TOML in, :class:`ProcessModel` out, and back.

A model file is what the controller (or the simulation) believes the plant is::

    ts_s = 1.0
    outputs = ["y1", "y2"]
    inputs  = ["u1", "u2"]

    [[model]]                    # one entry per non-zero G_ij
    output = "y1"
    input = "u1"
    gain = 2.0
    tau_s = [8.0]                # first-order lags (s); optional lead_s = [...]
    dead_time_s = 2.0
    # or: num = [...], den = [...]  (polynomials in s, descending powers) + dead_time_s
    # optional: theta_fir = [...] an additive discrete impulse response (z⁻¹ coefficients
    #           at ts_s), written by ``cpa-stream mismatch`` for unmodelled dynamics

    [controller]
    kind = "dmc"                 # dmc | imc | pi
    prediction_horizon = 30
    control_horizon = 3
    move_suppression = 1.01

Unknown keys are errors (:class:`~cpa_stream.errors.ConfigError`), never ignored.
Reading uses :mod:`tomllib`; writing is the small subset of TOML this format needs.

Examples
--------
>>> pm = loads_model('ts_s = 1.0\\noutputs = ["y"]\\ninputs = ["u"]\\n'
...                  '[[model]]\\noutput = "y"\\ninput = "u"\\ngain = 2.0\\ntau_s = [5.0]\\ndead_time_s = 1.0\\n')
>>> pm.tf_matrix().delay_samples().tolist(), round(float(pm.tf_matrix().gain()[0, 0]), 9)
([[2]], 2.0)
>>> loads_model(dumps_model(pm)) == pm
True
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from cpa_stream.config.toml import parse_toml
from cpa_stream.errors import ConfigError
from cpa_stream.sim.transfer import (
    ContinuousTF,
    DiscreteTF,
    discretise,
    lags,
)

__all__ = ["ElementSpec", "ControllerSpec", "ProcessModel", "load_model", "loads_model", "dumps_model", "write_model"]

TOP_KEYS = {"ts_s", "outputs", "inputs", "model", "controller"}
ELEMENT_KEYS = {"output", "input", "gain", "tau_s", "lead_s", "dead_time_s", "num", "den", "theta_fir"}
#: A dead time longer than this many samples is a unit slip (ms for s), not a process: each sample is a state.
MAX_DEAD_SAMPLES = 100_000

CONTROLLER_KEYS = {
    "dmc": {"kind", "prediction_horizon", "control_horizon", "move_suppression"},
    "imc": {"kind", "lambda_s"},
    "pi": {"kind", "kc", "ti_s"},
}


@dataclass(frozen=True)
class ElementSpec:
    """One non-zero ``G_ij``: ``gain·Π(lead·s+1)/Π(τs+1)·e^{-θs}`` or ``num/den·e^{-θs}``, plus an optional FIR term.

    Attributes
    ----------
    gain : float or None
        Steady-state gain (lag form); None in num/den form.
    tau_s, lead_s : tuple of float
        Lag and lead time constants in seconds (lag form).
    dead_time_s : float
    num, den : tuple of float
        Polynomials in ``s`` (num/den form; empty in lag form).
    theta_fir : tuple of float
        Additive discrete impulse response at the file's ``ts_s`` (``z⁻ᵏ`` coefficients).
    """

    gain: float | None = None
    tau_s: tuple[float, ...] = ()
    lead_s: tuple[float, ...] = ()
    dead_time_s: float = 0.0
    num: tuple[float, ...] = ()
    den: tuple[float, ...] = ()
    theta_fir: tuple[float, ...] = ()

    @property
    def is_lag_form(self) -> bool:
        return self.gain is not None

    def continuous(self) -> ContinuousTF:
        """The continuous part (without ``theta_fir``)."""
        if self.is_lag_form:
            return lags(self.gain, self.tau_s, self.lead_s, self.dead_time_s)
        return ContinuousTF(self.num, self.den, self.dead_time_s)

    def discrete(self, ts_s: float) -> DiscreteTF:
        """ZOH discretisation (exact dead time) plus the FIR term."""
        g = discretise(self.continuous(), ts_s)
        if self.theta_fir:
            g = g + DiscreteTF(np.asarray(self.theta_fir, float), np.ones(1), ts_s)
        return g

    def steady_gain(self) -> float:
        return float(self.continuous().gain + sum(self.theta_fir))


@dataclass(frozen=True)
class ControllerSpec:
    """``kind`` ∈ dmc | imc | pi and its parameters as ``(key, value)`` pairs."""

    kind: str
    params: tuple[tuple[str, Any], ...] = ()

    def build(self, model):
        """The simulator controller for a :class:`~cpa_stream.sim.plant.TFMatrix` model (or a ProcessModel)."""
        from cpa_stream.sim.controllers import DMCController, imc_invert, pi_controller

        p = dict(self.params)
        if self.kind == "dmc":
            return DMCController(int(p.get("prediction_horizon", 50)), int(p.get("control_horizon", 3)),
                                 float(p.get("move_suppression", 1.01)))
        if self.kind == "pi":
            return pi_controller(p["kc"], p["ti_s"], model.ts_s)
        if not isinstance(model, ProcessModel) or len(model.elements) != 1 or len(model.outputs) != 1:
            raise ConfigError("controller: kind 'imc' needs a SISO model file with one [[model]] entry")
        (elem,) = model.elements.values()
        return imc_invert(elem.continuous(), float(p["lambda_s"]), model.ts_s)


@dataclass(frozen=True)
class ProcessModel:
    """A process model file in memory.

    Attributes
    ----------
    ts_s : float
    outputs, inputs : tuple of str
    elements : dict of (int, int) -> ElementSpec
        0-based ``(output, input)``; absent pairs are zero.
    controller : ControllerSpec or None
    """

    ts_s: float
    outputs: tuple[str, ...]
    inputs: tuple[str, ...]
    elements: dict = field(default_factory=dict)
    controller: ControllerSpec | None = None

    @property
    def shape(self) -> tuple[int, int]:
        return len(self.outputs), len(self.inputs)

    def tf_matrix(self):
        """The model as a :class:`~cpa_stream.sim.plant.TFMatrix` at ``ts_s``."""
        from cpa_stream.sim.plant import TFMatrix

        ny, nu = self.shape
        rows = tuple(tuple(self.elements[(i, j)].discrete(self.ts_s) if (i, j) in self.elements else None
                           for j in range(nu)) for i in range(ny))
        return TFMatrix(rows, self.ts_s, self.outputs, self.inputs)

    def with_element(self, i: int, j: int, spec: ElementSpec | None) -> ProcessModel:
        """A copy with ``G_ij`` replaced (None: removed)."""
        el = dict(self.elements)
        if spec is None:
            el.pop((i, j), None)
        else:
            el[(i, j)] = spec
        return replace(self, elements=el)

    def label(self, i: int, j: int) -> str:
        return f"{self.outputs[i]}←{self.inputs[j]}"


# --------------------------------------------------------------------------- reading
def _floats(val, where: str, *, positive: bool = False) -> tuple[float, ...]:
    vals = val if isinstance(val, list) else [val]
    try:
        out = tuple(float(x) for x in vals)
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: expected a number or a list of numbers, got {val!r}") from None
    if not all(math.isfinite(x) for x in out) or (positive and any(x <= 0 for x in out)):
        raise ConfigError(f"{where}: expected finite{' positive' if positive else ''} numbers, got {val!r}")
    return out


def _names(doc: dict, key: str) -> tuple[str, ...]:
    val = doc.get(key)
    if not isinstance(val, list) or not val or not all(isinstance(x, str) and x for x in val) or len(set(val)) != len(val):
        raise ConfigError(f"{key}: expected a non-empty list of distinct names, got {val!r}")
    return tuple(val)


def _element(entry: dict, k: int, outputs, inputs) -> tuple[tuple[int, int], ElementSpec]:
    where = f"model[{k}]"
    if not isinstance(entry, dict):
        raise ConfigError(f"{where}: expected a table, got {entry!r}")
    unknown = sorted(set(entry) - ELEMENT_KEYS)
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown}; expected some of {sorted(ELEMENT_KEYS)}")
    for key, names in (("output", outputs), ("input", inputs)):
        if entry.get(key) not in names:
            raise ConfigError(f"{where}.{key}: expected one of {list(names)}, got {entry.get(key)!r}")
    ij = (outputs.index(entry["output"]), inputs.index(entry["input"]))
    dead = _floats(entry.get("dead_time_s", 0.0), f"{where}.dead_time_s")
    if len(dead) != 1 or dead[0] < 0:
        raise ConfigError(f"{where}.dead_time_s: expected one number >= 0, got {entry.get('dead_time_s')!r}")
    fir = _floats(entry["theta_fir"], f"{where}.theta_fir") if "theta_fir" in entry else ()
    if ("gain" in entry) == ("num" in entry or "den" in entry):
        raise ConfigError(f"{where}: give either gain (+ tau_s, lead_s) or num + den, got keys {sorted(entry)}")
    if "gain" in entry:
        gain = _floats(entry["gain"], f"{where}.gain")
        if len(gain) != 1 or gain[0] == 0:
            raise ConfigError(f"{where}.gain: expected one non-zero number (leave out the entry of a zero G_ij), "
                              f"got {entry['gain']!r}")
        spec = ElementSpec(gain=gain[0],
                           tau_s=_floats(entry.get("tau_s", []), f"{where}.tau_s", positive=True),
                           lead_s=_floats(entry.get("lead_s", []), f"{where}.lead_s"), dead_time_s=dead[0], theta_fir=fir)
    else:
        if "num" not in entry or "den" not in entry:
            raise ConfigError(f"{where}: num and den go together, got keys {sorted(entry)}")
        spec = ElementSpec(num=_floats(entry["num"], f"{where}.num"), den=_floats(entry["den"], f"{where}.den"),
                           dead_time_s=dead[0], theta_fir=fir)
    try:
        spec.continuous()
    except ValueError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    return ij, spec


def _controller(doc) -> ControllerSpec | None:
    if doc is None:
        return None
    if not isinstance(doc, dict) or not isinstance(doc.get("kind"), str) or doc["kind"] not in CONTROLLER_KEYS:
        raise ConfigError(f"controller.kind: expected one of {sorted(CONTROLLER_KEYS)}, got {getattr(doc, 'get', lambda k: doc)('kind')!r}")
    allowed = CONTROLLER_KEYS[doc["kind"]]
    unknown = sorted(set(doc) - allowed)
    if unknown:
        raise ConfigError(f"controller: unknown key(s) {unknown} for kind {doc['kind']!r}; expected some of {sorted(allowed)}")
    if doc["kind"] == "imc" and "lambda_s" not in doc:
        raise ConfigError("controller: kind 'imc' needs lambda_s (the IMC filter time constant, s)")
    if doc["kind"] == "pi" and not {"kc", "ti_s"} <= set(doc):
        raise ConfigError("controller: kind 'pi' needs kc and ti_s (one per loop)")
    positive = {"lambda_s": "the IMC filter time constant, s", "ti_s": "integral time per loop, s",
                "move_suppression": "DMC move suppression"}
    for key, what in positive.items():
        if key in doc and not _floats(doc[key], f"controller.{key} ({what})", positive=True):
            raise ConfigError(f"controller.{key}: expected a number or a non-empty list, got {doc[key]!r}")
    if "kc" in doc:
        _floats(doc["kc"], "controller.kc (gain per loop)")
    for key in ("prediction_horizon", "control_horizon"):
        val = doc.get(key)
        if val is not None and not (isinstance(val, int) and not isinstance(val, bool) and 1 <= val <= 10_000):
            raise ConfigError(f"controller.{key}: expected a whole number of samples in 1..10000, got {val!r}")
    if doc["kind"] == "imc" and isinstance(doc["lambda_s"], list):
        raise ConfigError(f"controller.lambda_s: expected one number (s), got {doc['lambda_s']!r}")
    return ControllerSpec(doc["kind"], tuple((k, v) for k, v in sorted(doc.items()) if k != "kind"))


def loads_model(text: str, *, source: str = "<string>") -> ProcessModel:
    """Parse model-file text (see the module docstring)."""
    doc = parse_toml(text, source)
    unknown = sorted(set(doc) - TOP_KEYS)
    if unknown:
        raise ConfigError(f"{source}: unknown key(s) {unknown}; expected some of {sorted(TOP_KEYS)}")
    ts = doc.get("ts_s")
    if not isinstance(ts, (int, float)) or isinstance(ts, bool) or not (math.isfinite(ts) and ts > 0):
        raise ConfigError(f"ts_s: expected a sample time > 0 in seconds, got {ts!r}")
    outputs, inputs = _names(doc, "outputs"), _names(doc, "inputs")
    entries = doc.get("model")
    if not isinstance(entries, list) or not entries:
        raise ConfigError("model: expected at least one [[model]] entry (one per non-zero G_ij)")
    elements: dict = {}
    for k, entry in enumerate(entries):
        ij, spec = _element(entry, k, outputs, inputs)
        if ij in elements:
            raise ConfigError(f"model[{k}]: a second entry for {outputs[ij[0]]}/{inputs[ij[1]]}")
        if spec.dead_time_s / ts > MAX_DEAD_SAMPLES:
            raise ConfigError(f"model[{k}].dead_time_s: {spec.dead_time_s:g} s is {spec.dead_time_s / ts:.3g} samples "
                              f"of ts_s = {ts:g} s; at most {MAX_DEAD_SAMPLES:_} samples (check the units: seconds)")
        elements[ij] = spec
    return ProcessModel(float(ts), outputs, inputs, elements, _controller(doc.get("controller")))


def load_model(path: str | Path) -> ProcessModel:
    """Read a model file from disk."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no such model file: {path}")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: expected UTF-8 text, invalid byte at offset {exc.start}") from None
    return loads_model(text, source=str(path))


# --------------------------------------------------------------------------- writing
def _val(x) -> str:
    if isinstance(x, str):
        return '"' + x.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, (list, tuple)):
        return "[" + ", ".join(_val(v) for v in x) + "]"
    if isinstance(x, int):
        return str(x)
    return repr(float(x))


def dumps_model(pm: ProcessModel, *, header: str = "") -> str:
    """TOML text that :func:`loads_model` reads back into an equal :class:`ProcessModel`."""
    lines = [f"# {h}" for h in header.splitlines()]
    lines += [f"ts_s = {_val(pm.ts_s)}", f"outputs = {_val(pm.outputs)}", f"inputs = {_val(pm.inputs)}"]
    for (i, j), e in sorted(pm.elements.items()):
        lines += ["", "[[model]]", f"output = {_val(pm.outputs[i])}", f"input = {_val(pm.inputs[j])}"]
        if e.is_lag_form:
            lines.append(f"gain = {_val(e.gain)}")
            lines.append(f"tau_s = {_val(e.tau_s)}")
            if e.lead_s:
                lines.append(f"lead_s = {_val(e.lead_s)}")
        else:
            lines += [f"num = {_val(e.num)}", f"den = {_val(e.den)}"]
        lines.append(f"dead_time_s = {_val(e.dead_time_s)}")
        if e.theta_fir:
            lines.append(f"theta_fir = {_val(e.theta_fir)}")
    if pm.controller is not None:
        lines += ["", "[controller]", f"kind = {_val(pm.controller.kind)}"]
        lines += [f"{k} = {_val(v)}" for k, v in pm.controller.params]
    return "\n".join(lines) + "\n"


def write_model(pm: ProcessModel, path: str | Path, *, header: str = "") -> None:
    """Write ``pm`` as a model file."""
    Path(path).write_text(dumps_model(pm, header=header), encoding="utf-8")
