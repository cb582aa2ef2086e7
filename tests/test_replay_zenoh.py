"""MCAP → Zenoh replay and the live publisher: same bytes on the bus, paced by plant time."""
from __future__ import annotations

import io
import json
import threading
import time

import numpy as np
import pytest
import zenoh
from helpers_zenoh import START_S, free_port, loopback_config, spawn
from mcap.reader import make_reader

from cpa_stream.errors import InvalidParameterError
from cpa_stream.payload import Samples, decode_samples, encode_samples
from recorders.mcap_log import McapLogWriter, write_signals
from recorders.publisher import publish_signals
from replay.to_zenoh import replay_to_zenoh

Y, U = "plant/area1/FIC101/y", "plant/area1/FIC101/u"


def _signals(n=120, ts=0.05):
    rng = np.random.default_rng(3)
    t = 100.0 + np.arange(n) * ts
    return {Y: (t, rng.standard_normal(n)), U: (t, rng.standard_normal(n))}


@pytest.fixture()
def pair():
    """Two real sessions over loopback: (sender, subscriber-side)."""
    port = free_port()
    with zenoh.open(loopback_config(port)) as rx, zenoh.open(loopback_config(connect_ports=[port])) as tx:
        yield tx, rx


def _drain(sub, n, timeout=60.0):
    out, deadline = [], time.monotonic() + timeout
    while len(out) < n and time.monotonic() < deadline:
        s = sub.try_recv()
        if s is None:
            time.sleep(0.005)
        else:
            out.append((str(s.key_expr), s.payload.to_bytes(), str(s.encoding)))
    return out


@pytest.mark.slow
def test_replay_into_a_recorder_process_reproduces_the_log_bytes(tmp_path):
    src = tmp_path / "src.mcap"
    write_signals(src, _signals(), batch_size=25)
    with open(src, "rb") as f:
        original = [(c.topic, m.data) for _, c, m in make_reader(f).iter_messages()]
    port = free_port()
    rec = spawn(["cpa_stream.cli.main", "record", "--out", str(tmp_path / "copy.mcap"), "-l", f"tcp/127.0.0.1:{port}",
                 "--max-messages", str(len(original)), "--json", "-", "--duration", "600"])
    rec.wait_for("cpa-stream record: recording", timeout=START_S)
    with zenoh.open(loopback_config(connect_ports=[port])) as session:
        report = replay_to_zenoh(src, session, speed=float("inf"), wait_subscribers_s=60)
        rc, out, err = rec.finish(timeout=120)
    assert rc == 0, err
    with open(tmp_path / "copy.mcap", "rb") as f:
        copied = [(c.topic, m.data) for _, c, m in make_reader(f).iter_messages()]
    assert copied == original and json.loads(out)["messages"] == len(original)
    assert (report.messages, report.undecodable, report.read.stopped_early) == (len(original), 0, False)
    assert report.payload_bytes == sum(len(d) for _, d in original)


def test_replay_is_paced_by_plant_time_times_speed(pair):
    tx, rx = pair
    buf = io.BytesIO()
    write_signals(buf, {Y: (np.arange(21) * 0.1, np.zeros(21))}, batch_size=5)  # last samples at 0.4 .. 2.0 s
    sub = rx.declare_subscriber(Y, zenoh.handlers.FifoChannel(1000))
    buf.seek(0)
    report = replay_to_zenoh(buf, tx, speed=4.0, wait_subscribers_s=60)
    got = _drain(sub, 5)
    assert len(got) == 5 and all(enc == "application/json" for *_, enc in got)
    assert report.elapsed_s >= (2.0 - 0.4) / 4.0 * 0.95  # slept at least the plant span / speed
    assert report.elapsed_s < 0.4 + 5.0


def test_replay_stops_on_event_and_reports_a_truncated_log(pair):
    tx, rx = pair
    buf = io.BytesIO()
    with McapLogWriter(buf, chunk_size=256) as w:
        for i in range(100):
            w.write(Y, encode_samples([float(i)], [1.0]), i + 1)
    cut = io.BytesIO(buf.getvalue()[: len(buf.getvalue()) // 2])
    r = replay_to_zenoh(cut, tx, speed=0)
    assert r.read.stopped_early and 0 < r.messages < 100 and r.messages == r.read.messages
    stop = threading.Event()
    threading.Timer(0.2, stop.set).start()
    r = replay_to_zenoh(io.BytesIO(buf.getvalue()), tx, speed=1.0, stop_event=stop)  # 99 s of plant time
    assert r.stopped and r.messages < 5 and r.elapsed_s < 5


def test_replay_puts_undecodable_payloads_unchanged_and_counts_them(pair):
    tx, rx = pair
    buf = io.BytesIO()
    with McapLogWriter(buf) as w:
        w.write(Y, b"\x00binary junk", 5, 5)
        w.write(Y, encode_samples([1.0], [2.0]), 6)
    sub = rx.declare_subscriber(Y, zenoh.handlers.FifoChannel(100))
    buf.seek(0)
    r = replay_to_zenoh(buf, tx, speed=float("inf"), wait_subscribers_s=60)
    assert [d for _, d, _ in _drain(sub, 2)] == [b"\x00binary junk", encode_samples([1.0], [2.0])]
    assert (r.messages, r.undecodable) == (2, 1)


def test_publish_signals_sends_every_sample_interleaved_in_plant_time(pair):
    tx, rx = pair
    sig = _signals(95)
    sub = rx.declare_subscriber("plant/**", zenoh.handlers.FifoChannel(1000))
    r = publish_signals(tx, sig, speed=float("inf"), batch_size=10, wait_subscribers_s=60)
    assert (r.messages, r.samples, r.stopped) == (20, 190, False)
    got = _drain(sub, 20)
    parts: dict[str, list[Samples]] = {}
    for topic, data, _ in got:
        parts.setdefault(topic, []).append(decode_samples(data))
    for topic, (t, v) in sig.items():
        joined = Samples.concatenate(parts[topic])
        assert joined.t.tobytes() == t.tobytes() and joined.v.tobytes() == v.tobytes()
    firsts = [decode_samples(d).t[-1] for _, d, _ in got]
    assert firsts == sorted(firsts)


def test_publish_signals_paces_and_stops(pair):
    tx, _rx = pair
    sig = {Y: (np.arange(11) * 0.1, np.ones(11))}  # 1 s of plant time
    r = publish_signals(tx, sig, speed=2.0, batch_size=1)
    assert r.messages == 11 and 0.5 * 0.95 <= r.elapsed_s < 0.5 + 5
    stop = threading.Event()
    threading.Timer(0.2, stop.set).start()
    r = publish_signals(tx, {Y: (np.arange(100.0), np.ones(100))}, speed=1.0, batch_size=1, stop_event=stop)
    assert r.stopped and r.messages < 5


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"speed": -1.0}, r"speed: expected a non-negative number \(0 or inf: as fast as possible\), got -1.0"),
        ({"batch_size": 0}, r"batch_size: expected a positive number of samples, got 0"),
    ],
)
def test_publish_signals_rejects_bad_parameters(pair, kwargs, match):
    with pytest.raises(InvalidParameterError, match=match):
        publish_signals(pair[0], {Y: ([0.0], [1.0])}, **kwargs)


def test_publish_and_replay_reject_bad_input(pair):
    with pytest.raises(InvalidParameterError, match=r"signals\['plant/area1/FIC101/y'\]: expected equally long 1-D t and v"):
        publish_signals(pair[0], {Y: ([0.0, 1.0], [1.0])})
    with pytest.raises(InvalidParameterError, match=r"speed: expected a non-negative number"):
        replay_to_zenoh(io.BytesIO(), pair[0], speed=float("nan"))


def test_publisher_and_replay_write_the_binary_encoding_when_asked(pair):
    tx, rx = pair
    sig = _signals(20)
    sub = rx.declare_subscriber(Y, zenoh.handlers.FifoChannel(1000))
    publish_signals(tx, {Y: sig[Y]}, speed=float("inf"), batch_size=10, wait_subscribers_s=60, encoding="binary")
    got = _drain(sub, 2)
    assert [enc for *_, enc in got] == ["application/octet-stream;cpa-samples"] * 2
    back = Samples.concatenate([decode_samples(raw, encoding=enc) for _, raw, enc in got])
    assert back.t.tolist() == sig[Y][0].tolist() and back.v.tobytes() == sig[Y][1].tobytes()
    buf = io.BytesIO()                                   # a JSON log, re-encoded on the way out
    write_signals(buf, {Y: sig[Y]}, batch_size=10)
    buf.seek(0)
    replay_to_zenoh(buf, tx, speed=0, wait_subscribers_s=60, encoding="binary")
    again = _drain(sub, 2)
    assert [raw for _, raw, _ in again] == [raw for _, raw, _ in got]
    assert {enc for *_, enc in again} == {"application/octet-stream;cpa-samples"}
