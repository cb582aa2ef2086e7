"""Controllers for the closed-loop simulator (all linear once realised, see :mod:`.base`)."""
from __future__ import annotations

from cpa_stream.sim.controllers.base import ControllerSS, TransferController
from cpa_stream.sim.controllers.dmc import DMCController
from cpa_stream.sim.controllers.imc import imc_fopdt, imc_invert, imc_q
from cpa_stream.sim.controllers.pi import pi_controller

__all__ = ["ControllerSS", "TransferController", "DMCController", "imc_fopdt", "imc_invert", "imc_q", "pi_controller"]
