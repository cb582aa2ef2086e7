"""Read sample MCAP logs (docs/formats.md#mcap-logs), surviving truncated or corrupt files and malformed payloads.

The reader walks the file record by record (:class:`replay.mcap_scan.RecordScan`,
built on mcap's public record parsers), so a log whose recorder was killed still
yields every complete chunk before the cut, and a chunk whose CRC or
decompression fails is skipped and counted, reading resumes at the next record
(as ``mcap recover`` does). The :class:`ReadReport` says what was skipped (bytes,
messages, log-time range), where reading stopped and why. Messages come in file
order, which for logs written by the recorder is receive order. Malformed
payloads, and payloads in a message encoding other than :data:`ACCEPTED_ENCODINGS`,
are skipped *and counted* (first few reasons kept), never dropped silently.

Topic filters are exact topics or Zenoh key expressions, matched with Zenoh's own
``KeyExpr.includes`` (:mod:`replay.topic_filter`): ``topics=["plant/area1/**"]``.

Examples
--------
>>> import io
>>> from recorders.mcap_log import write_signals
>>> buf = io.BytesIO()
>>> _ = write_signals(buf, {"plant/a/L1/y": ([0.0, 1.0, 2.0], [5.0, 6.0, 7.0])}, batch_size=2)
>>> signals, report = load_signals(io.BytesIO(buf.getvalue()))
>>> signals["plant/a/L1/y"].v.tolist(), report.messages, report.stopped_early, report.damaged
([5.0, 6.0, 7.0], 2, False, False)
"""
from __future__ import annotations

import mmap
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, NamedTuple

from mcap.records import Channel, Message, Metadata

from cpa_stream.errors import DataFileError, PayloadError
from cpa_stream.payload import MCAP_ENCODINGS, Samples, decode_samples

from recorders.mcap_log import LOG_TIME_METADATA
from replay.mcap_scan import RecordScan, SkippedRange
from replay.topic_filter import topic_matcher  # Zenoh key-expression semantics, the same as watch

__all__ = ["RawMessage", "ReadReport", "McapLogReader", "iter_samples", "iter_raw", "load_signals", "topic_matcher",
           "ACCEPTED_ENCODINGS", "SkippedRange"]

MAX_REASONS = 5
#: 2000-01-01T00:00:00Z: a ``log_time`` before it is no wall clock (a synthetic log counts from plant time 0)
WALL_CLOCK_FROM_NS = 946_684_800 * 10**9
#: Message encodings whose payloads ``replay`` and ``assess`` both decode (the JSON samples of
#: docs/formats.md#sample-payload and their binary form, docs/formats.md#binary-payload).
ACCEPTED_ENCODINGS = frozenset(MCAP_ENCODINGS.values())


class RawMessage(NamedTuple):
    """One stored message, payload bytes untouched."""

    topic: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes
    encoding: str


@dataclass(frozen=True)
class ReadReport:
    """What a read of one log found.

    Attributes
    ----------
    path : str
    messages : int
        Messages read on the selected topics (malformed ones included).
    malformed : int
        Of those, payloads that failed :func:`~cpa_stream.payload.decode_samples`
        (only counted by the sample readers).
    reasons : tuple of str
        The first few malformed reasons, ``"<topic> #<n>: <why>"``.
    stopped_early : bool
        True when the file ended before its footer (truncated, corrupt, or not closed).
    error : str or None
        Why reading stopped early.
    offset : int
        Byte offset after the last record read intact (where a damaged file stopped).
    per_topic : dict
        Messages per topic.
    skipped : tuple of SkippedRange
        Damaged chunks / records skipped (reading resumed after each).
    lost_messages : int or None
        Messages the writer recorded (summary statistics) that were not read, when known.
    trailing_bytes : int
        Bytes after the closing magic (ignored).
    """

    path: str
    messages: int = 0
    malformed: int = 0
    reasons: tuple[str, ...] = ()
    stopped_early: bool = False
    error: str | None = None
    offset: int = 0
    per_topic: dict[str, int] = field(default_factory=dict)
    skipped: tuple[SkippedRange, ...] = ()
    lost_messages: int | None = None
    trailing_bytes: int = 0

    @property
    def damaged(self) -> bool:
        """Anything short of a whole, well-formed log (exit status 3 territory)."""
        return bool(self.stopped_early or self.skipped or self.malformed or self.trailing_bytes)

    def skipped_time_range(self) -> str | None:
        """``"a–b s"`` of the skipped log times, when the file told them."""
        starts = [s.start_ns for s in self.skipped if s.start_ns is not None]
        ends = [s.end_ns for s in self.skipped if s.end_ns is not None]
        if not starts or not ends:
            return None
        return f"{min(starts) / 1e9:.9g}–{max(ends) / 1e9:.9g} s"

    def summary(self) -> str:
        """One line for stderr."""
        s = f"{self.path}: {self.messages} messages, {self.malformed} malformed"
        if self.reasons:
            s += f" (first: {self.reasons[0]})"
        if self.skipped:
            when = self.skipped_time_range()
            lost = "" if self.lost_messages is None else f", {self.lost_messages} messages"
            s += (f"; {len(self.skipped)} damaged chunk(s) skipped ({sum(x.bytes for x in self.skipped)} bytes{lost}"
                  + (f", log time {when}" if when else "") + f"; first: {self.skipped[0].reason})")
        if self.stopped_early:
            s += f"; stopped early at byte {self.offset}: {self.error}"
        if self.trailing_bytes:
            s += f"; {self.trailing_bytes} trailing byte(s) after the footer ignored"
        return s

    def to_dict(self) -> dict:
        return {"path": self.path, "messages": self.messages, "malformed": self.malformed,
                "stopped_early": self.stopped_early, "error": self.error, "offset": self.offset,
                "per_topic": dict(self.per_topic), "skipped": [x.to_dict() for x in self.skipped],
                "lost_messages": self.lost_messages, "trailing_bytes": self.trailing_bytes}


class McapLogReader:
    """One pass over a log; iterate :meth:`raw` or :meth:`samples`, then read :attr:`report`.

    Parameters
    ----------
    source : path or binary file object
    topics : iterable of str, optional
        Exact topics or ``*``/``**`` patterns; None reads all.
    """

    def __init__(self, source: str | Path | IO[bytes], topics: Iterable[str] | str | None = None) -> None:
        self._source = source
        self._match = topic_matcher(topics)
        self.path = str(source) if isinstance(source, (str, Path)) else getattr(source, "name", "<stream>")
        self._n = 0
        self._malformed = 0
        self._reasons: list[str] = []
        self._per_topic: dict[str, int] = {}
        self._stopped: tuple[bool, str | None] = (False, None)
        self._scan: RecordScan | None = None
        self._n_all = 0                   # messages on every topic (for the lost count)
        self._unknown_channel = 0
        self._match_all = topics is None
        self.log_time: str | None = None   #: "receive" / "plant" from the writer's metadata record; None: not said

    @property
    def report(self) -> ReadReport:
        """A snapshot of what was read so far."""
        scan = self._scan
        skipped = tuple(scan.skipped) if scan else ()
        lost = None
        if scan is not None and (skipped or self._stopped[0]) and scan.summary_message_count is not None \
                and self._match_all:
            lost = max(0, scan.summary_message_count - self._n_all)
        return ReadReport(self.path, self._n, self._malformed, tuple(self._reasons), self._stopped[0],
                          self._stopped[1], scan.offset if scan else 0, dict(self._per_topic), skipped, lost,
                          scan.trailing_bytes if scan else 0)

    def raw(self) -> Iterator[RawMessage]:
        """Yield the selected messages in file order (damaged chunks skipped and reported)."""
        buf, closer = _open_bytes(self._source)
        try:
            self._scan = scan = RecordScan(buf)
            _ = scan.summary                  # read now: the report outlives the mapping
            channels: dict[int, Channel] = {}
            for rec in scan.records():
                if isinstance(rec, Message):
                    ch = channels.get(rec.channel_id) or scan.summary["channels"].get(rec.channel_id)
                    self._n_all += 1
                    if ch is None:
                        self._unknown_channel += 1
                        continue
                    if not self._match(ch.topic):
                        continue
                    self._n += 1
                    self._per_topic[ch.topic] = self._per_topic.get(ch.topic, 0) + 1
                    yield RawMessage(ch.topic, rec.log_time, rec.publish_time, rec.data, ch.message_encoding)
                elif isinstance(rec, Channel):
                    channels[rec.id] = rec
                elif isinstance(rec, Metadata) and rec.name == LOG_TIME_METADATA:
                    self.log_time = rec.metadata.get("log_time")
            if scan.stopped:
                self._stopped = (True, scan.stopped)
            if self._unknown_channel:
                self._malformed += self._unknown_channel
                self._reasons.append(f"{self._unknown_channel} message(s) on a channel whose definition was in a "
                                     "damaged chunk")
        finally:
            self._scan_done = True
            closer()

    def _bad(self, msg: RawMessage, why: str) -> None:
        self._malformed += 1
        if len(self._reasons) < MAX_REASONS:
            self._reasons.append(f"{msg.topic} #{self._per_topic.get(msg.topic, 0)}: {why}")

    def samples(self) -> Iterator[tuple[str, int, Samples]]:
        """Yield ``(topic, log_time_ns, Samples)``; malformed payloads are counted and skipped."""
        for msg in self.raw():
            if msg.encoding not in ACCEPTED_ENCODINGS:
                self._bad(msg, f"message encoding {msg.encoding!r} is not one of {sorted(ACCEPTED_ENCODINGS)}")
                continue
            try:
                s = decode_samples(msg.data, encoding=msg.encoding)
            except PayloadError as exc:
                self._bad(msg, str(exc))
                continue
            yield msg.topic, msg.log_time_ns, s


def _open_bytes(source) -> tuple[object, object]:
    """The bytes of a path (memory-mapped) or of a binary file object from its position; and a closer."""
    if isinstance(source, (str, Path)):
        f = open(source, "rb")  # noqa: SIM115
        try:
            m = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
        except ValueError:                    # an empty file cannot be mapped
            f.close()
            return b"", lambda: None
        return m, lambda: (m.close(), f.close())
    return source.read(), lambda: None


class _ReportingIterator:
    """An iterator that also carries the reader's live :class:`ReadReport`."""

    def __init__(self, reader: McapLogReader, it: Iterator) -> None:
        self._reader, self._it = reader, it

    def __iter__(self):
        return self

    def __next__(self):
        return next(self._it)

    @property
    def report(self) -> ReadReport:
        return self._reader.report

    def wall_clock_ns(self, log_time_ns: int) -> int | None:
        """A message's ``log_time`` when it is a real receive time, else None (never invented).

        The writer's metadata record says so (``record``: receive, ``simulate``: plant time);
        a log without one (another recorder, or an older cpa-stream) counts as received
        at its log time when that is a plausible wall clock, from 2000-01-01 on.
        """
        said = self._reader.log_time
        if said == "receive" or (said is None and log_time_ns >= WALL_CLOCK_FROM_NS):
            return int(log_time_ns)
        return None


def iter_samples(path: str | Path | IO[bytes], topics: Iterable[str] | str | None = None) -> _ReportingIterator:
    """Iterate ``(topic, log_time_ns, Samples)``; the iterator's ``.report`` is the :class:`ReadReport`."""
    reader = McapLogReader(path, topics)
    return _ReportingIterator(reader, reader.samples())


def iter_raw(path: str | Path | IO[bytes], topics: Iterable[str] | str | None = None) -> _ReportingIterator:
    """Iterate :class:`RawMessage` (payload bytes untouched); ``.report`` as for :func:`iter_samples`."""
    reader = McapLogReader(path, topics)
    return _ReportingIterator(reader, reader.raw())


def load_signals(
    path: str | Path | IO[bytes],
    topics: Iterable[str] | str | None = None,
    *,
    strict: bool = False,
) -> tuple[dict[str, Samples], ReadReport]:
    """Read a whole log into ``{topic: Samples}`` (messages concatenated in file order).

    Parameters
    ----------
    strict : bool
        Raise :class:`DataFileError` if any payload was malformed or the file was
        cut, instead of returning what could be read with the report.
    """
    it = iter_samples(path, topics)
    parts: dict[str, list[Samples]] = {}
    for topic, _ns, s in it:
        parts.setdefault(topic, []).append(s)
    report = it.report
    if strict and report.damaged:
        raise DataFileError(f"{report.path}: expected a complete, well-formed log, got {report.summary()}")
    return {t: Samples.concatenate(p) for t, p in parts.items()}, report
