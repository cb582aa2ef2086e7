"""Dither signals on set-points (``rd``) or inputs (``ud``): white Gaussian or binary.

``"prbs"`` is a random binary sequence ``±σ`` that may switch once every
``clock_samples`` samples, each level drawn independently from the seeded
generator (so channels and replicates are mutually independent, which the
correlation tests (docs/methods.md#dither-cross-correlation-test) rely on; shifted copies of one m-sequence would not
be). Its variance is exactly ``variance``; with ``clock_samples = 1`` it is white.

Examples
--------
>>> import numpy as np
>>> d = DitherSpec("prbs", variance=0.5, clock_samples=3)
>>> x = d.generate(np.random.default_rng(0), (2, 4, 9))
>>> x.shape, bool(np.allclose(np.abs(x), np.sqrt(0.5)))
((2, 4, 9), True)
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from cpa_stream.errors import InvalidParameterError

__all__ = ["DitherSpec", "DitherKind"]

DitherKind = Literal["white", "prbs"]


@dataclass(frozen=True)
class DitherSpec:
    """A zero-mean dither of given variance on every channel it is applied to.

    Attributes
    ----------
    kind : {"white", "prbs"}
    variance : float
        Per-channel variance (≥ 0; 0 means no dither).
    clock_samples : int
        Minimum samples between switches for ``"prbs"`` (ignored for white).
    channels : tuple of int or None
        Channels that carry the dither (None: all); the others get zero.
    """

    kind: DitherKind = "white"
    variance: float = 0.0
    clock_samples: int = 1
    channels: tuple[int, ...] | None = None

    def __post_init__(self):
        if self.kind not in ("white", "prbs"):
            raise InvalidParameterError(f"kind: expected 'white' or 'prbs', got {self.kind!r}")
        if not (math.isfinite(self.variance) and self.variance >= 0):
            raise InvalidParameterError(f"variance: expected a finite value >= 0, got {self.variance!r}")
        if int(self.clock_samples) != self.clock_samples or self.clock_samples < 1:
            raise InvalidParameterError(f"clock_samples: expected an integer >= 1, got {self.clock_samples!r}")

    def generate(self, rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
        """Draw a dither block of ``shape = (..., n_channels, N)``."""
        *lead, n_ch, n = shape
        sd = math.sqrt(self.variance)
        if self.kind == "white":
            out = sd * rng.standard_normal(shape)
        else:
            n_clock = -(-n // self.clock_samples)
            levels = sd * (2.0 * rng.integers(0, 2, size=(*lead, n_ch, n_clock)) - 1.0)
            out = np.repeat(levels, self.clock_samples, axis=-1)[..., :n]
        if self.channels is not None:
            bad = [c for c in self.channels if not 0 <= c < n_ch]
            if bad:
                raise InvalidParameterError(f"channels: expected indices in 0..{n_ch - 1}, got {bad}")
            mask = np.zeros(n_ch, dtype=bool)
            mask[list(self.channels)] = True
            out[..., ~mask, :] = 0.0
        return out
