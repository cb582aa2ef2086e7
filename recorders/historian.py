"""The historian recorder: a Zenoh key expression → MCAP log(s) (docs/formats.md#mcap-logs).

Decisions:

* **It records what it received.** Every sample's payload bytes are written
  unchanged; a payload that is not a valid sample payload is *still recorded*
  (a historian must not lose evidence) but counted as malformed, with the first
  few reasons, and its ``publish_time`` falls back to the receive time.
* ``log_time`` is the wall-clock receive time (``time.time_ns()`` when the sample
  is taken off the subscriber's queue); ``publish_time`` is the first sample's
  ``t`` in ns.
* **Never drop**: the subscriber's handler is a ``FifoChannel`` of large capacity
  (a full FIFO back-pressures Zenoh, it does not discard; a ``RingChannel`` would).
* **Rotation**: without rotation the output is exactly ``out``. With
  ``rotate_bytes`` and/or ``rotate_s`` the files are ``<stem>-0001<suffix>``,
  ``<stem>-0002<suffix>`` … next to ``out``; a file is opened at its first
  message, so idle periods make no empty files (a run that received nothing
  still leaves one valid, empty file). ``rotate_bytes`` compares against the
  bytes written plus the open, uncompressed chunk, so files stay at or under it.
* Zenoh ``DELETE`` samples carry no data: they are counted (``deletes``), not written.
* **Shutdown**: set ``stop_event`` (the CLI sets it from SIGINT/SIGTERM); the
  subscriber is undeclared, the samples already queued are drained and
  written, then the file is finished with its summary and footer. The open chunk is also flushed every ``flush_s``
  so a hard kill loses at most that much.
"""
from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import zenoh

from cpa_stream.bus.matching import DEFAULT_GRACE_S, recorder_alone_message
from cpa_stream.errors import InvalidParameterError, PayloadError
from cpa_stream.payload import decode_samples

from recorders.mcap_log import DEFAULT_CHUNK_SIZE, McapLogWriter, seconds_to_ns

__all__ = ["RecordResult", "Historian", "record", "FIFO_CAPACITY", "MAX_REASONS"]

log = logging.getLogger(__name__)
FIFO_CAPACITY = 100_000
MAX_REASONS = 5
_IDLE_SLEEP_S = (0.001, 0.02)
_DUTY_S = 0.05  # how often rotation-by-age and the periodic flush are checked


@dataclass(frozen=True)
class RecordResult:
    """What one recording run wrote.

    Attributes
    ----------
    files : tuple of str
        Output files, in order.
    messages, payload_bytes, malformed : int
        Messages written, their payload bytes, and how many of them were malformed.
    reasons : tuple of str
        The first few malformed reasons, ``"<topic>: <why>"``.
    per_topic : dict
        Messages per topic.
    duration_s : float
    deletes : int
        Zenoh DELETE samples received: they carry no samples, so they are counted, not written.
    """

    files: tuple[str, ...]
    messages: int
    payload_bytes: int
    malformed: int
    reasons: tuple[str, ...]
    per_topic: dict[str, int] = field(default_factory=dict)
    duration_s: float = 0.0
    deletes: int = 0

    def to_json(self) -> dict:
        return {"files": list(self.files), "messages": self.messages, "payload_bytes": self.payload_bytes,
                "malformed": self.malformed, "reasons": list(self.reasons), "per_topic": dict(self.per_topic),
                "duration_s": self.duration_s, "deletes": self.deletes}


class Historian:
    """Rotating MCAP sink with counts; feed it with :meth:`write` (the Zenoh loop is :func:`record`).

    Parameters
    ----------
    out : path
        Output file, or the name pattern's base when rotating.
    rotate_bytes, rotate_s : float, optional
        Start a new file past this size (bytes) or age (seconds).
    chunk_size : int
        MCAP chunk size in bytes.
    """

    def __init__(self, out: str | Path, *, rotate_bytes: float | None = None, rotate_s: float | None = None,
                 chunk_size: int = DEFAULT_CHUNK_SIZE) -> None:
        for name, val in (("rotate_bytes", rotate_bytes), ("rotate_s", rotate_s)):
            if val is not None and not val > 0:
                raise InvalidParameterError(f"{name}: expected a positive number or None, got {val}")
        self.out = Path(out)
        self.rotate_bytes, self.rotate_s, self.chunk_size = rotate_bytes, rotate_s, chunk_size
        self._rotating = rotate_bytes is not None or rotate_s is not None
        self._writer: McapLogWriter | None = None
        self._opened_at = 0.0
        self.files: list[str] = []
        self.messages = self.payload_bytes = self.malformed = self.deletes = 0
        self.reasons: list[str] = []
        self.per_topic: dict[str, int] = {}

    def _next_path(self) -> Path:
        if not self._rotating:
            return self.out
        return self.out.with_name(f"{self.out.stem}-{len(self.files) + 1:04d}{self.out.suffix}")

    def _open(self) -> McapLogWriter:
        path = self._next_path()
        path.parent.mkdir(parents=True, exist_ok=True)
        self._writer = McapLogWriter(path, chunk_size=self.chunk_size)
        self._opened_at = time.monotonic()
        self.files.append(str(path))
        return self._writer

    def _publish_time(self, topic: str, payload: bytes, log_time_ns: int) -> int:
        try:
            return seconds_to_ns(decode_samples(payload).t[0])
        except PayloadError as exc:
            self.malformed += 1
            if len(self.reasons) < MAX_REASONS:
                self.reasons.append(f"{topic}: {exc}")
            return log_time_ns

    def write(self, topic: str, payload: bytes, log_time_ns: int | None = None) -> None:
        """Record one received message (malformed ones too, counted)."""
        log_time_ns = time.time_ns() if log_time_ns is None else log_time_ns
        w = self._writer or self._open()
        w.write(topic, payload, log_time_ns, self._publish_time(topic, payload, log_time_ns))
        self.messages += 1
        self.payload_bytes += len(payload)
        self.per_topic[topic] = self.per_topic.get(topic, 0) + 1
        if self.rotate_bytes is not None and w.size_bytes >= self.rotate_bytes:
            self._finish_file()

    def tick(self) -> None:
        """Time-based duties: rotate by age (only a file that holds messages)."""
        w = self._writer
        if w is not None and self.rotate_s is not None and time.monotonic() - self._opened_at >= self.rotate_s:
            self._finish_file()

    def flush(self) -> None:
        if self._writer is not None:
            self._writer.flush()

    def _finish_file(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    def close(self, duration_s: float = 0.0) -> RecordResult:
        """Finish the open file (or write one empty valid file if nothing came) and report."""
        if self._writer is None and not self.files:
            self._open()
        self._finish_file()
        return RecordResult(tuple(self.files), self.messages, self.payload_bytes, self.malformed,
                            tuple(self.reasons), dict(self.per_topic), duration_s, self.deletes)


def record(
    session: zenoh.Session,
    key_expr: str,
    out: str | Path,
    *,
    rotate_bytes: float | None = None,
    rotate_s: float | None = None,
    stop_event: threading.Event | None = None,
    max_messages: int | None = None,
    duration_s: float | None = None,
    flush_s: float = 1.0,
    chunk_size: int = DEFAULT_CHUNK_SIZE,
    on_ready: Callable[[], None] | None = None,
    match_grace_s: float = DEFAULT_GRACE_S,
    on_progress: Callable[[int, int, float], None] | None = None,
    progress_s: float = 2.0,
) -> RecordResult:
    """Subscribe ``key_expr`` on ``session`` and record until stopped.

    Stops when ``stop_event`` is set, after ``max_messages`` messages, or after
    ``duration_s`` seconds, whichever comes first. ``on_ready`` is called once
    the subscriber is declared (the CLI prints a line tests wait for). When no
    message arrived within ``match_grace_s`` seconds (``<= 0``: never), it warns
    once, saying whether any peer is connected at all. ``on_progress(messages,
    payload_bytes, elapsed_s)`` is called every ``progress_s`` seconds (live count and rate).

    Returns
    -------
    RecordResult
    """
    hist = Historian(out, rotate_bytes=rotate_bytes, rotate_s=rotate_s, chunk_size=chunk_size)
    stop = stop_event or threading.Event()
    sub = session.declare_subscriber(key_expr, zenoh.handlers.FifoChannel(FIFO_CAPACITY))
    start = time.monotonic()
    deadline = None if duration_s is None else start + duration_s
    last_flush = last_duty = last_progress = start
    idle = _IDLE_SLEEP_S[0]
    warned = False
    if on_ready is not None:
        on_ready()
    try:
        while True:
            sample = sub.try_recv()
            if sample is not None:
                _take(hist, sample)
                if max_messages is not None and hist.messages >= max_messages:
                    break
            # Checked on every message too: under a steady stream the queue may never run empty.
            now = time.monotonic()
            if stop.is_set() or (deadline is not None and now >= deadline):
                break
            if now - last_duty >= _DUTY_S:
                hist.tick()
                last_duty = now
                if not warned and 0 < match_grace_s <= now - start and hist.messages == 0 and hist.deletes == 0:
                    warned = True
                    log.warning("%s", recorder_alone_message(session, key_expr, match_grace_s))
                if now - last_flush >= flush_s:
                    hist.flush()
                    last_flush = now
                if on_progress is not None and now - last_progress >= progress_s:
                    on_progress(hist.messages, hist.payload_bytes, now - start)
                    last_progress = now
            if sample is None:
                stop.wait(idle)
                idle = min(2 * idle, _IDLE_SLEEP_S[1])
            else:
                idle = _IDLE_SLEEP_S[0]
    finally:
        handler = sub.handler
        sub.undeclare()  # no new arrivals; what is queued stays readable until the channel closes
        try:
            _drain(handler, hist, max_messages)
        finally:
            result = hist.close(time.monotonic() - start)
    return result


def _drain(handler, hist: Historian, max_messages: int | None) -> None:
    """Write what was queued before the subscriber was undeclared (never drop what was received)."""
    while max_messages is None or hist.messages < max_messages:
        try:
            sample = handler.try_recv()
        except zenoh.ZError:  # "channel is empty and closed"
            return
        if sample is None:
            return
        _take(hist, sample)


def _take(hist: Historian, sample: zenoh.Sample) -> None:
    if sample.kind == zenoh.SampleKind.DELETE:
        hist.deletes += 1  # no payload, no samples: counted and reported, not written
    else:
        hist.write(str(sample.key_expr), sample.payload.to_bytes())
