"""Publish whole signals on Zenoh as a live historian would: each tag on its key, paced by plant time.

A batch is put when its *last* sample has happened in plant time: at wall time
``start + (t_last − t_min) / speed``. ``speed`` is ``inf`` (or 0) for "as fast as
possible". Publishers use ``CongestionControl.BLOCK`` (the default DROP loses
part of a burst, docs/performance-notes.md#zenoh-publishing-and-subscribing) and the Zenoh encoding of the payloads
(``application/json``, or ``application/octet-stream;cpa-samples`` for ``encoding="binary"``); batches of all
topics are interleaved by plant time.

Examples
--------
>>> from cpa_stream.bus.zenoh_session import make_config, open_session
>>> with open_session(make_config("peer", listen=["tcp/127.0.0.1:0"], connect=[])) as session:
...     r = publish_signals(session, {"plant/a/L1/y": ([0.0, 1.0, 2.0], [1.0, 2.0, 3.0])},
...                         speed=float("inf"), batch_size=2)
>>> r.messages, r.samples
(2, 3)
"""
from __future__ import annotations

import math
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import zenoh

from cpa_stream.bus.matching import DEFAULT_GRACE_S, MatchTracker
from cpa_stream.errors import InvalidParameterError
from cpa_stream.payload import ZENOH_ENCODINGS, Encoding
from recorders.mcap_log import signal_batches

__all__ = ["PublishResult", "publish_signals", "declare_publishers", "wait_matching"]


@dataclass(frozen=True)
class PublishResult:
    """What :func:`publish_signals` sent: messages, samples, wall seconds, whether it was stopped, and the
    topics no subscriber ever matched (their messages went nowhere)."""

    messages: int
    samples: int
    elapsed_s: float
    stopped: bool
    unmatched: tuple[str, ...] = ()


def declare_publishers(session: zenoh.Session, topics, encoding: Encoding = "json") -> dict[str, zenoh.Publisher]:
    """One reliable, blocking publisher per topic, labelled with the payload ``encoding``."""
    label = zenoh.Encoding(ZENOH_ENCODINGS[encoding])
    return {
        t: session.declare_publisher(t, encoding=label,
                                     congestion_control=zenoh.CongestionControl.BLOCK,
                                     reliability=zenoh.Reliability.RELIABLE)
        for t in topics
    }


def wait_matching(publishers, timeout_s: float) -> bool:
    """Wait until every publisher has a matching subscriber; False if ``timeout_s`` ran out."""
    deadline = time.monotonic() + timeout_s
    while not all(p.matching_status.matching for p in publishers):
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.01)
    return True


def _schedule(signals: Mapping[str, tuple], batch_size: int,
              encoding: Encoding = "json") -> list[tuple[float, str, bytes, int]]:
    """``(t_last, topic, payload, n)`` of every batch, in the order they happen in plant time."""
    out = [(t_last, topic, payload, n) for topic, sig in signals.items()
           for _, t_last, topic, payload, n in signal_batches(topic, sig, batch_size, encoding)]
    out.sort(key=lambda b: b[0])
    return out


def publish_signals(
    session: zenoh.Session,
    signals: Mapping[str, tuple],
    *,
    speed: float = 1.0,
    batch_size: int = 10,
    stop_event: threading.Event | None = None,
    wait_subscribers_s: float = 0.0,
    match_grace_s: float = DEFAULT_GRACE_S,
    what: str = "publisher",
    encoding: Encoding = "json",
) -> PublishResult:
    """Publish ``{topic: (t, v)}`` (or ``(t, v, q)``) at plant pace × ``speed``.

    Parameters
    ----------
    session : zenoh.Session
    signals : mapping
        Topic → ``(t, v)`` or ``(t, v, q)`` arrays; topics are Zenoh keys (docs/formats.md#signals-and-topics).
    speed : float
        Plant seconds per wall second; ``inf`` or 0 publishes as fast as possible.
    batch_size : int
        Samples per message.
    stop_event : threading.Event, optional
        Set it to stop early (checked between batches and while waiting).
    wait_subscribers_s : float
        Before the first put, wait up to this long for every key to have a subscriber.
    match_grace_s, what : float, str
        Warn (as ``what``) when no subscriber matched any key after this many seconds
        (:class:`cpa_stream.bus.matching.MatchTracker`).
    encoding : {"json", "binary"}
        Payload encoding (docs/formats.md#sample-payload, docs/formats.md#binary-payload).

    Returns
    -------
    PublishResult
    """
    if batch_size < 1:
        raise InvalidParameterError(f"batch_size: expected a positive number of samples, got {batch_size}")
    if not (speed >= 0):
        raise InvalidParameterError(f"speed: expected a non-negative number (0 or inf: as fast as possible), got {speed}")
    fast = speed == 0 or math.isinf(speed)
    batches = _schedule(signals, batch_size, encoding)
    pubs = declare_publishers(session, signals.keys(), encoding)
    stop = stop_event or threading.Event()
    tracker = MatchTracker(match_grace_s, what).__enter__()
    for topic, pub in pubs.items():
        tracker.add(topic, pub)
    try:
        if wait_subscribers_s > 0:
            wait_matching(pubs.values(), wait_subscribers_s)
        start = time.monotonic()
        t_min = min((b[0] for b in batches), default=0.0) if fast else _first_t(signals)
        n = samples = 0
        for t_last, topic, payload, k in batches:
            if stop.is_set():
                break
            if not fast:
                delay = start + (t_last - t_min) / speed - time.monotonic()
                if delay > 0 and stop.wait(delay):
                    break
            pubs[topic].put(payload, timestamp=session.new_timestamp())
            n, samples = n + 1, samples + k
        elapsed = time.monotonic() - start
        return PublishResult(n, samples, elapsed, stop.is_set(), tracker.close())
    finally:
        tracker.close()
        for p in pubs.values():
            p.undeclare()


def _first_t(signals: Mapping[str, tuple]) -> float:
    firsts = [float(np.asarray(sig[0], dtype=np.float64)[0]) for sig in signals.values() if len(sig[0])]
    return min(firsts, default=0.0)
