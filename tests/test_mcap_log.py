"""MCAP log writer and reader: round trips (BytesIO and files), damaged files, malformed payloads."""
from __future__ import annotations

import io
import json

import numpy as np
import pytest
from mcap.reader import make_reader

from cpa_stream.errors import DataFileError, InvalidParameterError
from cpa_stream.payload import encode_samples
from recorders.mcap_log import McapLogWriter, seconds_to_ns, write_signals
from replay.mcap_log import iter_raw, iter_samples, load_signals, topic_matcher

Y, U = "plant/area1/FIC101/y", "plant/area1/FIC101/u"


def _signals(n=250, seed=0):
    rng = np.random.default_rng(seed)
    t = 1.7e9 + np.arange(n) * 0.5
    return {Y: (t, rng.standard_normal(n)), U: (t + 0.25, rng.standard_normal(n))}


@pytest.fixture(params=["bytesio", "file"])
def sink(request, tmp_path):
    """A log destination and a way to read it back, both as BytesIO and as a file on disk."""
    if request.param == "bytesio":
        buf = io.BytesIO()
        return buf, lambda: io.BytesIO(buf.getvalue())
    path = tmp_path / "log.mcap"
    return path, lambda: path


def test_write_signals_round_trip_is_exact(sink):
    dest, source = sink
    sig = _signals()
    assert write_signals(dest, sig, batch_size=100) == 6
    got, report = load_signals(source())
    assert set(got) == {Y, U}
    for topic, (t, v) in sig.items():
        assert got[topic].t.tobytes() == t.tobytes() and got[topic].v.tobytes() == v.tobytes()
    assert (report.messages, report.malformed, report.stopped_early, report.error) == (6, 0, False, None)
    assert report.per_topic == {Y: 3, U: 3}


def test_mcaps_own_reader_sees_schema_json_times_and_chunk_indexes_only(tmp_path):
    path = tmp_path / "x.mcap"
    payloads = [encode_samples([1.0 + i], [float(i)]) for i in range(50)]
    with McapLogWriter(path, chunk_size=512) as w:
        for i, p in enumerate(payloads):
            w.write(Y, p, log_time_ns=10_000 + i, publish_time_ns=seconds_to_ns(1.0 + i))
    with open(path, "rb") as f:
        reader = make_reader(f)
        msgs = list(reader.iter_messages())
        summary = reader.get_summary()
    assert [m.data for _, _, m in msgs] == payloads
    schema, channel, first = msgs[0]
    assert (schema.name, schema.encoding, channel.message_encoding) == ("cpa.Samples", "jsonschema", "json")
    assert json.loads(schema.data)["title"] == "cpa.Samples"
    assert (first.log_time, first.publish_time) == (10_000, 1_000_000_000)
    assert len(summary.chunk_indexes) > 3  # small chunks: several
    assert all(ci.message_index_offsets == {} for ci in summary.chunk_indexes)
    assert all(ci.compression == "zstd" for ci in summary.chunk_indexes)


def test_write_signals_interleaves_topics_by_plant_time():
    buf = io.BytesIO()
    write_signals(buf, _signals(40), batch_size=10)
    log_times = [m.log_time_ns for m in iter_raw(io.BytesIO(buf.getvalue()))]
    assert log_times == sorted(log_times) and len(log_times) == 8


def test_quality_and_bad_values_survive_the_log():
    buf = io.BytesIO()
    write_signals(buf, {Y: ([0.0, 1.0, 2.0], [1.0, np.nan, 3.0], [0, 5, 0])}, batch_size=2)
    got, _ = load_signals(io.BytesIO(buf.getvalue()))
    assert got[Y].q.tolist() == [0, 5, 0] and np.isnan(got[Y].v[1])


def test_topic_filter_exact_and_patterns():
    buf = io.BytesIO()
    sig = dict(_signals(20), **{"plant/area2/L9/y": ([0.0], [1.0])})
    write_signals(buf, sig, batch_size=10)
    for topics, want in [([Y], {Y}), ("plant/area1/**", {Y, U}), ("plant/*/*/y", {Y, "plant/area2/L9/y"}), ("**/u", {U})]:
        got, report = load_signals(io.BytesIO(buf.getvalue()), topics)
        assert set(got) == want, topics
        assert set(report.per_topic) == want
    assert topic_matcher("plant/**")("plant") and not topic_matcher("plant/**")("plantx/a")


def _log_with_chunks(n=400, chunk_size=2048) -> tuple[bytes, list[bytes]]:
    buf = io.BytesIO()
    payloads = [encode_samples(np.arange(5.0) + 5 * i, np.sin(np.arange(5.0) + i)) for i in range(n)]
    with McapLogWriter(buf, chunk_size=chunk_size) as w:
        for i, p in enumerate(payloads):
            w.write(Y, p, log_time_ns=i + 1)
    return buf.getvalue(), payloads


@pytest.mark.parametrize("fraction", [0.1, 0.25, 0.5])
def test_truncated_file_reports_what_it_read_and_where_it_stopped(fraction):
    data, payloads = _log_with_chunks()
    cut = data[: int(len(data) * fraction)]
    with pytest.raises(Exception):  # noqa: B017 - what mcap's indexed reader does
        list(make_reader(io.BytesIO(cut)).iter_messages())
    it = iter_raw(io.BytesIO(cut))
    got = [m.data for m in it]
    r = it.report
    assert r.stopped_early and r.error
    assert 0 < len(got) < len(payloads) and got == payloads[: len(got)]  # a prefix, intact
    assert 0 < r.offset <= len(cut) and r.messages == len(got)
    assert "stopped early at byte" in r.summary()
    with pytest.raises(DataFileError, match=r"<stream>: expected a complete, well-formed log, got .*stopped early at byte"):
        load_signals(io.BytesIO(cut), strict=True)


def test_cut_in_the_summary_still_yields_every_message_but_says_so():
    data, payloads = _log_with_chunks()
    it = iter_raw(io.BytesIO(data[:-30]))
    assert [m.data for m in it] == payloads
    assert it.report.stopped_early and it.report.error


def test_unfinished_file_is_readable_up_to_the_last_flush():
    buf = io.BytesIO()
    w = McapLogWriter(buf, chunk_size=1 << 20)
    for i in range(10):
        w.write(Y, encode_samples([float(i)], [1.0]), log_time_ns=i)
    w.flush()  # the recorder does this periodically; no footer yet
    it = iter_samples(io.BytesIO(buf.getvalue()))
    assert len(list(it)) == 10
    assert it.report.stopped_early and "ends between records without a footer" in it.report.error
    w.close()


def test_corrupt_chunk_is_skipped_with_a_reason_and_reading_goes_on():
    data, payloads = _log_with_chunks()
    bad = bytearray(data)
    mid = len(bad) // 2
    bad[mid : mid + 64] = bytes(64)
    it = iter_raw(io.BytesIO(bytes(bad)))
    got = [m.data for m in it]
    rep = it.report
    assert not rep.stopped_early and rep.skipped and len(got) < len(payloads) and got[-1] == payloads[-1]
    assert all(g in payloads for g in got) and rep.lost_messages == len(payloads) - len(got)


def test_not_an_mcap_file_reports_at_offset_zero(tmp_path):
    path = tmp_path / "x.mcap"
    path.write_bytes(b"t,v\n0,1\n")
    signals, report = load_signals(path)
    assert signals == {} and report.stopped_early and report.offset == 0
    assert "InvalidMagic" in report.error


def test_malformed_payloads_are_counted_with_reasons_not_lost():
    buf = io.BytesIO()
    with McapLogWriter(buf) as w:
        w.write(Y, encode_samples([0.0], [1.0]), 1)
        w.write(Y, b'{"t": [1.0], "v": ["x"]}', 2)
        w.write(Y, b"not json", 3)
        w.write(Y, encode_samples([2.0], [3.0]), 4)
    got, report = load_signals(io.BytesIO(buf.getvalue()))
    assert got[Y].t.tolist() == [0.0, 2.0]
    assert (report.messages, report.malformed, report.stopped_early) == (4, 2, False)
    assert report.reasons[0].startswith(f"{Y} #2: 'v': expected numbers")
    assert "invalid JSON" in report.reasons[1]
    with pytest.raises(DataFileError, match=r"2 malformed \(first: plant/area1/FIC101/y #2"):
        load_signals(io.BytesIO(buf.getvalue()), strict=True)


def test_writer_rejects_bad_parameters_and_writes_after_close():
    with pytest.raises(InvalidParameterError, match=r"compression: expected one of \['none', 'zstd'\], got 'lz5'"):
        McapLogWriter(io.BytesIO(), compression="lz5")
    with pytest.raises(InvalidParameterError, match=r"chunk_size: expected a positive number of bytes, got 0"):
        McapLogWriter(io.BytesIO(), chunk_size=0)
    w = McapLogWriter(io.BytesIO())
    w.close()
    w.close()  # idempotent
    with pytest.raises(InvalidParameterError, match=r"write: the writer is closed, cannot write topic 'plant/a/L/y'"):
        w.write("plant/a/L/y", b"{}", 0)


def test_write_signals_rejects_bad_input():
    with pytest.raises(InvalidParameterError, match=r"batch_size: expected a positive number of samples, got 0"):
        write_signals(io.BytesIO(), {Y: ([0.0], [1.0])}, batch_size=0)
    with pytest.raises(InvalidParameterError, match=r"signals\['plant/area1/FIC101/y'\]: expected equally long 1-D t and v"):
        write_signals(io.BytesIO(), {Y: ([0.0, 1.0], [1.0])})


def test_size_estimate_tracks_the_file_and_negative_times_clamp():
    buf = io.BytesIO()
    w = McapLogWriter(buf, chunk_size=4096)
    for i in range(200):
        w.write(Y, encode_samples([float(i)], [1.0]), i)
        assert w.size_bytes >= len(buf.getvalue())
    w.close()
    assert seconds_to_ns(-3.0) == 0 and seconds_to_ns(1.5) == 1_500_000_000


def test_unknown_record_type_skips_a_chunk_and_reports_the_hole(tmp_path):
    """A flipped opcode byte drops that chunk, never silently: the hole is reported with its size and times."""
    import struct

    import numpy as np

    from recorders.mcap_log import write_signals
    from replay.mcap_log import iter_raw

    path = tmp_path / "a.mcap"
    t = np.arange(400.0)
    write_signals(path, {"plant/a/L/y": (t, np.sin(t))}, batch_size=10, chunk_size=2000)
    data = bytearray(path.read_bytes())
    pos, chunks = 8, []
    while pos < len(data) - 8:
        opcode, length = data[pos], struct.unpack_from("<Q", data, pos + 1)[0]
        if opcode == 0x06:
            chunks.append(pos)
        if opcode == 0x02:  # footer
            break
        pos += 9 + length
    assert len(chunks) >= 3
    data[chunks[1]] = 0x7E  # the second chunk becomes an "unknown" record
    path.write_bytes(bytes(data))
    it = iter_raw(path)
    got = list(it)
    from cpa_stream.payload import decode_samples

    assert 0 < len(got) < 40
    times = np.concatenate([decode_samples(m.data).t for m in got])
    rep = it.report
    (skip,) = rep.skipped
    assert not rep.stopped_early and "opcode 0x7e" in skip.reason and skip.offset == chunks[1]
    assert skip.bytes == chunks[2] - chunks[1] and rep.lost_messages == 40 - len(got)
    hole = np.setdiff1d(t, times)                                   # exactly the samples of that chunk
    assert hole.size == 10 * rep.lost_messages and np.all(np.diff(hole) == 1)
    assert skip.start_ns is not None
