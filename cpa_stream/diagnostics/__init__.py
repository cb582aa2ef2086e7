"""Loop diagnostics beside the Harris index (numerical core: arrays in, frozen results out, no I/O).

* :mod:`.validity` — is the window fit to assess (frozen tag, compression,
  saturation, spikes, time stamps)?
* :mod:`.oscillation` — regular oscillations and their period; plant-wide grouping.
* :mod:`.stiction` — valve stiction by independent methods.
* :mod:`.deadtime` — dead time from OP→PV data; sensitivity of ξ to the horizon.
* :mod:`.diagnosis` — one ordered list of findings with recommendations per loop.

Methods and papers: ``docs/diagnostics.md``.
"""
from __future__ import annotations
