"""The binary sample payload (docs/formats.md#binary-payload): round trips, every malformed shape, every reader."""
from __future__ import annotations

import io
import struct

import numpy as np
import pytest

from cpa_stream.config import load_config
from cpa_stream.errors import PayloadError
from cpa_stream.payload import (
    BINARY_MAGIC,
    MCAP_ENCODINGS,
    ZENOH_ENCODINGS,
    decode_samples,
    encode_samples,
    payload_encoding,
)
from cpa_stream.stream import Pipeline
from recorders.mcap_log import McapLogWriter, write_signals
from replay.mcap_log import McapLogReader, load_signals


def _header(n: int, flags: int = 0, version: int = 1, magic: bytes = BINARY_MAGIC) -> bytes:
    return magic + bytes([version, flags, 0, 0]) + struct.pack("<I", n) + bytes(4)


@pytest.mark.parametrize("with_q", [False, True], ids=["t,v", "t,v,q"])
def test_round_trip_is_exact_and_equals_json(with_q):
    rng = np.random.default_rng(1)
    t = np.cumsum(rng.random(257)) + 1.7e9
    v = rng.standard_normal(257) * 1e-300
    q = None
    if with_q:
        q = rng.integers(0, 3, 257)
        v[q != 0] = np.nan                                 # a bad sample may carry NaN
    raw = encode_samples(t, v, q, encoding="binary")
    assert raw[:4] == BINARY_MAGIC and len(raw) == 16 + 257 * (24 if with_q else 16)
    got, ref = decode_samples(raw), decode_samples(encode_samples(t, v, q))
    for a, b in ((got.t, ref.t), (got.v, ref.v)):
        assert a.tobytes() == b.tobytes() and not a.flags.writeable and a.dtype == np.float64
    assert (got.q is None) == (not with_q)
    if with_q:
        assert got.q.dtype == np.int64 and got.q.tolist() == ref.q.tolist() and not got.q.flags.writeable


def test_exact_layout():
    raw = encode_samples([1.0], [2.0], [7], encoding="binary")
    assert raw == _header(1, flags=1) + struct.pack("<ddq", 1.0, 2.0, 7)


def test_encoding_labels_dispatch():
    raw = encode_samples([0.0, 1.0], [3.0, 4.0], encoding="binary")
    for label in (None, "", "binary", MCAP_ENCODINGS["binary"], ZENOH_ENCODINGS["binary"]):
        assert decode_samples(raw, encoding=label).v.tolist() == [3.0, 4.0]
    js = encode_samples([0.0], [3.0])
    for label in (None, "json", MCAP_ENCODINGS["json"], ZENOH_ENCODINGS["json"]):
        assert payload_encoding(label, js) == "json"
    with pytest.raises(PayloadError, match=r"binary payload: expected a 16-byte header starting b'CPAS'"):
        decode_samples(js, encoding="cpa-samples")         # a JSON text on a binary channel
    with pytest.raises(PayloadError, match="payload: (expected UTF-8 JSON|invalid JSON)"):
        decode_samples(raw, encoding="json")               # binary bytes on a JSON channel
    with pytest.raises(PayloadError, match=r"encoding: expected one of .*got 'ros1'"):
        decode_samples(raw, encoding="ros1")


_GOOD = struct.pack("<dd", 0.0, 1.0)
MALFORMED = {
    "empty": (b"", r"16-byte header"),
    "short header": (BINARY_MAGIC + b"\x01\x00", r"16-byte header"),
    "version": (_header(1, version=2) + _GOOD, r"expected version 1, got 2"),
    "flags": (_header(1, flags=0x80) + _GOOD, r"unknown flags 0x80"),
    "reserved": (BINARY_MAGIC + b"\x01\x00\x00\x01" + struct.pack("<I", 1) + bytes(4) + _GOOD, r"reserved"),
    "no samples": (_header(0), r"at least one sample"),
    "truncated": (_header(2) + _GOOD, r"header says 2 samples, so 48 bytes, got 32"),
    "trailing bytes": (_header(1) + _GOOD + b"\x00", r"so 32 bytes, got 33"),
    "q flag, no q": (_header(1, flags=1) + _GOOD, r"with q, so 40 bytes, got 32"),
    "t not finite": (_header(1) + struct.pack("<dd", np.inf, 1.0), r"'t': expected finite times"),
    "v NaN, q good": (_header(1) + struct.pack("<dd", 0.0, np.nan), r"'v': non-finite value nan at index 0"),
    "v NaN, q 0": (_header(1, flags=1) + struct.pack("<ddq", 0.0, np.nan, 0), r"not marked bad"),
}


@pytest.mark.parametrize("raw,match", MALFORMED.values(), ids=MALFORMED.keys())
def test_malformed_binary_payloads_raise_one_line(raw, match):
    with pytest.raises(PayloadError, match=match) as err:
        decode_samples(raw, encoding="binary")
    assert "\n" not in str(err.value)


def test_limits_are_checked_before_reading_arrays():
    with pytest.raises(PayloadError, match="exceeds max_samples=10"):
        decode_samples(_header(11) + bytes(16 * 11), max_samples=10)
    with pytest.raises(PayloadError, match="exceed max_bytes=20"):
        decode_samples(_header(1) + _GOOD, max_bytes=20)


def test_encoder_refuses_what_the_decoder_refuses():
    with pytest.raises(PayloadError, match="not marked bad"):
        encode_samples([0.0], [np.nan], encoding="binary")
    with pytest.raises(PayloadError, match="encoding: expected one of"):
        encode_samples([0.0], [1.0], encoding="cbor")


def _cfg():
    return load_config('[defaults]\nwindow = 60\nhop = 30\nmax_order = 10\nstationarity = "off"\nreorder_samples = 0\n'
                       '[[loop]]\nname = "L1"\nts_s = 1.0\ndelay_samples = 2\ny = "plant/a/L1/y"\n')


def _feed(encoding, extra=()):
    seen, events = [], []
    y = np.random.default_rng(3).standard_normal(200)
    with Pipeline(_cfg(), assess=lambda y, **kw: float(np.var(y)), on_result=seen.append, on_event=events.append,
                  mode="inline") as p:
        for lo in range(0, 200, 7):
            p.feed("plant/a/L1/y", encode_samples(np.arange(lo, min(lo + 7, 200), dtype=float), y[lo:lo + 7],
                                                  encoding=encoding))
            for raw in extra if lo == 0 else ():
                p.feed("plant/a/L1/y", raw)
        stats = p.stats()
    return [(r.window, r.start_index, r.assessment) for r in seen], stats, events


def test_pipeline_binary_equals_json_and_counts_malformed_binary():
    assert _feed("binary")[0] == _feed("json")[0]
    got, stats, events = _feed("binary", extra=[MALFORMED["truncated"][0]])
    assert got == _feed("json")[0]                         # the bad message changed nothing else
    bad = [e for e in events if e.kind == "bad_message"]
    assert stats["bad_messages"] == 1 and len(bad) == 1
    assert bad[0].message == "plant/a/L1/y: binary payload: header says 2 samples, so 48 bytes, got 32"


def test_mcap_binary_channels_round_trip_and_bad_ones_are_counted():
    t, v = np.arange(30.0), np.random.default_rng(4).standard_normal(30)
    buf = io.BytesIO()
    write_signals(buf, {"plant/a/L1/y": (t, v)}, batch_size=7, encoding="binary")
    buf.seek(0)
    signals, report = load_signals(buf)
    got = signals["plant/a/L1/y"]
    assert report.malformed == 0
    assert got.t.tolist() == t.tolist() and got.v.tobytes() == v.tobytes()
    buf = io.BytesIO()
    with McapLogWriter(buf) as w:                          # one topic, both encodings: a channel each
        w.write("plant/a/L1/y", encode_samples([0.0], [1.0]), 1)
        w.write("plant/a/L1/y", encode_samples([1.0], [2.0], encoding="binary"), 2)
        w.write("plant/a/L1/y", MALFORMED["version"][0], 3)
    buf.seek(0)
    reader = McapLogReader(buf)
    samples = [s.v.tolist() for _, _, s in reader.samples()]
    assert samples == [[1.0], [2.0]]
    assert reader.report.malformed == 1 and "expected version 1, got 2" in reader.report.reasons[0]
    buf.seek(0)
    assert [m.encoding for m in McapLogReader(buf).raw()] == ["json", "cpa-samples", "cpa-samples"]
