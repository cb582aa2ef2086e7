"""The ``wall_time`` timeline: live sources and recorded logs put windows at their receive time; nothing invents one.

* the pipeline hands each window the receive time of the message that completed it;
* ``replay`` of a log ``record`` wrote (``log_time`` = receive time) draws on ``wall_time``
  beside ``plant_time``; of a simulated log (``log_time`` = plant time) it does not;
* the live Zenoh path (``ZenohSource`` → ``StreamRunner``) stamps the windows, events and signals.
"""
from __future__ import annotations

import io
import textwrap

import numpy as np
import pytest
from helpers_zenoh import loopback_config, wait_until

from cpa_stream.config import load_config
from cpa_stream.payload import encode_samples
from cpa_stream.stream import Pipeline
from cpa_stream.stream.runner import StreamRunner
from recorders.mcap_log import McapLogWriter, write_signals
from replay.mcap_log import WALL_CLOCK_FROM_NS, iter_raw

Y = "plant/a/L1/y"
CFG_TEXT = textwrap.dedent(f"""\
    [defaults]
    window = 100
    hop = 50
    reps = 39
    max_order = 4
    stationarity = "off"
    diagnostics = false
    [[loop]]
    name = "L1"
    ts_s = 1.0
    delay_samples = 2
    y = "{Y}"
    """)
CFG = load_config(CFG_TEXT)
WALL0 = 1_765_000_000 * 10**9          # 2025-12-06: a wall clock


def _y(n=300, seed=0):
    return np.arange(float(n)), np.random.default_rng(seed).standard_normal(n)


def _timelines(rrd, entity: str) -> set[str]:
    from rerun.chunk import RrdReader

    names = set()
    for chunk in RrdReader(str(rrd)).stream().to_chunks():
        if str(chunk.entity_path).strip("/") == entity and not chunk.is_static:
            names |= {n for n in chunk.to_record_batch().schema.names if n in ("window", "plant_time", "wall_time")}
    return names


def _wall_values(rrd, entity: str) -> list[int]:
    from rerun.chunk import RrdReader

    out = []
    for chunk in RrdReader(str(rrd)).stream().to_chunks():
        batch = chunk.to_record_batch()
        if str(chunk.entity_path).strip("/") == entity and "wall_time" in batch.schema.names:
            out += [int(v.value) if hasattr(v, "value") else int(v) for v in batch.column("wall_time").cast("int64").to_pylist()]
    return out


def test_a_window_carries_the_receive_time_of_the_message_that_completed_it():
    t, y = _y(200)
    seen = []
    with Pipeline(CFG, assess=lambda y, **kw: float(np.var(y)), on_result=seen.append, mode="inline") as p:
        for k in range(0, 200, 10):       # message k covers samples k..k+9, received at WALL0 + k s
            p.feed(Y, (t[k:k + 10], y[k:k + 10]), WALL0 + k * 10**9)
    # window w covers [50w, 50w + 100); its rows are final once the signal is reorder_samples (16) past
    # its last one, 50w + 99: at sample 50w + 115, in the message that starts at 50w + 110
    assert CFG.loops[0].reorder_samples == 16
    # the last window is made final by the end of data: at the last message's receive time
    assert [(r.window, r.receive_time_ns) for r in seen] == [(0, WALL0 + 110 * 10**9), (1, WALL0 + 160 * 10**9),
                                                             (2, WALL0 + 190 * 10**9)]
    seen.clear()
    with Pipeline(CFG, assess=lambda y, **kw: float(np.var(y)), on_result=seen.append, mode="inline") as p:
        p.feed(Y, (t, y))
    assert seen and all(r.receive_time_ns is None for r in seen)   # no receive time given: none invented


def test_the_log_says_whether_its_log_time_is_a_receive_time():
    t, y = _y(40)
    synthetic, recorded = io.BytesIO(), io.BytesIO()
    write_signals(synthetic, {Y: (t, y)}, batch_size=10)                  # log time = plant time
    with McapLogWriter(recorded) as w:                                     # the historian: receive time
        w.write(Y, encode_samples(t, y), log_time_ns=WALL0)
    it = iter_raw(io.BytesIO(synthetic.getvalue()))
    assert [it.wall_clock_ns(m.log_time_ns) for m in it] == [None] * 4
    it = iter_raw(io.BytesIO(recorded.getvalue()))
    assert [it.wall_clock_ns(m.log_time_ns) for m in it] == [WALL0]
    assert WALL_CLOCK_FROM_NS == 946_684_800 * 10**9                      # 2000-01-01: older logs say nothing


def test_replay_draws_on_wall_time_only_for_a_recorded_log(tmp_path):
    from cpa_stream.cli.main import main

    t, y = _y(300)
    (tmp_path / "loops.toml").write_text(CFG_TEXT)
    write_signals(tmp_path / "sim.mcap", {Y: (t, y)}, batch_size=10)
    with McapLogWriter(tmp_path / "rec.mcap") as w:
        for k in range(0, 300, 10):
            w.write(Y, encode_samples(t[k:k + 10], y[k:k + 10]), log_time_ns=WALL0 + k * 10**9)
    for name in ("sim", "rec"):
        assert main(["replay", str(tmp_path / f"{name}.mcap"), "--config", str(tmp_path / "loops.toml"),
                     "--save", str(tmp_path / f"{name}.rrd"), "--signals"]) == 0
    assert _timelines(tmp_path / "sim.rrd", "loops/L1/harris/xi") == {"window", "plant_time"}
    assert _timelines(tmp_path / "sim.rrd", "loops/L1/signals/y") == {"plant_time"}
    assert _timelines(tmp_path / "rec.rrd", "loops/L1/harris/xi") == {"window", "plant_time", "wall_time"}
    assert _timelines(tmp_path / "rec.rrd", "loops/L1/signals/y") == {"plant_time", "wall_time"}
    walls = _wall_values(tmp_path / "rec.rrd", "loops/L1/harris/xi")
    assert walls[:4] == [WALL0 + (50 * w + 110) * 10**9 for w in range(4)]   # as in the first test


@pytest.mark.slow   # a Zenoh session
def test_live_zenoh_windows_are_on_the_wall_clock(tmp_path):
    import time

    import zenoh

    from cpa_stream.bus.zenoh_source import ZenohSource
    from recorders.rerun_sink import RecordingTarget, open_loop_sink

    rrd = tmp_path / "live.rrd"
    sink = open_loop_sink(RecordingTarget(save=str(rrd)), "cpa-wall-test", ["L1"])
    runner = StreamRunner(CFG, sink=sink, mode="inline", tap_signals=True, assess=lambda y, **kw: float(np.var(y)))
    t, y = _y(200)
    before = time.time_ns()
    with zenoh.open(loopback_config()) as session:
        source = ZenohSource(session, runner.feed, [Y]).start()
        pub = session.declare_publisher(Y)
        wait_until(lambda: pub.matching_status.matching, 10, "the source subscribed")
        for k in range(0, 200, 10):
            pub.put(encode_samples(t[k:k + 10], y[k:k + 10]))
        wait_until(lambda: source.stats.messages == 20, 20, "20 messages received")
        source.stop()
    runner.close()
    after = time.time_ns()
    assert _timelines(rrd, "loops/L1/signals/y") == {"plant_time", "wall_time"}
    walls = _wall_values(rrd, "loops/L1/assessment")
    assert len(walls) == 3 and all(before <= w <= after for w in walls) and walls == sorted(walls)
