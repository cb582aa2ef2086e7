"""Replay an MCAP log (docs/formats.md#mcap-logs) straight into the pipeline, as fast as the assessments allow.

The payload bytes go to ``feed`` exactly as the live source hands them over
(``feed(topic, payload_bytes, receive_time_ns)``, the log time where it is a receive
time, else None: a simulated log's plant time is no wall clock), in file order — for
a log the recorder wrote, receive order. The pipeline decodes, aligns and counts bad
payloads, unknown topics, gaps … as it does live, and its seeds depend only on
(base seed, loop, window start), so a replay gives the same windows and
intervals as the live run that recorded the log (same configuration, every
window assessed: live runs should use ``backlog = "keep_all"`` for that).

:func:`replay_config` switches every loop to ``backlog = "keep_all"``: a replay
never skips a window. So that a log far longer than memory does not queue all
its windows, reading pauses while more than ``max_pending`` windows wait for the
worker (:func:`replay_to_pipeline`).

Examples
--------
>>> import io
>>> import numpy as np
>>> from cpa_stream.config import load_config
>>> from cpa_stream.stream import Pipeline
>>> from recorders.mcap_log import write_signals
>>> log = io.BytesIO()
>>> y = np.random.default_rng(0).standard_normal(300)
>>> _ = write_signals(log, {"plant/a/L1/y": (np.arange(300.0), y)}, batch_size=50)
>>> cfg = replay_config(load_config('''
... [defaults]
... window = 100
... hop = 100
... stationarity = "off"
... [[loop]]
... name = "L1"
... ts_s = 1.0
... delay_samples = 2
... y = "plant/a/L1/y"
... '''))
>>> seen = []
>>> p = Pipeline(cfg, assess=lambda y, **kw: float(np.var(y)), on_result=seen.append)
>>> rep = replay_to_pipeline(io.BytesIO(log.getvalue()), p.feed, pending=lambda: p.stats()["queue_depth"])
>>> p.close()
>>> rep.messages, [r.window for r in seen]
(6, [0, 1, 2])
"""
from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import IO

from cpa_stream.config import PipelineConfig
from cpa_stream.errors import InvalidParameterError

from replay.mcap_log import ACCEPTED_ENCODINGS, ReadReport, iter_raw

__all__ = ["PipelineReplayReport", "replay_to_pipeline", "replay_config"]


@dataclass(frozen=True)
class PipelineReplayReport:
    """What a replay fed.

    Attributes
    ----------
    messages, payload_bytes : int
    elapsed_s : float
        Wall time of reading and feeding (the caller's flush/close comes after).
    waits : int
        Times reading paused for the worker (``max_pending``).
    stopped : bool
        ``stop_event`` ended it early.
    read : ReadReport
        The reader's report (truncation, skipped chunks, per-topic counts).
    refused_encoding : int
        Messages not fed because their encoding is not one of
        :data:`~replay.mcap_log.ACCEPTED_ENCODINGS` (``assess`` skips the same ones).
    """

    messages: int
    payload_bytes: int
    elapsed_s: float
    waits: int
    stopped: bool
    read: ReadReport
    refused_encoding: int = 0

    def to_dict(self) -> dict:
        return {"messages": self.messages, "payload_bytes": self.payload_bytes, "elapsed_s": self.elapsed_s,
                "waits": self.waits, "stopped": self.stopped, "refused_encoding": self.refused_encoding,
                "read": self.read.to_dict()}


def replay_config(config: PipelineConfig) -> PipelineConfig:
    """The same configuration with ``backlog = "keep_all"`` everywhere (a replay skips no window)."""
    return replace(config, defaults=replace(config.defaults, backlog="keep_all"),
                   loops=[replace(u, backlog="keep_all") for u in config.loops],
                   groups=[replace(u, backlog="keep_all") for u in config.groups])


def replay_to_pipeline(
    path: str | Path | IO[bytes],
    feed: Callable[[str, bytes, int], None],
    *,
    topics: Iterable[str] | str | None = None,
    pending: Callable[[], int] | None = None,
    max_pending: int = 64,
    stop_event: threading.Event | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> PipelineReplayReport:
    """Feed every (selected) message of a log to ``feed`` in file order.

    Parameters
    ----------
    path : path or binary file
    feed : callable
        ``feed(topic, payload_bytes, receive_time_ns)`` — :meth:`Pipeline.feed` or
        :meth:`StreamRunner.feed <cpa_stream.stream.runner.StreamRunner.feed>`.
    topics : iterable of str, optional
        Exact topics or ``*``/``**`` patterns (default: all; unknown ones are counted by the pipeline).
    pending : callable, optional
        Windows waiting for the worker; with it, reading pauses above ``max_pending``.
    stop_event : threading.Event, optional
    progress : callable, optional
        ``progress(messages, payload_bytes)`` every 1000 messages.
    """
    if max_pending < 1:
        raise InvalidParameterError(f"max_pending: expected a positive number of windows, got {max_pending}")
    stop = stop_event or threading.Event()
    it = iter_raw(path, topics)
    n = nbytes = waits = refused = 0
    start = time.monotonic()
    for msg in it:
        if stop.is_set():
            break
        if msg.encoding not in ACCEPTED_ENCODINGS:
            refused += 1
            continue
        feed(msg.topic, msg.data, it.wall_clock_ns(msg.log_time_ns))   # a receive time, or None
        n, nbytes = n + 1, nbytes + len(msg.data)
        if n % 64 == 0 and pending is not None:
            while pending() > max_pending and not stop.is_set():
                waits += 1
                time.sleep(0.002)
        if progress is not None and n % 1000 == 0:
            progress(n, nbytes)
    return PipelineReplayReport(n, nbytes, time.monotonic() - start, waits, stop.is_set(), it.report, refused)
