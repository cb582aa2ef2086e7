"""Read DESIGN §1 MCAP logs, surviving truncated or corrupt files and malformed payloads.

The reader walks the file record by record (mcap's ``StreamReader``), so a log
whose recorder was killed still yields every complete chunk before the cut,
and the :class:`ReadReport` says where reading stopped and why. Messages come
in file order, which for logs written by the recorder is receive order.
Malformed payloads are skipped *and counted* (first few reasons kept), never
dropped silently.

Topic filters are exact topics or Zenoh key expressions, matched with Zenoh's own
``KeyExpr.includes`` (:mod:`replay.topic_filter`): ``topics=["plant/area1/**"]``.

Examples
--------
>>> import io
>>> from recorders.mcap_log import write_signals
>>> buf = io.BytesIO()
>>> _ = write_signals(buf, {"plant/a/L1/y": ([0.0, 1.0, 2.0], [5.0, 6.0, 7.0])}, batch_size=2)
>>> signals, report = load_signals(io.BytesIO(buf.getvalue()))
>>> signals["plant/a/L1/y"].v.tolist(), report.messages, report.stopped_early
([5.0, 6.0, 7.0], 2, False)
"""
from __future__ import annotations

import os
import struct
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, NamedTuple

import zstandard
from mcap.exceptions import EndOfFile, McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Footer, Message
from mcap.stream_reader import StreamReader, breakup_chunk

from cpa_stream.errors import DataFileError, PayloadError
from cpa_stream.payload import Samples, decode_samples

from .topic_filter import topic_matcher  # Zenoh key-expression semantics, the same as watch

__all__ = ["RawMessage", "ReadReport", "McapLogReader", "iter_samples", "iter_raw", "load_signals", "topic_matcher"]

MAX_REASONS = 5
_UNKNOWN_SIZE = 4 << 30  # record size limit for a source we cannot measure (a pipe)
# What a cut or damaged file raises inside mcap / zstandard / struct.
_KNOWN_OPCODES = frozenset(int(op) for op in Opcode)


class _StrictStreamReader(StreamReader):
    """mcap's reader, but an unknown record type is damage, not something to skip.

    The MCAP spec lets readers skip unknown records for forward compatibility;
    a log written by this project has none, and a flipped opcode byte would
    otherwise drop a whole chunk silently and carry on with the next one (found
    by the damaged-file fuzz test), so a reader would yield a message sequence
    with a hole in it. Reading stops there and the report says why.
    """

    def _read_record(self, opcode: int, length: int):
        if opcode not in _KNOWN_OPCODES:
            raise McapError(f"unknown record type 0x{opcode:02x} ({length} bytes): damaged file")
        return super()._read_record(opcode, length)


_READ_ERRORS = (McapError, zstandard.ZstdError, EOFError, struct.error, ValueError, OSError, MemoryError)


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
    """

    path: str
    messages: int = 0
    malformed: int = 0
    reasons: tuple[str, ...] = ()
    stopped_early: bool = False
    error: str | None = None
    offset: int = 0
    per_topic: dict[str, int] = field(default_factory=dict)

    def summary(self) -> str:
        """One line for stderr."""
        s = f"{self.path}: {self.messages} messages, {self.malformed} malformed"
        if self.stopped_early:
            s += f"; stopped early at byte {self.offset}: {self.error}"
        return s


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
        self._offset = 0

    @property
    def report(self) -> ReadReport:
        """A snapshot of what was read so far."""
        return ReadReport(self.path, self._n, self._malformed, tuple(self._reasons), self._stopped[0],
                          self._stopped[1], self._offset, dict(self._per_topic))

    def _records(self, f: IO[bytes], size: int) -> Iterator:
        reader = _StrictStreamReader(f, skip_magic=False, emit_chunks=True, validate_crcs=True,
                                     record_size_limit=max(size, 1))
        for record in reader.records:
            if isinstance(record, Chunk):
                yield from breakup_chunk(record, validate_crc=True)
            else:
                yield record
            self._offset = f.tell()
        # The loop ends after the footer *and* the closing magic: resuming the reader past the footer
        # is what checks that magic, so a damaged file end is reported instead of passing as complete.

    def raw(self) -> Iterator[RawMessage]:
        """Yield the selected messages in file order."""
        f = open(self._source, "rb") if isinstance(self._source, (str, Path)) else self._source  # noqa: SIM115
        try:
            size = _stream_size(f)
            end = f.tell() + size if size != _UNKNOWN_SIZE else -1
            channels: dict[int, Channel] = {}
            footer = False
            try:
                for rec in self._records(f, size):
                    if isinstance(rec, Message):
                        ch = channels.get(rec.channel_id)
                        if ch is None:
                            raise McapError(f"message on unknown channel id {rec.channel_id}")
                        if not self._match(ch.topic):
                            continue
                        self._n += 1
                        self._per_topic[ch.topic] = self._per_topic.get(ch.topic, 0) + 1
                        yield RawMessage(ch.topic, rec.log_time, rec.publish_time, rec.data, ch.message_encoding)
                    elif isinstance(rec, Channel):
                        channels[rec.id] = rec
                    elif isinstance(rec, Footer):
                        footer = True
            except EndOfFile:
                where = "between records" if self._offset == end else "inside a record"
                self._stopped = (True, f"file ends {where} without a footer (writer killed, or still writing?)")
                return
            except _READ_ERRORS as exc:
                self._stopped = (True, f"{type(exc).__name__}: {exc}")
                return
            if not footer:
                self._stopped = (True, "file ends without a footer (writer killed, or still writing?)")
        finally:
            if f is not self._source:
                f.close()

    def _bad(self, msg: RawMessage, why: str) -> None:
        self._malformed += 1
        if len(self._reasons) < MAX_REASONS:
            self._reasons.append(f"{msg.topic} #{self._per_topic.get(msg.topic, 0)}: {why}")

    def samples(self) -> Iterator[tuple[str, int, Samples]]:
        """Yield ``(topic, log_time_ns, Samples)``; malformed payloads are counted and skipped."""
        for msg in self.raw():
            if msg.encoding != "json":
                self._bad(msg, f"message encoding {msg.encoding!r}, expected 'json'")
                continue
            try:
                s = decode_samples(msg.data)
            except PayloadError as exc:
                self._bad(msg, str(exc))
                continue
            yield msg.topic, msg.log_time_ns, s


def _stream_size(f) -> int:
    """Bytes left in a seekable source (the largest record it can hold); 4 GiB for a pipe."""
    try:
        pos = f.tell()
        end = f.seek(0, os.SEEK_END)
        f.seek(pos)
    except (OSError, AttributeError):
        return _UNKNOWN_SIZE
    return end - pos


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
    if strict and (report.stopped_early or report.malformed):
        raise DataFileError(f"path: expected a complete, well-formed log, got {report.summary()}"
                            + (f"; first: {report.reasons[0]}" if report.reasons else ""))
    return {t: Samples.concatenate(p) for t, p in parts.items()}, report
