"""Fuzzing the sample payload decoder (docs/formats.md#sample-payload): any bytes in, a valid ``Samples`` or a ``PayloadError`` out.

Nothing the bus can deliver may raise anything else (a Zenoh callback that raises
kills the subscriber's handler thread) or allocate without bound.
"""
from __future__ import annotations

import json
import math
import os
import re

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

#: CPA_FUZZ_SCALE=20 multiplies every example count (the deep run docs/reliability.md reports)
SCALE = int(os.environ.get("CPA_FUZZ_SCALE", "1"))

from cpa_stream.errors import PayloadError
from cpa_stream.payload import MAX_PAYLOAD_BYTES, decode_samples, encode_samples

FUZZ = settings(max_examples=150 * SCALE, deadline=None, suppress_health_check=[HealthCheck.too_slow])

json_scalars = st.none() | st.booleans() | st.integers() | st.floats(allow_nan=True) | st.text(max_size=8)
json_values = st.recursive(json_scalars, lambda inner: st.lists(inner, max_size=4)
                           | st.dictionaries(st.text(max_size=3), inner, max_size=4), max_leaves=20)
numberish = st.none() | st.booleans() | st.integers(-(2**70), 2**70) | st.floats() | st.text(max_size=3)


def check_valid(s) -> None:
    """What every accepted payload guarantees downstream."""
    n = len(s)
    assert n >= 1 and s.t.shape == s.v.shape == (n,) and s.t.dtype == s.v.dtype == np.float64
    assert np.isfinite(s.t).all()
    good = s.good
    assert np.isfinite(s.v[good]).all()  # a non-finite value is always marked bad
    assert not s.t.flags.writeable and not s.v.flags.writeable
    if s.q is not None:
        assert s.q.shape == (n,) and s.q.dtype == np.int64


def decode_or_error(raw) -> None:
    try:
        s = decode_samples(raw)
    except PayloadError as exc:
        assert str(exc)  # a reason, never an empty message
        return
    check_valid(s)


@FUZZ
@given(st.binary(max_size=200))
def test_arbitrary_bytes_decode_or_raise_payload_error(raw):
    decode_or_error(raw)


@FUZZ
@given(json_values)
@pytest.mark.slow
def test_arbitrary_json_documents_decode_or_raise_payload_error(doc):
    decode_or_error(json.dumps(doc).encode())


@FUZZ
@given(st.fixed_dictionaries({"t": numberish | st.lists(numberish, max_size=5),
                              "v": numberish | st.lists(numberish, max_size=5)},
                             optional={"q": numberish | st.lists(numberish, max_size=5)}))
def test_near_miss_payloads_with_wrong_types_decode_or_raise(doc):
    decode_or_error(json.dumps(doc, allow_nan=True).encode())


@FUZZ
@given(st.binary(min_size=1, max_size=40), st.integers(0, 40))
def test_invalid_utf8_anywhere_is_a_payload_error_naming_the_offset(junk, at):
    good = encode_samples([1.0, 2.0], [3.0, 4.0])
    raw = good[:at] + b"\xff" + junk + good[at:]
    with pytest.raises(PayloadError, match=r"payload: expected UTF-8 JSON, invalid byte at offset \d+|invalid JSON"):
        decode_samples(raw)


@FUZZ
@given(st.text(min_size=1, max_size=6).filter(lambda k: k not in ("t", "v", "q")))
def test_any_unknown_key_is_rejected_by_name(key):
    doc = {"t": [1.0], "v": [2.0], key: 0}
    with pytest.raises(PayloadError, match=r"unknown \[" + re.escape(repr(key)) + r"\]"):
        decode_samples(json.dumps(doc))


@settings(max_examples=60 * SCALE, deadline=None)
@given(st.lists(st.tuples(st.floats(allow_nan=False, allow_infinity=False), st.floats()), min_size=1, max_size=20))
def test_nonfinite_values_need_a_bad_quality_mark(rows):
    t = [r[0] for r in rows]
    v = [r[1] for r in rows]
    raw = json.dumps({"t": t, "v": v}, allow_nan=True)
    if all(math.isfinite(x) for x in v):
        assert decode_samples(raw).v.tolist() == v
    else:
        with pytest.raises(PayloadError, match=r"'v': non-finite value .* is not marked bad by 'q'"):
            decode_samples(raw)
        q = [0 if math.isfinite(x) else 1 for x in v]
        s = decode_samples(json.dumps({"t": t, "v": v, "q": q}, allow_nan=True))
        assert s.good.tolist() == [x == 0 for x in q]


# ---------------------------------------------------------------- regressions found by fuzzing

@pytest.mark.parametrize("raw", [b"[" * 100_000, b'{"t": ' + b"[" * 50_000, b'{"t": 1, "v": ' + b'{"a":' * 30_000])
def test_deeply_nested_json_is_a_payload_error_not_a_recursion_error(raw):
    with pytest.raises(PayloadError, match=r"payload: invalid JSON \(nested too deeply\)"):
        decode_samples(raw)


def test_integer_literal_with_thousands_of_digits_is_a_payload_error():
    with pytest.raises(PayloadError, match=r"payload: invalid JSON \(number too long: .*4300"):
        decode_samples('{"t": 1, "v": 1' + "0" * 5000 + "}")


def test_duplicate_keys_are_rejected_not_silently_overwritten():
    with pytest.raises(PayloadError, match=r"payload: duplicate key 't' \(a second value would silently replace"):
        decode_samples('{"t": 1, "v": 1, "t": 2}')


def test_payload_byte_limit_is_checked_before_parsing():
    raw = b'{"t": [1.0], "v": [2.0]' + b" " * MAX_PAYLOAD_BYTES + b"}"
    with pytest.raises(PayloadError, match=rf"payload: {len(raw)} bytes exceed max_bytes={MAX_PAYLOAD_BYTES}"):
        decode_samples(raw)
    with pytest.raises(PayloadError, match=r"payload: 40 bytes exceed max_bytes=39"):
        decode_samples(b'{"t": [1.0], "v": [2.0]}' + b" " * 16, max_bytes=39)
    assert len(decode_samples(b'{"t": [1.0], "v": [2.0]}', max_bytes=24)) == 1


def test_batch_limit_counts_samples():
    raw = encode_samples(np.arange(11.0), np.zeros(11))
    with pytest.raises(PayloadError, match=r"payload: batch of 11 samples exceeds max_samples=10"):
        decode_samples(raw, max_samples=10)
    assert len(decode_samples(raw, max_samples=11)) == 11
