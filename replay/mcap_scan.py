"""A record-level scan of an MCAP file that survives damage, as ``mcap recover`` does.

The scan walks the top-level records itself (opcode, length, body) and parses
each body with mcap's public record classes (``mcap.records.*.read`` on a
``ReadDataStream``) and chunks with ``mcap.stream_reader.breakup_chunk``; it
never reaches into a reader's private methods. On damage it does not stop:

* a chunk whose CRC or decompression fails, or whose records do not parse, is
  skipped whole (its framing is intact, so the next record follows it);
* a record whose framing is damaged (unknown opcode, a length past the end of
  the file, a body that does not parse) is skipped by resynchronising on the next
  byte offset where a well-formed chunk, message index or data-end record starts;
* every skip is a :class:`SkippedRange`: byte offset, bytes, reason and, where
  the chunk header or the file's summary section tells, the log-time range.

The summary section (found through the footer, when the file end is intact)
supplies channels that a damaged chunk took with it and the message count the
writer recorded, so the reader can say how many messages were lost.

Examples
--------
>>> import io
>>> from recorders.mcap_log import write_signals
>>> buf = io.BytesIO()
>>> _ = write_signals(buf, {"plant/a/L1/y": ([0.0, 1.0], [5.0, 6.0])}, batch_size=1)
>>> scan = RecordScan(buf.getvalue())
>>> sum(type(r).__name__ == "Message" for r in scan.records()), scan.skipped, scan.footer
(2, [], True)
"""
from __future__ import annotations

import io
import struct
from collections.abc import Iterator
from dataclasses import dataclass

import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import (Attachment, AttachmentIndex, Channel, Chunk, ChunkIndex, DataEnd, Footer, Header,
                          McapRecord, Message, MessageIndex, Metadata, MetadataIndex, Schema, Statistics,
                          SummaryOffset)
from mcap.stream_reader import breakup_chunk

__all__ = ["MAGIC", "SkippedRange", "RecordScan"]

MAGIC = b"\x89MCAP0\r\n"
_HEAD = 9                                 # opcode (1) + length (8)
_FOOTER_LEN = 20
_READERS = {Opcode.ATTACHMENT: Attachment.read, Opcode.ATTACHMENT_INDEX: AttachmentIndex.read,
            Opcode.CHANNEL: Channel.read, Opcode.CHUNK: Chunk.read, Opcode.CHUNK_INDEX: ChunkIndex.read,
            Opcode.DATA_END: DataEnd.read, Opcode.FOOTER: Footer.read, Opcode.HEADER: Header.read,
            Opcode.MESSAGE_INDEX: MessageIndex.read, Opcode.METADATA: Metadata.read,
            Opcode.METADATA_INDEX: MetadataIndex.read, Opcode.SCHEMA: Schema.read, Opcode.STATISTICS: Statistics.read,
            Opcode.SUMMARY_OFFSET: SummaryOffset.read}
#: What a damaged record or chunk raises inside mcap / zstandard / struct / the codecs.
PARSE_ERRORS = (McapError, zstandard.ZstdError, EOFError, struct.error, ValueError, IndexError, KeyError,
                MemoryError, OverflowError)


@dataclass(frozen=True)
class SkippedRange:
    """Bytes of the file that could not be read, and what is known about them.

    Attributes
    ----------
    offset, bytes : int
        Where the skipped bytes start and how many.
    reason : str
        A sentence: what was wrong.
    start_ns, end_ns : int or None
        Log-time range of the messages in them (chunk header or summary index), when known.
    """

    offset: int
    bytes: int
    reason: str
    start_ns: int | None = None
    end_ns: int | None = None

    def to_dict(self) -> dict:
        return {"offset": self.offset, "bytes": self.bytes, "reason": self.reason,
                "start_ns": self.start_ns, "end_ns": self.end_ns}


def _u64(buf, at: int) -> int:
    return int.from_bytes(buf[at : at + 8], "little")


def _u32(buf, at: int) -> int:
    return int.from_bytes(buf[at : at + 4], "little")


class RecordScan:
    """One damage-tolerant pass over the bytes of an MCAP file.

    Iterate :meth:`records` (Channel, Schema, Message, … in file order; chunks
    are opened), then read :attr:`skipped`, :attr:`footer`, :attr:`stopped`
    (why reading ended before a valid footer, or None), :attr:`offset` (end of
    the last intact record), :attr:`trailing_bytes` (bytes after the closing
    magic) and :attr:`summary_message_count` (what the writer recorded, or None).
    """

    def __init__(self, buf) -> None:
        self.buf = buf
        self.n = len(buf)
        self.skipped: list[SkippedRange] = []
        self.footer = False
        self.stopped: str | None = None
        self.offset = 0
        self.trailing_bytes = 0
        self._summary: dict | None = None

    # ------------------------------------------------------------ summary (through the footer)
    @property
    def summary(self) -> dict:
        """``channels`` {id: Channel}, ``chunks`` [ChunkIndex], ``message_count`` (int or None) of the summary."""
        if self._summary is None:
            self._summary = self._read_summary()
        return self._summary

    @property
    def summary_message_count(self) -> int | None:
        return self.summary["message_count"]

    def _read_summary(self) -> dict:
        out: dict = {"channels": {}, "chunks": [], "message_count": None}
        buf, n = self.buf, self.n
        at = n - len(MAGIC) - _HEAD - _FOOTER_LEN
        if at < len(MAGIC) or bytes(buf[n - len(MAGIC) :]) != MAGIC or buf[at] != Opcode.FOOTER:
            return out
        try:
            footer = Footer.read(ReadDataStream(io.BytesIO(bytes(buf[at + _HEAD : at + _HEAD + _FOOTER_LEN]))))
        except PARSE_ERRORS:
            return out
        pos = footer.summary_start
        while pos and len(MAGIC) <= pos < at:
            rec, end = self._parse(pos)
            if rec is None:
                break
            if isinstance(rec, Channel):
                out["channels"][rec.id] = rec
            elif isinstance(rec, ChunkIndex):
                out["chunks"].append(rec)
            elif isinstance(rec, Statistics):
                out["message_count"] = rec.message_count
            pos = end
        return out

    # ------------------------------------------------------------ one record
    def _parse(self, pos: int) -> tuple[McapRecord | None, int]:
        """The record at ``pos`` and where the next starts; (None, reason-less end) if it is not one."""
        buf = self.buf
        if pos + _HEAD > self.n:
            return None, pos
        op, length = buf[pos], _u64(buf, pos + 1)
        end = pos + _HEAD + length
        if end > self.n or (op not in _READERS and op != Opcode.MESSAGE):
            return None, pos
        stream = ReadDataStream(io.BytesIO(bytes(buf[pos + _HEAD : end])))
        try:
            rec = Message.read(stream, length) if op == Opcode.MESSAGE else _READERS[op](stream)
        except PARSE_ERRORS:
            return None, pos
        if isinstance(rec, Chunk) and not self._chunk_consistent(pos, length):
            return None, pos
        return rec, end

    def _chunk_consistent(self, pos: int, length: int) -> bool:
        """A chunk header whose own data length adds up to the record length (resync candidate check)."""
        buf, body = self.buf, pos + _HEAD
        if length < 36:
            return False
        comp_len = _u32(buf, body + 28)
        if comp_len > 8 or 36 + comp_len + 8 > length:
            return False
        if bytes(buf[body + 32 : body + 32 + comp_len]) not in (b"", b"zstd", b"lz4"):
            return False
        return _u64(buf, body + 32 + comp_len) == length - (32 + comp_len + 8)

    def _resync(self, pos: int) -> int:
        """The next offset after ``pos`` where a well-formed chunk, message index or data end starts."""
        buf, n = self.buf, self.n
        find = buf.find if hasattr(buf, "find") else bytes(buf).find
        best = n
        for op in (Opcode.CHUNK, Opcode.MESSAGE_INDEX, Opcode.DATA_END):
            i = pos + 1
            while True:
                i = find(bytes([op]), i, best)
                if i < 0:
                    break
                if self._candidate(i, op):
                    best = i
                    break
                i += 1
        return best

    def _candidate(self, i: int, op: int) -> bool:
        buf = self.buf
        if i + _HEAD > self.n:
            return False
        length = _u64(buf, i + 1)
        if i + _HEAD + length > self.n:
            return False
        if op == Opcode.CHUNK:
            return self._chunk_consistent(i, length)
        if op == Opcode.DATA_END:
            return length == 4 and (i + _HEAD + 4 == self.n or buf[i + _HEAD + 4] in _READERS)
        records_len = _u32(buf, i + _HEAD + 2) if i + _HEAD + 6 <= self.n else -1
        return length >= 6 and records_len == length - 6 and records_len % 16 == 0

    def _times_in(self, lo: int, hi: int) -> tuple[int | None, int | None]:
        idx = [c for c in self.summary["chunks"] if lo <= c.chunk_start_offset < hi]
        if not idx:
            return None, None
        return min(c.message_start_time for c in idx), max(c.message_end_time for c in idx)

    def _skip(self, lo: int, hi: int, reason: str, chunk: Chunk | None = None) -> None:
        start, end = (chunk.message_start_time, chunk.message_end_time) if chunk is not None else self._times_in(lo, hi)
        self.skipped.append(SkippedRange(lo, hi - lo, reason, start, end))

    # ------------------------------------------------------------ the walk
    def records(self) -> Iterator[McapRecord]:
        """Every readable record in file order (the records inside readable chunks, not the chunks)."""
        buf, n = self.buf, self.n
        if n < len(MAGIC) or bytes(buf[: len(MAGIC)]) != MAGIC:
            head = bytes(buf[: len(MAGIC)])
            self.stopped = ("file ends between records without a footer (empty file)" if not head else
                            f"InvalidMagic: the file does not start with the MCAP magic (starts with {head!r})")
            self.offset = len(head) if head == MAGIC[: len(head)] else 0
            return
        pos = self.offset = len(MAGIC)
        while True:
            if pos >= n:
                self.stopped = "file ends between records without a footer (writer killed, or still writing?)"
                return
            rec, end = self._parse(pos)
            if rec is None:
                nxt = self._resync(pos)
                if nxt >= n:                     # nothing readable follows: a cut, or damage up to the end
                    self.stopped = self._why_unreadable(pos)
                    return
                self._skip(pos, nxt, f"damaged record at byte {pos} (opcode 0x{buf[pos]:02x}): resynchronised at "
                                     f"byte {nxt}")
                pos = nxt
                continue
            if isinstance(rec, Chunk):
                try:
                    inner = breakup_chunk(rec, validate_crc=True)
                except PARSE_ERRORS as exc:
                    self._skip(pos, end, f"chunk at byte {pos} unreadable ({_sentence(exc)})", rec)
                    inner = []
                yield from inner
            elif isinstance(rec, Footer):
                self.footer = True
                self.offset = end
                self._after_footer(end)
                return
            else:
                yield rec
            pos = self.offset = end

    def _why_unreadable(self, pos: int) -> str:
        if pos + _HEAD > self.n or pos + _HEAD + _u64(self.buf, pos + 1) > self.n:
            return "file ends inside a record without a footer (writer killed, or still writing?)"
        return f"damaged record at byte {pos} (opcode 0x{self.buf[pos]:02x}) and nothing readable after it"

    def _after_footer(self, end: int) -> None:
        tail = bytes(self.buf[end : end + len(MAGIC)])
        if tail != MAGIC:
            self.stopped = f"the closing magic after the footer is damaged or missing (got {tail!r})"
            return
        self.offset = end + len(MAGIC)
        self.trailing_bytes = self.n - self.offset


def _sentence(exc: BaseException) -> str:
    """A damaged-data exception as words (``unpack requires a buffer …`` is not a sentence)."""
    text = str(exc)
    if isinstance(exc, struct.error) or "unpack requires a buffer" in text:
        return "the record is shorter than its own header says (cut or overwritten bytes)"
    if isinstance(exc, zstandard.ZstdError):
        return f"zstd decompression failed: {text}"
    if type(exc).__name__ == "CRCValidationError":
        return f"CRC mismatch: {text}"
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__
