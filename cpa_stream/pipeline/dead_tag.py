"""Constant or frozen process values: checked before any test or fit sees the window.

A dead transmitter, a historian tag that stopped updating, or a value held by a
failed interface gives a window of one repeated number (or nearly so). ADF, KPSS
and the AR fit then fail inside statsmodels / the linear algebra with messages
that do not say why; this check says it in the plant's words first.

Examples
--------
>>> import numpy as np
>>> frozen_reason(np.full(500, 3.2))
'constant signal (dead tag?): all 500 samples equal 3.2'
>>> frozen_reason(np.random.default_rng(0).standard_normal(500)) is None
True
"""
from __future__ import annotations

import numpy as np

__all__ = ["frozen_reason", "MAX_UNCHANGED"]

#: A window whose consecutive samples are unchanged this often is frozen (a held value with rare steps).
MAX_UNCHANGED = 0.95


def frozen_reason(y) -> str | None:
    """Why ``y`` cannot be assessed as a live signal (constant or frozen), or None."""
    x = np.asarray(y, dtype=float)
    if x.size < 2 or not np.isfinite(x).all():
        return None
    spread = float(np.ptp(x))
    if spread <= 1e-12 * max(1.0, float(np.abs(x).max())):
        return f"constant signal (dead tag?): all {x.size} samples equal {float(x[0]):.6g}"
    unchanged = float(np.mean(np.diff(x) == 0))
    if unchanged >= MAX_UNCHANGED:
        return (f"constant signal (dead tag?): frozen, {unchanged:.1%} of consecutive samples unchanged "
                f"(limit {MAX_UNCHANGED:.0%})")
    return None
