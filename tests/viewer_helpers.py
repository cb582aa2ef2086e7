"""Look at a recording the way a user does: Rerun's web viewer in headless Chromium.

* the browser (:func:`ensure_browser`, :class:`ServedRecording`, :class:`ViewerPage`) is
  :mod:`replay.viewer_browser`, the one ``cpa-stream snapshot`` uses; here it installs
  what is missing (bounded by timeouts) or returns ``None`` with a reason, so tests skip visibly;
* :func:`colour_mask` / :func:`region_stats` turn a PNG into pixel statistics.

Used by ``tests/test_viewer_browser.py``.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from replay.viewer_browser import (  # noqa: F401  (re-exported: the tests' one import)
    CACHE, BrowserSetup, ServedRecording, ShotResult, ViewerPage, distinct_colours, load_rgb,
)
from replay.viewer_browser import ensure_browser as _ensure_browser


def ensure_browser(*, timeout_s: float = 600.0):
    """The browser for tests: installed when missing (``(None, reason)`` where it cannot be)."""
    return _ensure_browser(install=True, timeout_s=timeout_s)


# ----------------------------------------------------------------- pixel statistics
def colour_mask(rgb: np.ndarray, colour: tuple[int, int, int], tol: int = 24) -> np.ndarray:
    """Pixels within ``tol`` (per channel) of ``colour``."""
    return np.all(np.abs(rgb.astype(np.int16) - np.asarray(colour, np.int16)) <= tol, axis=-1)


def region(rgb: np.ndarray, x0: float, x1: float, y0: float, y1: float) -> np.ndarray:
    """A sub-image by fractions of width (x) and height (y)."""
    h, w = rgb.shape[:2]
    return rgb[int(y0 * h):int(y1 * h), int(x0 * w):int(x1 * w)]


def bbox(mask: np.ndarray) -> tuple[int, int, int, int] | None:
    """``(x0, x1, y0, y1)`` of the true pixels, or None."""
    ys, xs = np.nonzero(mask)
    return None if xs.size == 0 else (int(xs.min()), int(xs.max()), int(ys.min()), int(ys.max()))


def tint_mask(rgb: np.ndarray, colour: tuple[int, int, int], *, min_alpha: float = 0.5, tol: float = 14.0) -> np.ndarray:
    """Pixels that are ``colour`` laid over the picture's background with opacity ≥ ``min_alpha``
    (bar fills are translucent, so their pixels are blends, not the colour itself)."""
    px = rgb.reshape(-1, 3).astype(float)
    bg = np.median(px, axis=0)
    d = np.asarray(colour, float) - bg
    alpha = (px - bg) @ d / max(float(d @ d), 1e-9)
    resid = np.abs(px - (bg + alpha[:, None] * d)).max(axis=1)
    return ((alpha >= min_alpha) & (alpha <= 1.1) & (resid <= tol)).reshape(rgb.shape[:2])
