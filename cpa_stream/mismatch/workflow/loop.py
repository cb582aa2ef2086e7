"""A simulator closed loop from model files: the controller's model, the true plant, disturbance and dither."""
from __future__ import annotations

from cpa_stream.errors import ConfigError
from cpa_stream.config.model_file import ProcessModel
from cpa_stream.sim.dither import DitherSpec
from cpa_stream.sim.loop import ClosedLoop
from cpa_stream.sim.plant import DisturbanceModel
from cpa_stream.sim.transfer import fopdt

__all__ = ["build_loop"]


def build_loop(model: ProcessModel, plant: ProcessModel | None = None, *, noise_variance: float = 0.1,
               disturbance_tau_s: float = 5.0, input_dither_variance: float = 1.0,
               setpoint_dither_variance: float = 0.0, dither_kind: str = "white") -> ClosedLoop:
    """``ClosedLoop`` with ``Ĝ`` and the controller from ``model`` and ``G`` from ``plant`` (default: ``model``).

    The disturbance is ``1/(τ_d s + 1)`` on white noise of ``noise_variance`` per output.

    Examples
    --------
    >>> from cpa_stream.config.model_file import loads_model
    >>> pm = loads_model('ts_s = 1.0\\noutputs = ["y"]\\ninputs = ["u"]\\n[[model]]\\noutput = "y"\\ninput = "u"\\n'
    ...                  'gain = 2.0\\ntau_s = [8.0]\\ndead_time_s = 2.0\\n[controller]\\nkind = "imc"\\nlambda_s = 6.0\\n')
    >>> build_loop(pm).simulate(100, seed=0).y.shape
    (1, 100)
    """
    plant = model if plant is None else plant
    if plant.shape != model.shape or plant.outputs != model.outputs or plant.inputs != model.inputs:
        raise ConfigError(f"plant: expected the model's outputs {list(model.outputs)} and inputs {list(model.inputs)}, "
                          f"got {list(plant.outputs)} and {list(plant.inputs)}")
    if model.controller is None:
        raise ConfigError("controller: the model file needs a [controller] table to be simulated")
    g_hat = model.tf_matrix()
    ny = len(model.outputs)
    dist = DisturbanceModel.diagonal([fopdt(1.0, disturbance_tau_s)] * ny, noise_variance, model.ts_s, model.outputs)
    dith = lambda v: DitherSpec(dither_kind, v) if v > 0 else None  # noqa: E731
    return ClosedLoop(plant.tf_matrix(), g_hat, model.controller.build(model if model.controller.kind == "imc" else g_hat),
                      dist, setpoint_dither=dith(setpoint_dither_variance), input_dither=dith(input_dither_variance))
