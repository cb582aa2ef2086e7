"""Controllers for the closed-loop simulator (all linear once realised, see :mod:`.base`)."""
from __future__ import annotations

from .base import ControllerSS, TransferController
from .dmc import DMCController
from .imc import imc_fopdt, imc_invert, imc_q
from .pi import pi_controller

__all__ = ["ControllerSS", "TransferController", "DMCController", "imc_fopdt", "imc_invert", "imc_q", "pi_controller"]
