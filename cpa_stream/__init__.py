"""cpa-stream: streaming control-loop performance assessment.

The numerical core (everything outside :mod:`cpa_stream.bus` and
:mod:`cpa_stream.cli`) is pure: arrays in, frozen dataclasses out, no I/O and no
zenoh / mcap / rerun imports (``tests/test_layering.py`` enforces it).
"""
from __future__ import annotations

__version__ = "0.1.0"
__all__ = ["__version__"]
