"""Checks on a resume point: bus claims against the data's own time, windows a resume can no longer compute.

A worker resumes from its own ``--state`` log. With ``watch --resume-from-bus``
it may also take the last window that live results buses answer on
``cpa/*/window`` (a handover while the old worker is still up), but anyone on
the bus can answer that ``get``: one reply ``{"loop": "L1", "window": 1000000000}``
used to silence L1 for good. So a bus claim is only believed when the data
agrees: the claimed window must have *ended* by the latest sample this worker
has itself received for the loop (:func:`check_claims`). A claim past that, or
for a loop with no sample yet, is ignored and reported, and the worker resumes
from its log.

:func:`unreachable_windows` counts, from a resumed loop's first live sample,
the windows after the resume point that can no longer be complete when no
history answered: they are reported as lost at once, not only when (or if) the
next window is published.

Examples
--------
>>> from cpa_stream.config import load_config
>>> cfg = load_config('[defaults]\\nwindow = 100\\nhop = 50\\nmax_order = 4\\n[[loop]]\\nname = "L1"\\n'
...                   'ts_s = 1.0\\nt0_s = 0.0\\ndelay_samples = 2\\ny = "plant/a/L1/y"\\n')
>>> unit = cfg.loops[0]
>>> window_end_s(unit, 3), unreachable_windows(unit, done=3, first_t=1000.0)
(249.0, 16)
>>> ok, ignored = check_claims(cfg, {"L1": 10**9}, {"plant/a/L1/y": 1234.0})
>>> ok, ignored["L1"]["window"]
({}, 1000000000)
"""
from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

from cpa_stream.config import PipelineConfig
from cpa_stream.errors import PayloadError
from cpa_stream.payload import Samples, decode_samples

__all__ = ["window_end_s", "unreachable_windows", "latest_times", "check_claims"]


def window_end_s(unit, window: int) -> float:
    """Plant time of the last sample of ``window`` on the loop's grid ``t0_s + k·ts_s``."""
    return float(unit.t0_s) + (window * unit.hop + unit.window - 1) * unit.ts_s


def unreachable_windows(unit, done: int, first_t: float) -> int:
    """Windows after ``done`` that start before ``first_t``: without history they can never be complete."""
    first_full = math.ceil((first_t - float(unit.t0_s)) / (unit.hop * unit.ts_s) - 1e-9)
    return max(0, first_full - done - 1)


def latest_times(messages: Iterable[tuple[str, Any, int]], topics: Iterable[str]) -> dict[str, float]:
    """Latest sample time per topic among ``(topic, payload, receive_ns)`` messages (undecodable ones skipped)."""
    wanted, out = set(topics), {}
    for topic, data, _ in messages:
        if topic not in wanted:
            continue
        try:
            s = data if isinstance(data, Samples) else decode_samples(bytes(data))
        except PayloadError:
            continue
        if len(s):
            out[topic] = max(out.get(topic, -math.inf), float(np.max(s.t)))
    return out


def check_claims(config: PipelineConfig, claims: Mapping[str, int],
                 latest: Mapping[str, float]) -> tuple[dict[str, int], dict[str, dict[str, Any]]]:
    """``(believed, ignored)``: a claim is believed when its window ended by the loop's latest received sample."""
    units = {u.name: u for u in config.units}
    believed: dict[str, int] = {}
    ignored: dict[str, dict[str, Any]] = {}
    for loop, w in claims.items():
        unit = units.get(loop)
        if unit is None or unit.t0_s is None:
            continue
        times = [latest[t] for t in unit.signals.values() if t in latest]
        end = window_end_s(unit, w)
        if not times:
            ignored[loop] = {"window": w, "end_s": end, "data_s": None,
                             "reason": "no sample of the loop received yet to check it against"}
        elif end > max(times):
            ignored[loop] = {"window": w, "end_s": end, "data_s": max(times),
                             "reason": "the claimed window ends after the latest sample received"}
        else:
            believed[loop] = w
    return believed, ignored
