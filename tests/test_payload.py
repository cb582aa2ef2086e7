"""Sample payload codec (docs/formats.md#sample-payload): exact round trips, every rejection pinned, topic names."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cpa_stream.errors import PayloadError
from cpa_stream.payload import (
    SCHEMA,
    SCHEMA_NAME,
    SIGNALS,
    Samples,
    Topic,
    decode_samples,
    encode_samples,
    make_topic,
    parse_topic,
)

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(finite, finite), min_size=1, max_size=50))
def test_round_trip_is_bit_exact_for_float64(pairs):
    t, v = np.array(pairs).T
    s = decode_samples(encode_samples(t, v))
    assert s.t.tobytes() == t.tobytes() and s.v.tobytes() == v.tobytes()
    assert s.q is None and s.t.dtype == np.float64


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(finite, st.floats(width=64), st.integers(0, 3)), min_size=1, max_size=30))
def test_round_trip_with_quality_marks_nonfinite_bad(rows):
    t = np.array([r[0] for r in rows])
    v = np.array([r[1] for r in rows])
    q = np.array([r[2] if math.isfinite(r[1]) else 1 + r[2] for r in rows])
    s = decode_samples(encode_samples(t, v, q))
    assert s.q.tolist() == q.tolist()
    good = np.isfinite(v)
    assert s.v[good].tobytes() == v[good].tobytes()
    assert np.isnan(s.v[~good]).all()  # written as null, read as NaN
    assert s.good.tolist() == (q == 0).tolist()


def test_encoder_output_is_standard_compact_json():
    raw = encode_samples([0.1, 1e-300], [float("nan"), 2**53], q=[7, 0])
    assert raw == b'{"t":[0.1,1e-300],"v":[null,9007199254740992.0],"q":[7,0]}'
    json.loads(raw, parse_constant=lambda c: pytest.fail(f"non-standard token {c}"))


def test_single_sample_form_and_str_input():
    s = decode_samples('{"t": 12.5, "v": -1, "q": 2}')
    assert (s.t.tolist(), s.v.tolist(), s.q.tolist()) == ([12.5], [-1.0], [2])
    assert len(decode_samples(b'{"v": 3, "t": 1}')) == 1


def test_python_nan_tokens_follow_the_quality_rule():
    assert np.isnan(decode_samples('{"t": [0], "v": [NaN], "q": [1]}').v[0])
    with pytest.raises(PayloadError, match=r"'v': non-finite value inf at index 1 is not marked bad"):
        decode_samples('{"t": [0, 1], "v": [1, Infinity]}')


def test_decoded_arrays_are_read_only():
    s = decode_samples(encode_samples([0.0], [1.0]))
    with pytest.raises(ValueError):
        s.v[0] = 2.0


@pytest.mark.parametrize(
    "payload, match",
    [
        pytest.param(b'\xff{"t":1}', r"payload: expected UTF-8 JSON, invalid byte at offset 0", id="utf8"),
        pytest.param(b'{"t": [1,', r"payload: invalid JSON \(Expecting value at char 9\)", id="json"),
        pytest.param(b"[1, 2]", r"payload: expected a JSON object with keys 't', 'v'\[, 'q'\], got list", id="not-object"),
        pytest.param(b'{"t": [1]}', r"missing \['v'\], unknown \[\]", id="missing-key"),
        pytest.param(b'{"t": [1], "v": [1], "val": 3}', r"missing \[\], unknown \['val'\]", id="unknown-key"),
        pytest.param(b'{"t": [1, 2], "v": [1]}', r"must be equally long, got t=2, v=1$", id="length"),
        pytest.param(b'{"t": [1], "v": [1], "q": [0, 0]}', r"must be equally long, got t=1, v=1, q=2", id="q-length"),
        pytest.param(b'{"t": [1], "v": ["1.5"]}', r"'v': expected numbers or null, got str '1.5'", id="string"),
        pytest.param(b'{"t": [1, 2], "v": [1, true]}', r"'v': expected numbers or null, got bool True", id="bool"),
        pytest.param(b'{"t": [null], "v": [1]}', r"'t': expected numbers, got NoneType None", id="null-t"),
        pytest.param(b'{"t": [1e999], "v": [1]}', r"'t': expected finite times, got inf at index 0", id="inf-t"),
        pytest.param(b'{"t": [0, 1], "v": [1, null]}', r"'v': non-finite value nan at index 1 is not marked bad", id="null-v"),
        pytest.param(b'{"t": [0], "v": [NaN], "q": [0]}', r"non-finite value nan at index 0 is not marked bad", id="nan-good-q"),
        pytest.param(b'{"t": [0], "v": [1], "q": [0.0]}', r"'q': expected integers \(0 = good\), got float 0.0", id="q-float"),
        pytest.param(b'{"t": [], "v": []}', r"payload: expected at least one sample, got an empty batch", id="empty"),
        pytest.param(b'{"t": [1], "v": 1}', r"batch 't' is a list, so 'v' \(and 'q'\) must be lists too", id="mixed-batch"),
        pytest.param(b'{"t": 1, "v": [1]}', r"single-sample 't' is a number, so 'v' \(and 'q'\) must be numbers", id="mixed-single"),
        pytest.param(b'{"t": [1], "v": [1e400]}', r"'v': non-finite value inf at index 0", id="overflow-float"),
        pytest.param(b'{"t": [1], "v": [1], "q": [99999999999999999999]}', r"'q': integer out of int64 range", id="q-overflow"),
    ],
)
def test_malformed_payloads_are_rejected_with_a_reason(payload, match):
    with pytest.raises(PayloadError, match=match):
        decode_samples(payload)


def test_float_overflowing_integer_is_rejected():
    with pytest.raises(PayloadError, match=r"'v': number out of float64 range"):
        decode_samples(b'{"t": [1], "v": [' + b"9" * 400 + b"]}")


def test_oversized_batch_is_rejected_before_conversion():
    raw = encode_samples(np.arange(11.0), np.zeros(11))
    assert len(decode_samples(raw, max_samples=11)) == 11
    with pytest.raises(PayloadError, match=r"batch of 11 samples exceeds max_samples=10"):
        decode_samples(raw, max_samples=10)


def test_non_bytes_payload_is_rejected():
    with pytest.raises(PayloadError, match=r"payload: expected bytes or str, got int"):
        decode_samples(42)


@pytest.mark.parametrize(
    "args, match",
    [
        pytest.param(([0.0, 1.0], [1.0]), r"encode_samples: expected equally long 1-D t, v\[, q\], got t\(2,\), v\(1,\)", id="length"),
        pytest.param(([], []), r"encode_samples: expected at least one sample, got an empty batch", id="empty"),
        pytest.param(([0.0], [math.inf]), r"'v': non-finite value inf at index 0 is not marked bad", id="inf-good"),
        pytest.param(([0.0], [1.0], [0.5]), r"'q': expected integers \(0 = good\), got dtype float64", id="q-float"),
        pytest.param(([math.nan], [1.0]), r"'t': expected finite times, got nan at index 0", id="nan-t"),
    ],
)
def test_encoder_rejects_what_the_decoder_would(args, match):
    with pytest.raises(PayloadError, match=match):
        encode_samples(*args)


def test_concatenate_keeps_order_and_fills_missing_quality_with_good():
    a = decode_samples(encode_samples([0.0, 1.0], [1.0, 2.0]))
    b = decode_samples(encode_samples([2.0], [math.nan], q=[4]))
    c = Samples.concatenate([a, b])
    assert c.t.tolist() == [0.0, 1.0, 2.0] and c.q.tolist() == [0, 0, 4]
    assert Samples.concatenate([a, a]).q is None and len(Samples.concatenate([])) == 0


def test_schema_describes_both_forms_and_forbids_unknown_keys():
    assert SCHEMA["title"] == SCHEMA_NAME == "cpa.Samples"
    json.dumps(SCHEMA)  # storable as the MCAP schema
    batch, single = SCHEMA["oneOf"]
    for form in (batch, single):
        assert form["required"] == ["t", "v"] and form["additionalProperties"] is False
        assert set(form["properties"]) == {"t", "v", "q"}
    assert batch["properties"]["t"]["minItems"] == 1


@pytest.mark.parametrize(
    "topic, expected",
    [
        ("plant/area1/FIC101/y", Topic("plant", "area1", "FIC101", "y")),
        ("plant/north/area1/TIC7/eps", Topic("plant", "north/area1", "TIC7", "eps")),
        ("site/FIC1/ud", Topic("site", "", "FIC1", "ud")),
    ],
)
def test_parse_topic(topic, expected):
    assert parse_topic(topic) == expected
    assert str(expected) == topic


@pytest.mark.parametrize(
    "topic, match",
    [
        ("plant/y", r"expected '<prefix>/<area\.\.\.>/<loop>/<signal>', got 'plant/y'"),
        ("plant//L1/y", r"got 'plant//L1/y'"),
        ("plant/*/L1/y", r"expected a concrete key without wildcards"),
        ("plant/a/L1/pv", r"expected signal in r\|y\|u\|ud\|rd\|yhat\|eps\|mode, got 'pv'"),
    ],
)
def test_parse_topic_rejects(topic, match):
    with pytest.raises(PayloadError, match=match):
        parse_topic(topic)


def test_make_topic_round_trips_every_signal():
    for sig in SIGNALS:
        assert parse_topic(make_topic("L1", sig, area="a/b")).signal == sig
    assert make_topic("FIC101", "y") == "plant/FIC101/y"
