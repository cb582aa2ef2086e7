"""Replay an MCAP log (docs/formats.md#mcap-logs) onto Zenoh: ``read → put`` with the *same* payload bytes.

Pacing follows the samples' plant time: a message is put at wall time
``start + (t_last − t_last₀) / speed``, where ``t_last`` is the message's last
sample time (when a live historian would have sent it) and ``t_last₀`` the
first message's ``t_last``. ``speed = inf`` (or 0) replays as fast as possible.
A message whose payload cannot be decoded is still replayed (byte-for-byte, it
is what the bus carried) but counted; it is paced by its ``publish_time``.
Each put carries the Zenoh encoding of its channel's payload encoding; with
``encoding`` given, decodable payloads are re-encoded to it first
(docs/formats.md#binary-payload).

Examples
--------
>>> import io
>>> from cpa_stream.bus.zenoh_session import make_config, open_session
>>> from recorders.mcap_log import write_signals
>>> log = io.BytesIO()
>>> _ = write_signals(log, {"plant/a/L1/y": ([0.0, 1.0], [1.0, 2.0])}, batch_size=1)
>>> _ = log.seek(0)
>>> with open_session(make_config("peer", listen=["tcp/127.0.0.1:0"], connect=[])) as s:
...     r = replay_to_zenoh(log, s, speed=float("inf"))
>>> r.messages, r.read.stopped_early
(2, False)
"""
from __future__ import annotations

import json
import math
import threading
import time
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import IO

import zenoh

from cpa_stream.bus.matching import DEFAULT_GRACE_S, MatchTracker
from cpa_stream.errors import InvalidParameterError, PayloadError
from cpa_stream.payload import ZENOH_ENCODINGS, Encoding, decode_samples, encode_samples, payload_encoding

from recorders.publisher import declare_publishers, wait_matching

from replay.mcap_log import ReadReport, iter_raw

__all__ = ["ReplayReport", "replay_to_zenoh"]


@dataclass(frozen=True)
class ReplayReport:
    """What a replay put on the bus.

    Attributes
    ----------
    messages, payload_bytes : int
        Messages (and their bytes) put.
    undecodable : int
        Of those, payloads without a readable ``t`` (paced by publish_time instead).
    elapsed_s : float
    stopped : bool
        True if ``stop_event`` ended it early.
    read : ReadReport
        The log reader's report (truncation, per-topic counts).
    unmatched : tuple of str
        Topics no subscriber ever matched: their messages went nowhere.
    """

    messages: int
    payload_bytes: int
    undecodable: int
    elapsed_s: float
    stopped: bool
    read: ReadReport
    unmatched: tuple[str, ...] = ()


def _last_t(data: bytes, publish_time_ns: int, encoding: str = "json") -> tuple[float, bool]:
    """Plant time of a message's last sample, cheaply (json: the bytes are not re-validated)."""
    if encoding == "binary":
        try:
            return float(decode_samples(data, encoding="binary").t[-1]), True
        except PayloadError:
            return publish_time_ns * 1e-9, False
    try:
        t = json.loads(data)["t"]
        t = t[-1] if isinstance(t, list) else t
        if isinstance(t, (int, float)) and not isinstance(t, bool) and math.isfinite(t):
            return float(t), True
    except (ValueError, TypeError, KeyError, IndexError):
        pass
    return publish_time_ns * 1e-9, False


def _as_encoding(data: bytes, label: str, want: Encoding | None) -> tuple[bytes, Encoding]:
    """``(payload, its encoding)``: the recorded bytes, or re-encoded to ``want`` when they decode."""
    try:
        have = payload_encoding(label, data)
    except PayloadError:                 # a channel encoding we do not know: forwarded as JSON-labelled bytes
        return data, "json"
    if want is None or want == have:
        return data, have
    try:
        s = decode_samples(data, encoding=have)
    except PayloadError:                 # forwarded as recorded: the receiver counts it
        return data, have
    return encode_samples(s.t, s.v, s.q, encoding=want), want


def replay_to_zenoh(
    path: str | Path | IO[bytes],
    session: zenoh.Session,
    *,
    speed: float = 1.0,
    topics: Iterable[str] | str | None = None,
    stop_event: threading.Event | None = None,
    wait_subscribers_s: float = 0.0,
    match_grace_s: float = DEFAULT_GRACE_S,
    encoding: Encoding | None = None,
) -> ReplayReport:
    """Put every (selected) message of a log on ``session``, paced by plant time × ``speed``.

    Parameters
    ----------
    path : path or binary file
    session : zenoh.Session
    speed : float
        Plant seconds per wall second; ``inf`` or 0: as fast as possible.
    topics : iterable of str, optional
        Exact topics or ``*``/``**`` patterns.
    stop_event : threading.Event, optional
    wait_subscribers_s : float
        Wait up to this long for a subscriber on each topic before its first put.
    match_grace_s : float
        Warn when no subscriber matched any topic after this many seconds.
    encoding : {"json", "binary"} or None
        Re-encode decodable payloads to this encoding; None (default): the recorded bytes.
    """
    if not (speed >= 0):
        raise InvalidParameterError(f"speed: expected a non-negative number (0 or inf: as fast as possible), got {speed}")
    fast = speed == 0 or math.isinf(speed)
    stop = stop_event or threading.Event()
    it = iter_raw(path, topics)
    pubs: dict[str, zenoh.Publisher] = {}
    n = nbytes = undecodable = 0
    start = time.monotonic()
    t_first: float | None = None
    tracker = MatchTracker(match_grace_s, "cpa-stream replay --publish").__enter__()
    try:
        for msg in it:
            if stop.is_set():
                break
            pub = pubs.get(msg.topic)
            if pub is None:
                pub = pubs[msg.topic] = declare_publishers(session, [msg.topic])[msg.topic]
                tracker.add(msg.topic, pub)
                if wait_subscribers_s > 0:
                    wait_matching([pub], wait_subscribers_s)
            data, enc = _as_encoding(msg.data, msg.encoding, encoding)
            t_last, ok = _last_t(data, msg.publish_time_ns, enc)
            undecodable += not ok
            if not fast:
                t_first = t_last if t_first is None else t_first
                delay = start + (t_last - t_first) / speed - time.monotonic()
                if delay > 0 and stop.wait(delay):
                    break
            pub.put(data, encoding=zenoh.Encoding(ZENOH_ENCODINGS[enc]), timestamp=session.new_timestamp())
            n, nbytes = n + 1, nbytes + len(data)
    finally:
        unmatched = tracker.close()
        for p in pubs.values():
            p.undeclare()
    return ReplayReport(n, nbytes, undecodable, time.monotonic() - start, stop.is_set(), it.report, unmatched)
