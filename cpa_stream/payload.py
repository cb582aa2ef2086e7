"""The sample payload (docs/formats.md#sample-payload): encode, decode and validate; bus / log topic names.

Pure Python and numpy (no I/O library), so the recorder, the replayer, the
pipeline and the tests share one definition of a valid message.

Wire format (UTF-8 JSON object)::

    {"t": [t_0, ..., t_k], "v": [v_0, ..., v_k]}      batch, k >= 0
    {"t": t, "v": v}                                   single sample
    optional "q": quality per sample (same shape as "v"), 0 = good, else bad

A second, binary encoding (``encoding="binary"``; MCAP message encoding
``cpa-samples``, Zenoh encoding ``application/octet-stream;cpa-samples``) carries
the same samples as little-endian arrays behind a 16-byte header (layout in
docs/formats.md#binary-payload); it decodes in a few numpy views instead of a
JSON parse. :func:`decode_samples` dispatches on the transport's encoding
label, or, without one, on the first bytes (the binary magic ``CPAS`` can
never start a JSON text).

Decisions this module fixes (documented in the same section):

* **Unknown keys are errors** (a typo such as ``"val"`` must not silently drop data),
  and so are **duplicate keys** (JSON would keep the last one silently).
* **Limits**: at most ``MAX_PAYLOAD_BYTES`` bytes (checked before parsing) and
  ``MAX_SAMPLES`` samples; nesting too deep for the parser is a ``PayloadError``
  like any other malformed payload, never a ``RecursionError``.
* **An empty batch is an error**: ``k >= 0`` in the batch form means at least one sample;
  an empty message carries nothing and points at a bug upstream.
* ``t`` and ``v`` are JSON numbers (``true``/``false`` and strings are rejected);
  ``q`` entries are JSON integers.
* ``t`` must be finite. ``v`` must be finite where ``q`` is 0 (or absent); a bad
  sample may carry ``null`` (decoded as NaN) or a non-finite value. The encoder
  writes non-finite values as ``null`` so its output is standard JSON; the decoder
  also accepts Python's ``NaN`` / ``Infinity`` tokens, under the same rule.
* ``t`` need not be increasing inside a batch: gaps and order are the
  pipeline's business (docs/formats.md#alignment-and-gaps), not the codec's.

Examples
--------
>>> raw = encode_samples([0.0, 0.5], [1.25, -3.0])
>>> raw
b'{"t":[0.0,0.5],"v":[1.25,-3.0]}'
>>> s = decode_samples(raw)
>>> s.t.tolist(), s.v.tolist(), s.q
([0.0, 0.5], [1.25, -3.0], None)
>>> b = encode_samples([0.0, 0.5], [1.25, -3.0], encoding="binary")
>>> len(b), b[:4], decode_samples(b).v.tolist()
(48, b'CPAS', [1.25, -3.0])
>>> parse_topic("plant/area1/FIC101/y")
Topic(prefix='plant', area='area1', loop='FIC101', signal='y')
"""
from __future__ import annotations

import itertools
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal, NamedTuple

import numpy as np

from cpa_stream.errors import PayloadError

__all__ = [
    "Samples",
    "decode_samples",
    "decode_burst",
    "SampleRows",
    "encode_samples",
    "SCHEMA",
    "SCHEMA_NAME",
    "SIGNALS",
    "DEFAULT_PREFIX",
    "Topic",
    "parse_topic",
    "make_topic",
    "MAX_SAMPLES",
    "MAX_PAYLOAD_BYTES",
    "Encoding",
    "ENCODINGS",
    "MCAP_ENCODINGS",
    "ZENOH_ENCODINGS",
    "BINARY_MAGIC",
    "payload_encoding",
]

#: The two payload encodings: UTF-8 JSON (the default) and the binary layout of docs/formats.md#binary-payload.
Encoding = Literal["json", "binary"]
ENCODINGS: tuple[str, ...] = ("json", "binary")
#: Labels of each encoding on the wire: MCAP channel ``message_encoding`` and the Zenoh sample encoding.
MCAP_ENCODINGS: dict[str, str] = {"json": "json", "binary": "cpa-samples"}
ZENOH_ENCODINGS: dict[str, str] = {"json": "application/json", "binary": "application/octet-stream;cpa-samples"}
_LABELS = {label: enc for table in (MCAP_ENCODINGS, ZENOH_ENCODINGS) for enc, label in table.items()}
BINARY_MAGIC = b"CPAS"
_BINARY_VERSION = 1
_HEADER = 16                    # magic(4) version(1) flags(1) reserved(2) n(4 LE) reserved(4)
_HAS_Q = 0x01

SCHEMA_NAME = "cpa.Samples"
SIGNALS: tuple[str, ...] = ("r", "y", "u", "ud", "rd", "yhat", "eps", "mode")
DEFAULT_PREFIX = "plant"
MAX_SAMPLES = 1_000_000
#: Largest accepted payload: checked before parsing, so a hostile sender cannot make
#: the decoder build a huge object graph (1e6 samples of ~25 bytes each fit).
MAX_PAYLOAD_BYTES = 64 << 20
_KEYS = frozenset({"t", "v", "q"})
_NUMBERS = frozenset({float, int})
_NUMBER = {"type": "number"}
_NUMBER_OR_NULL = {"type": ["number", "null"]}

#: The ``cpa.Samples`` JSON Schema (draft 2020-12) stored in every MCAP log.
SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": SCHEMA_NAME,
    "description": "Samples of one tag: plant time t (s), value v, optional quality q (0 = good).",
    "oneOf": [
        {
            "type": "object",
            "properties": {
                "t": {"type": "array", "items": _NUMBER, "minItems": 1},
                "v": {"type": "array", "items": _NUMBER_OR_NULL, "minItems": 1},
                "q": {"type": "array", "items": {"type": "integer"}, "minItems": 1},
            },
            "required": ["t", "v"],
            "additionalProperties": False,
        },
        {
            "type": "object",
            "properties": {"t": _NUMBER, "v": _NUMBER_OR_NULL, "q": {"type": "integer"}},
            "required": ["t", "v"],
            "additionalProperties": False,
        },
    ],
}


def _readonly(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


@dataclass(frozen=True, eq=False)
class Samples:
    """Samples of one tag: ``t`` plant time (s), ``v`` value, ``q`` quality or None.

    Arrays are 1-D, equally long and read-only; ``q`` (int64, 0 = good) is None
    when the message carried no quality.
    """

    t: np.ndarray
    v: np.ndarray
    q: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def good(self) -> np.ndarray:
        """Boolean mask of good samples (all True without ``q``)."""
        return np.ones(len(self), dtype=bool) if self.q is None else self.q == 0

    @classmethod
    def concatenate(cls, parts: Sequence[Samples]) -> Samples:
        """Join messages in order; ``q`` is kept (0 where a part had none) if any part had it."""
        if not parts:
            return cls(_readonly(np.empty(0)), _readonly(np.empty(0)), None)
        t = np.concatenate([p.t for p in parts])
        v = np.concatenate([p.v for p in parts])
        q = None
        if any(p.q is not None for p in parts):
            q = _readonly(np.concatenate([p.q if p.q is not None else np.zeros(len(p), np.int64) for p in parts]))
        return cls(_readonly(t), _readonly(v), q)


def _numbers(name: str, items: list, allow_null: bool) -> np.ndarray:
    kinds = set(map(type, items))
    allowed = {float, int, type(None)} if allow_null else {float, int}
    if not kinds <= allowed:
        bad = next(x for x in items if type(x) not in allowed)
        want = "numbers or null" if allow_null else "numbers"
        raise PayloadError(f"{name!r}: expected {want}, got {type(bad).__name__} {bad!r}")
    if type(None) in kinds:
        items = [math.nan if x is None else x for x in items]
    try:
        return np.array(items, dtype=np.float64)
    except OverflowError as exc:
        raise PayloadError(f"{name!r}: number out of float64 range: {exc}") from exc


def _quality(items: list) -> np.ndarray:
    if not set(map(type, items)) <= {int}:
        bad = next(x for x in items if type(x) is not int)
        raise PayloadError(f"'q': expected integers (0 = good), got {type(bad).__name__} {bad!r}")
    try:
        return np.array(items, dtype=np.int64)
    except OverflowError as exc:
        raise PayloadError(f"'q': integer out of int64 range: {exc}") from exc


def _no_duplicates(pairs: list[tuple[str, Any]]) -> dict:
    obj = dict(pairs)
    if len(obj) != len(pairs):
        seen: set[str] = set()
        dup = next(k for k, _ in pairs if k in seen or seen.add(k))
        raise PayloadError(f"payload: duplicate key {dup!r} (a second value would silently replace the first)")
    return obj


#: One decoder for every payload: ``json.loads`` with a hook builds a new one per call.
_JSON = json.JSONDecoder(object_pairs_hook=_no_duplicates)


def _parse(payload: bytes | bytearray | memoryview | str, max_bytes: int) -> dict:
    if isinstance(payload, (bytes, bytearray, memoryview)):
        if len(payload) > max_bytes:
            raise PayloadError(f"payload: {len(payload)} bytes exceed max_bytes={max_bytes}")
        try:
            payload = bytes(payload).decode("utf-8")
        except UnicodeDecodeError as exc:
            raise PayloadError(f"payload: expected UTF-8 JSON, invalid byte at offset {exc.start}") from exc
    elif not isinstance(payload, str):
        raise PayloadError(f"payload: expected bytes or str, got {type(payload).__name__}")
    elif len(payload) > max_bytes:
        raise PayloadError(f"payload: {len(payload)} characters exceed max_bytes={max_bytes}")
    try:
        obj = _JSON.decode(payload)
    except json.JSONDecodeError as exc:
        raise PayloadError(f"payload: invalid JSON ({exc.msg} at char {exc.pos})") from exc
    except RecursionError:  # json recurses per nesting level: "[[[[…" must not escape as a crash
        raise PayloadError("payload: invalid JSON (nested too deeply)") from None
    except ValueError as exc:  # int literal beyond sys.get_int_max_str_digits()
        raise PayloadError(f"payload: invalid JSON (number too long: {exc})") from None
    if not isinstance(obj, dict):
        raise PayloadError(f"payload: expected a JSON object with keys 't', 'v'[, 'q'], got {type(obj).__name__}")
    keys = obj.keys()
    if not keys <= _KEYS or "t" not in obj or "v" not in obj:
        missing, extra = sorted({"t", "v"} - keys), sorted(keys - _KEYS)
        raise PayloadError(f"payload: expected keys 't', 'v'[, 'q'], missing {missing}, unknown {extra}")
    return obj


def _as_lists(obj: dict, max_samples: int) -> tuple[list, list, list | None]:
    t, v, q = obj["t"], obj["v"], obj.get("q")
    if isinstance(t, list):
        if not isinstance(v, list) or (q is not None and not isinstance(q, list)):
            raise PayloadError("payload: batch 't' is a list, so 'v' (and 'q') must be lists too")
    elif isinstance(v, list) or isinstance(q, list):
        raise PayloadError("payload: single-sample 't' is a number, so 'v' (and 'q') must be numbers too")
    else:
        t, v, q = [t], [v], None if q is None else [q]
    n = len(t)
    if n == 0:
        raise PayloadError("payload: expected at least one sample, got an empty batch")
    if n > max_samples:
        raise PayloadError(f"payload: batch of {n} samples exceeds max_samples={max_samples}")
    if len(v) != n or (q is not None and len(q) != n):
        lens = f"t={n}, v={len(v)}" + ("" if q is None else f", q={len(q)}")
        raise PayloadError(f"payload: 't', 'v' and 'q' must be equally long, got {lens}")
    return t, v, q


def _validate(t: np.ndarray, v: np.ndarray, q: np.ndarray | None) -> None:
    if not np.isfinite(t).all():
        i = int(np.flatnonzero(~np.isfinite(t))[0])
        raise PayloadError(f"'t': expected finite times, got {t[i]} at index {i}")
    bad_v = ~np.isfinite(v)
    if q is not None:
        bad_v &= q == 0
    if bad_v.any():
        i = int(np.flatnonzero(bad_v)[0])
        raise PayloadError(f"'v': non-finite value {v[i]} at index {i} is not marked bad by 'q' (q must be non-zero)")


def payload_encoding(label: str | None, payload: bytes | bytearray | memoryview | str = b"") -> Encoding:
    """The encoding of a payload: from its transport label, else from its first bytes.

    ``label`` is an MCAP ``message_encoding`` or a Zenoh encoding string (:data:`MCAP_ENCODINGS`,
    :data:`ZENOH_ENCODINGS`), one of :data:`ENCODINGS`, or None / ``""`` (unlabelled: a payload
    starting with :data:`BINARY_MAGIC` is binary, anything else JSON).

    Raises
    ------
    PayloadError
        An unknown label.

    Examples
    --------
    >>> payload_encoding("cpa-samples"), payload_encoding(None, b'{"t":0,"v":1}'), payload_encoding("", b"CPAS...")
    ('binary', 'json', 'binary')
    """
    if label:
        enc = _LABELS.get(label, label if label in ENCODINGS else None)
        if enc is None:
            known = sorted(set(_LABELS) | set(ENCODINGS))
            raise PayloadError(f"encoding: expected one of {known}, got {label!r}")
        return enc
    if not isinstance(payload, bytes | bytearray | memoryview):
        return "json"                    # str (or a wrong type, which the JSON path names)
    return "binary" if bytes(payload[:4]) == BINARY_MAGIC else "json"


def _decode_binary(payload: bytes | bytearray | memoryview, max_samples: int, max_bytes: int) -> Samples:
    """The binary layout (docs/formats.md#binary-payload): read-only views of the payload, validated like JSON."""
    if isinstance(payload, str):
        raise PayloadError("payload: binary encoding expects bytes, got str")
    data = bytes(payload)
    if len(data) > max_bytes:
        raise PayloadError(f"payload: {len(data)} bytes exceed max_bytes={max_bytes}")
    if len(data) < _HEADER or data[:4] != BINARY_MAGIC:
        raise PayloadError(f"binary payload: expected a {_HEADER}-byte header starting {BINARY_MAGIC!r}, "
                           f"got {data[:min(len(data), 8)]!r} ({len(data)} bytes)")
    version, flags = data[4], data[5]
    if version != _BINARY_VERSION:
        raise PayloadError(f"binary payload: expected version {_BINARY_VERSION}, got {version}")
    if flags & ~_HAS_Q or data[6:8] != b"\0\0" or data[12:16] != b"\0\0\0\0":
        raise PayloadError(f"binary payload: unknown flags 0x{flags:02x} or non-zero reserved bytes in the header")
    n = int.from_bytes(data[8:12], "little")
    if n == 0:
        raise PayloadError("payload: expected at least one sample, got an empty batch")
    if n > max_samples:
        raise PayloadError(f"payload: batch of {n} samples exceeds max_samples={max_samples}")
    want = _HEADER + n * (24 if flags & _HAS_Q else 16)
    if len(data) != want:
        raise PayloadError(f"binary payload: header says {n} samples{' with q' if flags & _HAS_Q else ''}, "
                           f"so {want} bytes, got {len(data)}")
    t = np.frombuffer(data, "<f8", n, _HEADER)
    v = np.frombuffer(data, "<f8", n, _HEADER + 8 * n)
    q = np.frombuffer(data, "<i8", n, _HEADER + 16 * n) if flags & _HAS_Q else None
    _validate(t, v, q)
    # native-endian, read-only arrays like the JSON path (views on little-endian machines: no copy)
    t, v = (x if x.dtype.isnative else _readonly(x.astype(np.float64)) for x in (t, v))
    if q is not None and not q.dtype.isnative:
        q = _readonly(q.astype(np.int64))
    return Samples(t, v, q)


def decode_samples(payload: bytes | str, *, encoding: str | None = None, max_samples: int = MAX_SAMPLES,
                   max_bytes: int = MAX_PAYLOAD_BYTES) -> Samples:
    """Decode and validate one sample payload.

    Parameters
    ----------
    payload : bytes or str
        UTF-8 JSON, batch or single-sample form, or the binary layout.
    encoding : str or None
        The transport's label (MCAP ``message_encoding``, Zenoh encoding) or ``"json"`` /
        ``"binary"``; None: told apart by the first bytes (:func:`payload_encoding`).
    max_samples : int
        Largest accepted batch (guards memory against a hostile or broken sender).
    max_bytes : int
        Largest accepted payload, checked before the JSON is parsed.

    Returns
    -------
    Samples

    Raises
    ------
    PayloadError
        For anything that is not a valid payload; the message says what and where.

    Examples
    --------
    >>> decode_samples('{"t": 3.0, "v": 1, "q": 0}').v.tolist()
    [1.0]
    >>> decode_samples('{"t": [0, 1], "v": [null, 2.0], "q": [1, 0]}').v.tolist()
    [nan, 2.0]
    """
    if payload_encoding(encoding, payload) == "binary":
        return _decode_binary(payload, max_samples, max_bytes)
    t, v, q = _as_lists(_parse(payload, max_bytes), max_samples)
    ta, va = _numbers("t", t, allow_null=False), _numbers("v", v, allow_null=True)
    qa = None if q is None else _quality(q)
    _validate(ta, va, qa)
    return Samples(_readonly(ta), _readonly(va), None if qa is None else _readonly(qa))


@dataclass(frozen=True, eq=False)
class SampleRows:
    """Messages of one burst with the same sample count and no quality, as rows (see :func:`decode_burst`).

    Row ``i`` of ``t`` / ``v`` (shape ``(m, n)``, read-only) is what :func:`decode_samples`
    gives for payload ``index[i]``.
    """

    index: list[int]
    t: np.ndarray
    v: np.ndarray


_PLAIN_HEAD = BINARY_MAGIC + bytes([_BINARY_VERSION, 0, 0, 0])   # a binary header without q, up to n


def decode_burst(payloads: Sequence[bytes | str], *, max_samples: int = MAX_SAMPLES,
                 max_bytes: int = MAX_PAYLOAD_BYTES) -> tuple[list[SampleRows], dict[int, Samples | PayloadError]]:
    """Decode a burst of payloads at once: what :func:`decode_samples` gives one by one, fewer numpy calls.

    Binary payloads without ``q`` that share a sample count are joined and read as one
    ``(m, 2 + 2n)`` array (the 16-byte header is two float64 slots) and validated in one pass;
    JSON payloads are parsed one by one and their rows stacked. Returns ``(rows, other)``:
    ``rows`` the payloads without quality, grouped by sample count; ``other`` maps the index
    of every other payload to its :class:`Samples` (it carries ``q``, or a payload beside it
    was malformed: then its group is decoded one by one) or to the
    :class:`~cpa_stream.errors.PayloadError` that :func:`decode_samples` raises for it.

    Examples
    --------
    >>> rows, other = decode_burst([encode_samples([0.0, 1.0], [1.0, 2.0], encoding="binary"),
    ...                             b'{"t":[2.0,3.0],"v":[3.0,4.0]}', b'{"t":1}'])
    >>> [(r.index, r.t.tolist()) for r in rows], sorted(other)
    ([([0], [[0.0, 1.0]]), ([1], [[2.0, 3.0]])], [2])
    """
    binary: dict[int, list[int]] = {}
    parsed: dict[int, list[tuple[int, list, list]]] = {}   # JSON without q, by sample count: (index, t, v)
    other: dict[int, Samples | PayloadError] = {}

    def one(i: int) -> None:
        try:
            other[i] = decode_samples(payloads[i], max_samples=max_samples, max_bytes=max_bytes)
        except PayloadError as exc:
            other[i] = exc

    for i, p in enumerate(payloads):
        if type(p) is bytes and p[:8] == _PLAIN_HEAD and p[12:16] == b"\0\0\0\0" and len(p) <= max_bytes:
            n = int.from_bytes(p[8:12], "little")
            if 0 < n <= max_samples and len(p) == _HEADER + 16 * n:
                binary.setdefault(n, []).append(i)
                continue
        if payload_encoding(None, p) == "binary":
            one(i)
            continue
        try:
            t, v, q = _as_lists(_parse(p, max_bytes), max_samples)
        except PayloadError as exc:
            other[i] = exc
            continue
        if q is None:
            parsed.setdefault(len(t), []).append((i, t, v))
        else:
            one(i)
    rows: list[SampleRows] = []
    for n, index in binary.items():
        a = np.frombuffer(b"".join([payloads[i] for i in index]), "<f8").reshape(len(index), 2 + 2 * n)
        if not a.dtype.isnative:
            a = _readonly(a.astype(np.float64))
        t, v = a[:, 2:2 + n], a[:, 2 + n:]
        ok = np.isfinite(t).all(axis=1) & np.isfinite(v).all(axis=1)
        if not ok.all():                         # decode_samples names what is wrong with each of them
            for i in (index[j] for j in np.flatnonzero(~ok)):
                try:
                    other[i] = decode_samples(payloads[i], max_samples=max_samples, max_bytes=max_bytes)
                except PayloadError as exc:
                    other[i] = exc
            index, t, v = [x for x, good in zip(index, ok.tolist()) if good], t[ok], v[ok]
            t.flags.writeable = v.flags.writeable = False
        if index:
            rows.append(SampleRows(index, t, v))
    for n, got in parsed.items():
        # decode_samples' checks, on the whole group: numbers only (no null: without q a value must be finite)
        ts, vs = [t for _, t, _ in got], [v for _, _, v in got]
        ok = (set(map(type, itertools.chain.from_iterable(ts))) <= _NUMBERS
              and set(map(type, itertools.chain.from_iterable(vs))) <= _NUMBERS)
        if ok:
            try:
                t, v = np.array(ts, dtype=np.float64), np.array(vs, dtype=np.float64)
            except OverflowError:
                ok = False
        if not ok:                               # decode_samples names what is wrong, message by message
            for i, _, _ in got:
                one(i)
            continue
        good = np.isfinite(t).all(axis=1) & np.isfinite(v).all(axis=1)
        index = [i for i, _, _ in got]
        if not good.all():
            for j in np.flatnonzero(~good):
                one(index[j])
            index, t, v = [x for x, g in zip(index, good.tolist()) if g], t[good], v[good]
        if index:
            rows.append(SampleRows(index, _readonly(t), _readonly(v)))
    return rows, other


def encode_samples(t, v, q=None, *, encoding: Encoding = "json") -> bytes:
    """Encode samples as compact batch JSON (float64 round-trips exactly via ``repr``), or binary.

    Non-finite values are written as ``null`` (JSON) and must be marked bad by ``q``.
    ``encoding="binary"``: the layout of docs/formats.md#binary-payload (``q`` as int64).

    Examples
    --------
    >>> encode_samples([1.0], [float("nan")], q=[3])
    b'{"t":[1.0],"v":[null],"q":[3]}'
    """
    ta = np.atleast_1d(np.asarray(t, dtype=np.float64))
    va = np.atleast_1d(np.asarray(v, dtype=np.float64))
    qa = None if q is None else np.atleast_1d(np.asarray(q))
    if qa is not None and qa.dtype.kind not in "iu":
        raise PayloadError(f"'q': expected integers (0 = good), got dtype {qa.dtype}")
    if ta.ndim != 1 or ta.shape != va.shape or (qa is not None and qa.shape != ta.shape):
        shapes = f"t{ta.shape}, v{va.shape}" + ("" if qa is None else f", q{qa.shape}")
        raise PayloadError(f"encode_samples: expected equally long 1-D t, v[, q], got {shapes}")
    if ta.size == 0:
        raise PayloadError("encode_samples: expected at least one sample, got an empty batch")
    _validate(ta, va, qa)
    if encoding == "binary":
        if qa is not None and qa.size and (int(qa.min()) < -2**63 or int(qa.max()) >= 2**63):
            raise PayloadError("'q': integer out of int64 range")
        head = BINARY_MAGIC + bytes([_BINARY_VERSION, _HAS_Q if qa is not None else 0, 0, 0]) \
            + ta.size.to_bytes(4, "little") + bytes(4)
        parts = [head, ta.astype("<f8").tobytes(), va.astype("<f8").tobytes()]
        if qa is not None:
            parts.append(qa.astype("<i8").tobytes())
        return b"".join(parts)
    if encoding != "json":
        raise PayloadError(f"encoding: expected one of {list(ENCODINGS)}, got {encoding!r}")
    vl = va.tolist()
    if not np.isfinite(va).all():
        vl = [x if math.isfinite(x) else None for x in vl]
    obj: dict[str, list] = {"t": ta.tolist(), "v": vl}
    if qa is not None:
        obj["q"] = qa.astype(np.int64).tolist()
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode("utf-8")


class Topic(NamedTuple):
    """A parsed ``<prefix>/<area...>/<loop>/<signal>`` key; ``area`` may hold several levels or be ''."""

    prefix: str
    area: str
    loop: str
    signal: str

    def __str__(self) -> str:
        return "/".join(p for p in (self.prefix, self.area, self.loop, self.signal) if p)


def parse_topic(topic: str) -> Topic:
    """Split a sample key (docs/formats.md#signals-and-topics) into prefix, area path, loop and signal.

    Raises
    ------
    PayloadError
        Fewer than three levels, an empty level, a wildcard, or an unknown signal.

    Examples
    --------
    >>> parse_topic("plant/north/area1/TIC7/eps").area
    'north/area1'
    """
    parts = topic.split("/")
    if len(parts) < 3 or any(not p for p in parts):
        raise PayloadError(f"topic: expected '<prefix>/<area...>/<loop>/<signal>', got {topic!r}")
    if any(c in topic for c in "*$?#"):
        raise PayloadError(f"topic: expected a concrete key without wildcards, got {topic!r}")
    if parts[-1] not in SIGNALS:
        raise PayloadError(f"topic: expected signal in {'|'.join(SIGNALS)}, got {parts[-1]!r} in {topic!r}")
    return Topic(parts[0], "/".join(parts[1:-2]), parts[-2], parts[-1])


def make_topic(loop: str, signal: str, *, area: str = "", prefix: str = DEFAULT_PREFIX) -> str:
    """Build (and validate) a key: ``make_topic("FIC101", "y", area="area1")`` → ``'plant/area1/FIC101/y'``."""
    return str(parse_topic("/".join(p for p in (prefix, area, loop, signal) if p)))
