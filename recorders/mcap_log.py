"""MCAP writer for sample logs (docs/formats.md#mcap-logs): one channel per topic, ``cpa.Samples`` jsonschema, json encoding.

Binary payloads (docs/formats.md#binary-payload) go on a channel of their own,
message encoding ``cpa-samples`` without a schema: each message's channel says how it is encoded.

Files are zstd-chunked with **chunk indexes only** (message indexes are stored
uncompressed and made a test log 5x larger). Times are integer
nanoseconds at this edge: ``log_time`` = receive time, ``publish_time`` = ``t``
of the first sample (clamped at 0, MCAP times are unsigned).

Examples
--------
>>> import io
>>> buf = io.BytesIO()
>>> with McapLogWriter(buf) as w:
...     w.write("plant/a/L1/y", b'{"t":[1.0],"v":[2.0]}', log_time_ns=5, publish_time_ns=10**9)
>>> w.messages, buf.getvalue()[:8] == b"\\x89MCAP0\\r\\n"
(1, True)
"""
from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import IO, Literal

import numpy as np
from mcap.writer import CompressionType, IndexType, Writer

from cpa_stream import __version__
from cpa_stream.errors import InvalidParameterError
from cpa_stream.payload import MCAP_ENCODINGS, SCHEMA, SCHEMA_NAME, Encoding, encode_samples, payload_encoding

__all__ = ["McapLogWriter", "write_signals", "seconds_to_ns", "DEFAULT_CHUNK_SIZE", "MESSAGE_ENCODING",
           "LOG_TIME_METADATA", "LogTime"]

DEFAULT_CHUNK_SIZE = 1 << 20
MESSAGE_ENCODING = MCAP_ENCODINGS["json"]
_COMPRESSION = {"zstd": CompressionType.ZSTD, "none": CompressionType.NONE}
_MESSAGE_OVERHEAD = 31  # opcode + length + channel id + sequence + two timestamps
#: name of the metadata record that says what ``log_time`` is: ``{"log_time": "receive" | "plant"}``
LOG_TIME_METADATA = "cpa-stream"
#: ``receive``: the wall-clock receive time (the historian); ``plant``: plant time, as if received instantly (a synthetic log)
LogTime = Literal["receive", "plant"]


def seconds_to_ns(t_s: float) -> int:
    """Plant time (s) → MCAP integer nanoseconds, clamped at 0 (MCAP times are unsigned)."""
    return max(0, int(round(float(t_s) * 1e9)))


class McapLogWriter:
    """Append sample messages to an MCAP file; use as a context manager.

    Parameters
    ----------
    path_or_file : path or binary file object
        A path is created (truncated) and closed on :meth:`close`; a file object
        is left open for the caller.
    chunk_size : int
        Uncompressed bytes per chunk before it is compressed and written.
    compression : {"zstd", "none"}
    log_time : {"receive", "plant"}
        What the messages' ``log_time`` will be, written as the ``cpa-stream`` metadata
        record so that a replay puts only real receive times on the wall-clock timeline.

    Attributes
    ----------
    messages, payload_bytes : int
        Messages and payload bytes written so far.
    """

    def __init__(
        self,
        path_or_file: str | Path | IO[bytes],
        *,
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        compression: Literal["zstd", "none"] = "zstd",
        log_time: LogTime = "receive",
    ) -> None:
        if log_time not in ("receive", "plant"):
            raise InvalidParameterError(f"log_time: expected 'receive' or 'plant', got {log_time!r}")
        if compression not in _COMPRESSION:
            raise InvalidParameterError(f"compression: expected one of {sorted(_COMPRESSION)}, got {compression!r}")
        if chunk_size < 1:
            raise InvalidParameterError(f"chunk_size: expected a positive number of bytes, got {chunk_size}")
        self._owns = isinstance(path_or_file, (str, Path))
        self._f: IO[bytes] = open(path_or_file, "wb") if self._owns else path_or_file  # noqa: SIM115
        self._start = self._f.tell()
        self._w = Writer(self._f, chunk_size=chunk_size, compression=_COMPRESSION[compression],
                         index_types=IndexType.CHUNK)
        self._w.start(profile="", library=f"cpa-stream {__version__}")
        self._w.add_metadata(LOG_TIME_METADATA, {"log_time": log_time})
        self._schema_id = self._w.register_schema(SCHEMA_NAME, "jsonschema", json.dumps(SCHEMA).encode())
        self._channels: dict[tuple[str, str], int] = {}
        self._sequence: dict[str, int] = {}
        self._pending = 0
        self._closed = False
        self.messages = 0
        self.payload_bytes = 0

    def _channel(self, topic: str, encoding: str) -> int:
        cid = self._channels.get((topic, encoding))
        if cid is None:
            binary = encoding == "binary"          # self-describing: no schema (id 0)
            cid = self._w.register_channel(topic, MCAP_ENCODINGS[encoding], 0 if binary else self._schema_id)
            self._channels[(topic, encoding)] = cid
            self._sequence.setdefault(topic, 0)
        return cid

    def write(self, topic: str, payload: bytes, log_time_ns: int, publish_time_ns: int | None = None) -> None:
        """Append one message; ``publish_time_ns`` defaults to ``log_time_ns``.

        The payload bytes are stored exactly as given (the recorder keeps what it received), on
        the topic's channel of the payload's encoding (told by its first bytes).
        """
        if self._closed:
            raise InvalidParameterError(f"write: the writer is closed, cannot write topic {topic!r}")
        cid = self._channel(topic, payload_encoding(None, payload))
        seq = self._sequence[topic] = self._sequence[topic] + 1
        before = self._f.tell()
        data = bytes(payload)
        self._w.add_message(cid, log_time=int(log_time_ns), data=data,
                            publish_time=int(log_time_ns if publish_time_ns is None else publish_time_ns),
                            sequence=seq & 0xFFFFFFFF)
        self.messages += 1
        self.payload_bytes += len(data)
        # A chunk was written out (it includes this message) or the message waits in memory.
        self._pending = 0 if self._f.tell() != before else self._pending + len(data) + _MESSAGE_OVERHEAD

    @property
    def size_bytes(self) -> int:
        """File bytes so far plus the uncompressed open chunk: an upper estimate of the final size."""
        return self._f.tell() - self._start + self._pending

    def flush(self) -> None:
        """Write the open chunk now, so a hard kill loses nothing written before this call.

        Relies on the mcap 1.6 writer's chunk finaliser (the same call it makes
        when a chunk fills); with another mcap version it only flushes the OS buffer.
        """
        finalize = getattr(self._w, "_Writer__finalize_chunk", None)
        if self._pending and finalize is not None:
            finalize()
            self._pending = 0
        self._f.flush()

    def close(self) -> None:
        """Write the summary and footer (a valid, indexed file); idempotent."""
        if self._closed:
            return
        self._closed = True
        self._w.finish()
        self._f.flush()
        if self._owns:
            self._f.close()

    def __enter__(self) -> McapLogWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def signal_batches(topic: str, sig: tuple, batch_size: int, encoding: Encoding = "json"):
    """Encoded sample batches of one signal: ``(t_first, t_last, topic, payload, n_samples)``.

    Shared by the log writer (ordered by first ``t``) and the live publisher
    (sent when the last ``t`` has happened).
    """
    t = np.asarray(sig[0], dtype=np.float64)
    v = np.asarray(sig[1], dtype=np.float64)
    q = None if len(sig) < 3 or sig[2] is None else np.asarray(sig[2])
    if t.ndim != 1 or t.shape != v.shape:
        raise InvalidParameterError(f"signals[{topic!r}]: expected equally long 1-D t and v, got {t.shape} and {v.shape}")
    for i in range(0, t.size, batch_size):
        sl = slice(i, i + batch_size)
        yield float(t[i]), float(t[sl][-1]), topic, encode_samples(t[sl], v[sl], None if q is None else q[sl],
                                                             encoding=encoding), t[sl].size


def write_signals(
    path_or_file: str | Path | IO[bytes],
    signals: Mapping[str, tuple],
    *,
    batch_size: int = 100,
    chunk_size: int = DEFAULT_CHUNK_SIZE,
    encoding: Encoding = "json",
) -> int:
    """Write whole signals as a log, ``{topic: (t, v)}`` or ``{topic: (t, v, q)}``.

    Batches of all topics are interleaved by their first ``t``; ``log_time`` and
    ``publish_time`` are both that ``t`` (a synthetic log, as if received instantly).
    ``encoding``: the payload encoding (docs/formats.md#binary-payload for ``"binary"``).
    Returns the number of messages written.

    Examples
    --------
    >>> import io
    >>> write_signals(io.BytesIO(), {"plant/a/L1/y": ([0.0, 1.0, 2.0], [1.0, 2.0, 3.0])}, batch_size=2)
    2
    """
    if batch_size < 1:
        raise InvalidParameterError(f"batch_size: expected a positive number of samples, got {batch_size}")
    batches = [b for topic, sig in signals.items() for b in signal_batches(topic, sig, batch_size, encoding)]
    batches.sort(key=lambda b: b[0])  # stable: ties keep the mapping's topic order
    with McapLogWriter(path_or_file, chunk_size=chunk_size, log_time="plant") as w:
        for t0, _, topic, payload, _ in batches:
            ns = seconds_to_ns(t0)
            w.write(topic, payload, log_time_ns=ns, publish_time_ns=ns)
    return len(batches)
