"""Closed-loop plant simulator and the thesis scenario library (numerical core, no I/O).

>>> from cpa_stream.sim import get_scenario
>>> res = get_scenario("harris-example").simulate(500, seed=0, reps=4)
>>> res.y.shape, res.ts_s
((4, 1, 500), 1.0)
"""
from __future__ import annotations

from cpa_stream.sim.controllers import (
    ControllerSS,
    DMCController,
    TransferController,
    imc_fopdt,
    imc_invert,
    imc_q,
    pi_controller,
)
from cpa_stream.sim.dither import DitherSpec
from cpa_stream.sim.loop import (
    ClosedLoop,
    closed_loop_radius,
    run_signals,
    simulate,
)
from cpa_stream.sim.mismatch import MISMATCH_PRESETS, Mismatch, parse_mismatch
from cpa_stream.sim.plant import DisturbanceModel, StateSpace, TFMatrix
from cpa_stream.sim.results import SimulationResult
from cpa_stream.sim.scenarios import Scenario, get_scenario, list_scenarios
from cpa_stream.sim.transfer import (
    ContinuousTF,
    DiscreteTF,
    discretise,
    fopdt,
    lags,
    second_order,
)

__all__ = [
    "ContinuousTF", "DiscreteTF", "discretise", "fopdt", "lags", "second_order",
    "TFMatrix", "StateSpace", "DisturbanceModel", "DitherSpec",
    "ControllerSS", "TransferController", "DMCController", "imc_fopdt", "imc_invert", "imc_q", "pi_controller",
    "ClosedLoop", "simulate", "run_signals", "closed_loop_radius", "SimulationResult",
    "Mismatch", "parse_mismatch", "MISMATCH_PRESETS", "Scenario", "get_scenario", "list_scenarios",
]
