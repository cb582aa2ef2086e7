"""Bounds on the method's settings that the type checks of a configuration cannot see.

Each check states the limit and the reason, at configuration load, so that a
setting that would allocate absurd memory, give a meaningless index or make every
window fail is refused before any data is read:

* ``delay_samples`` (the Harris horizon ``b``) must be smaller than ``window``:
  with ``b ≥ N`` the minimum-variance part of the impulse response is the whole
  window and ξ = 1 trivially (Harris 1989; docs/methods.md#harris-index).
* ``reps × max(window, delay_samples)`` floats are one window's bootstrap block
  (replicate series and impulse responses): at most :data:`MAX_BLOCK_BYTES`.
* ``reps`` must give the requested interval ``level`` an order statistic on both
  sides: ``floor((reps + 1)·(1 − level)/2) ≥ 1`` (the rank convention of
  :mod:`cpa_stream.assess.intervals`), i.e. ``reps ≥ 2/(1 − level) − 1`` (39 at 95 %).

Examples
--------
>>> check_bounds({"window": 1000, "reps": 1000, "level": 0.95, "delay_samples": 3}, "loop 'L1'")
>>> min_reps(0.95), min_reps(0.99)
(39, 199)
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from cpa_stream.errors import ConfigError

__all__ = ["MAX_BLOCK_BYTES", "MAX_WINDOW", "check_bounds", "min_reps"]

#: One window's bootstrap block (float64) may use at most this many bytes.
MAX_BLOCK_BYTES = 4 << 30
#: Samples per window; 10**7 samples is four months at 1 s and already 80 MB per signal.
MAX_WINDOW = 10_000_000


def min_reps(level: float) -> int:
    """Smallest ``reps`` whose lower rank ``floor((reps + 1)·(1 − level)/2)`` is at least 1."""
    return max(2, math.ceil(2.0 / (1.0 - level) - 1.0 - 1e-9))


def check_bounds(values: Mapping[str, Any], where: str) -> None:
    """Refuse settings outside the method's limits (see the module notes); ``values`` is a merged table."""
    window, reps, level = values.get("window"), values.get("reps"), values.get("level")
    delay = values.get("delay_samples")
    if isinstance(window, int) and window > MAX_WINDOW:
        raise ConfigError(f"{where}: 'window' ({window}) must be <= {MAX_WINDOW:_} samples; a longer window "
                          "holds more than a few months of 1 s data per signal in memory")
    if isinstance(delay, int) and isinstance(window, int) and delay >= window:
        raise ConfigError(f"{where}: 'delay_samples' ({delay}) must be < 'window' ({window}): with b >= N the "
                          "minimum-variance part is the whole window and the Harris index is 1 whatever the loop does")
    if isinstance(reps, int) and isinstance(window, int):
        span = max(window, delay if isinstance(delay, int) else 0)
        need = reps * span * 8
        if need > MAX_BLOCK_BYTES:
            raise ConfigError(f"{where}: 'reps' x 'window' = {reps} x {span} float64 = {need / 2**30:.3g} GiB per "
                              f"window's bootstrap block; the limit is {MAX_BLOCK_BYTES / 2**30:.0f} GiB: lower "
                              "'reps' or 'window'")
    if isinstance(reps, int) and isinstance(level, float):
        low = min_reps(level)
        if reps < low:
            raise ConfigError(f"{where}: 'reps' ({reps}) is too small for 'level' {level:g}: the interval limits are "
                              f"the floor((reps + 1)·(1 - level)/2)-th order statistics, which needs reps >= {low}")
