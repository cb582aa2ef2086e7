"""StreamRunner (records, verdicts, event log), ZenohSource and ResultsBus edges, pinned error messages."""
from __future__ import annotations

import json
import textwrap

import numpy as np
import pytest
import zenoh
from helpers_zenoh import START_S, free_port, loopback_config, spawn_program, wait_until

from cpa_stream.bus.results_bus import ResultsBus, result_documents
from cpa_stream.assess.verdict import verdict
from cpa_stream.stream.records import window_record
from cpa_stream.stream.runner import LoopSummary, StreamRunner, summary_table
from cpa_stream.bus.zenoh_source import ZenohSource, keys_for_config
from cpa_stream.cli.main import build_parser
from cpa_stream.config import load_config
from cpa_stream.errors import InvalidParameterError
from cpa_stream.payload import encode_samples
from replay.to_pipeline import replay_to_pipeline

CFG = load_config(textwrap.dedent("""\
    [defaults]
    window = 100
    hop = 50
    reps = 49
    max_order = 4
    stationarity = "off"
    [[loop]]
    name = "L1"
    ts_s = 1.0
    delay_samples = 2
    y = "plant/a/L1/y"
    """))


def _rec(xi, ci, tau=5.0, **kw):
    return {"complete": True, "error": None, "harris": {"xi": xi, "ci": {"bc_percentile": ci}},
            "settling_time": {"value": tau}, **kw}


@pytest.mark.parametrize("rec, expected", [
    (None, "no data"),
    (_rec(1.5, [1.2, 1.8]), "ok"),
    (_rec(3.0, [2.5, 3.5]), "poor"),
    (_rec(2.1, [1.7, 2.6]), "marginal"),
    (_rec(1.5, [1.2, 1.8], tau=400.0), "slow"),
    (_rec(None, [None, None]), "not assessed"),
    ({"complete": False, "flags": ["incomplete"]}, "not assessed"),
    (_rec(1.5, [1.2, 1.8], error="UnstableModelError: x"), "error"),
])
def test_verdict_reads_the_interval_against_the_alarm_level(rec, expected):
    assert verdict(rec, xi_alarm=2.0) == expected


def test_summary_table_has_one_row_per_loop_with_interval():
    rows = [LoopSummary("L1", 3, 2, 1.51234, (1.3, 1.8), 6.0, (5.0, 7.0), "ok"),
            LoopSummary("L2", 1, 0, None, (None, None), None, (None, None), "not assessed")]
    lines = summary_table(rows).splitlines()
    assert lines[0].split()[:3] == ["loop", "windows", "ξ"] and len(lines) == 3
    assert "2/3" in lines[1] and "1.512" in lines[1] and "[1.300, 1.800]" in lines[1] and "[5, 7]" in lines[1]
    assert lines[2].startswith("L2") and "—" in lines[2] and lines[2].endswith("not assessed")


def test_runner_records_complete_and_incomplete_windows_json_safe(tmp_path):
    t = np.arange(300.0)
    y = np.random.default_rng(0).standard_normal(300)
    q = np.zeros(300, dtype=np.int64)
    q[120] = 1
    runner = StreamRunner(CFG, mode="inline")
    runner.feed("plant/a/L1/y", encode_samples(t, y, q))
    res = runner.close()
    recs = res.windows["L1"]
    assert [r["window"] for r in recs] == [0, 1, 2, 3, 4]
    assert [r["complete"] for r in recs] == [True, False, False, True, True]
    assert recs[1]["harris"] is None and recs[1]["settling_time"] is None   # marked, never faked
    assert "incomplete window" in recs[1]["flags"][0] and recs[1]["start_s"] == 50.0
    assert recs[0]["harris"]["xi"] >= 1 and recs[0]["seed"] != recs[3]["seed"]
    json.dumps(res.to_json(), allow_nan=False)           # NaN never reaches the JSON
    assert res.events["incomplete_window"] == 2 and res.events["bad_samples"] == 1
    assert res.summary[0].assessed == 3 and res.summary[0].windows == 5


def test_event_log_is_capped_but_every_event_counted(tmp_path):
    from rerun.chunk import RrdReader

    from recorders.rerun_sink import RerunSink, RecordingTarget, open_recording
    import argparse

    sink = RerunSink(open_recording(RecordingTarget(save=str(tmp_path / "e.rrd")), "t"))
    runner = StreamRunner(CFG, sink=sink, max_event_logs=3, mode="inline")
    for k in range(6):
        runner.feed(f"plant/a/X{k}/y", b'{"t":0,"v":1}')
    res = runner.close()
    assert res.events == {"unknown_topic": 6} and res.stats["unknown_topics"] == {f"plant/a/X{k}/y": 1 for k in range(6)}
    texts = []
    for chunk in RrdReader(str(tmp_path / "e.rrd")).stream().to_chunks():
        if str(chunk.entity_path).strip("/") == "events":
            b = chunk.to_record_batch()
            col = next(n for n in b.schema.names if n.endswith("TextLog:text"))
            texts += [x[0] if isinstance(x, list) else x for x in b.column(col).to_pylist()]
    assert len(texts) == 4 and texts[-1].startswith("more than 3 events") and "plant/a/X0/y" in texts[0]


def test_result_documents_split_the_record_by_index():
    rec = window_record_stub = {"loop": "L1", "window": 2, "seed": 9, "complete": True,
                                "assessment": {"start_s": 0.0, "end_s": 1.0, "n": 1, "stationary": True, "order": 1,
                                               "model": "ar(1)", "harris": {"xi": 1.2, "ci": {}},
                                               "settling_time": {"value": 3.0, "ci": {}}}}
    docs = result_documents(window_record_stub)
    assert set(docs) == {"window", "harris", "settling_time"}
    assert docs["harris"]["xi"] == 1.2 and docs["harris"]["window"] == 2 and docs["harris"]["model"] == "ar(1)"
    assert docs["settling_time"]["value"] == 3.0 and docs["window"] is rec


@pytest.mark.slow   # the sender is another process
@pytest.mark.parametrize("handler", ["fifo", "callback"])
def test_source_over_overlapping_keys_takes_each_sample_once(handler):
    port = free_port()
    got, bursts = [], []

    class BurstSink:              # a sink that takes bursts (as StreamRunner does): the FIFO pumps hand them over
        def __call__(self, *m):
            got.append(m)

        def feed_many(self, messages):
            bursts.append(len(messages))
            got.extend(messages)

    with zenoh.open(loopback_config(port)) as session:
        src = ZenohSource(session, BurstSink(), ["plant/a/L1/y", "plant/**"], handler=handler).start()
        proc = spawn_program("overlap_sender", "--connect", port)
        try:
            proc.wait_for("sent", timeout=START_S)
            assert src.wait_for(201, timeout_s=120), f"201 messages awaited, got {len(got)}"
            # the delete rides the other subscriber: with callback handlers it may land after the 201st message
            wait_until(lambda: src.stats.deletes >= 1, 120, "the delete of plant/a/L1/y")
            stats = src.stop()
            proc.release()
            rc, _, err = proc.finish(timeout=60)
        finally:
            proc.kill()
        assert rc == 0, err
    assert stats.messages == 201 and stats.deletes == 1 and stats.per_topic == {"plant/a/L1/y": 200, "plant/b/OTHER/u": 1}
    assert [json.loads(d)["t"] for topic, d, _ in got if topic == "plant/a/L1/y"] == list(range(200))
    assert all(isinstance(ns, int) and ns > 0 for *_, ns in got)
    assert all(0 < b <= src.burst for b in bursts) and (handler == "fifo" or not bursts)


def test_keys_for_config_lists_every_configured_topic():
    assert keys_for_config(CFG) == ["plant/a/L1/y"]


@pytest.mark.parametrize("kwargs, match", [
    (dict(keys=[]), r"keys: expected at least one key expression to subscribe, got none"),
    (dict(keys=["a"], handler="ring"), r"handler: expected 'callback' or 'fifo', got 'ring'"),
    (dict(keys=["a"], capacity=0), r"capacity: expected a positive FIFO size, got 0"),
    (dict(keys=["a"], burst=0), r"burst: expected a positive number of samples, got 0"),
])
def test_source_errors_are_named(kwargs, match):
    with pytest.raises(InvalidParameterError, match=match):
        ZenohSource(None, lambda *m: None, **kwargs)


def test_source_rejects_an_invalid_key_expression():
    with zenoh.open(loopback_config(free_port())) as session:
        with pytest.raises(InvalidParameterError, match=r"keys: expected valid Zenoh key expressions, got \['a//b'\]"):
            ZenohSource(session, lambda *m: None, ["a//b"]).start()


@pytest.mark.parametrize("prefix", ["", "cpa/**", "/cpa", "cpa/"])
def test_results_bus_prefix_must_be_plain(prefix):
    with pytest.raises(InvalidParameterError, match=r"prefix: expected a plain key expression chunk like 'cpa', got"):
        ResultsBus(None, prefix)


def test_replay_max_pending_must_be_positive():
    with pytest.raises(InvalidParameterError, match=r"max_pending: expected a positive number of windows, got 0"):
        replay_to_pipeline("x.mcap", lambda *m: None, max_pending=0)


@pytest.mark.parametrize("argv, match", [
    (["watch"], r"--config / --key: give a loop configuration or a key expression to watch"),
    (["watch", "--key", "plant/**"], r"--ts / --delay: without --config, the sample time and the Harris horizon b"),
    (["watch", "--key", "p/**", "--ts", "1", "--delay", "2", "--duration", "0"], r"--duration: expected seconds > 0, got 0"),
    (["watch", "--key", "p/**", "--ts", "1", "--delay", "2", "--discover", "-1"], r"--discover: expected seconds > 0, got -1"),
    (["replay", "x.mcap"], r"--config: replay into the pipeline needs a loop configuration \(or use --publish\)"),
    (["replay", "x.mcap", "--publish", "--speed", "-2"], r"--speed: expected >= 0 \(0 or inf: as fast as possible\), got -2"),
])
def test_cli_errors_are_named(argv, match):
    args = build_parser().parse_args(argv)
    with pytest.raises(InvalidParameterError, match=match):
        args._run(args)


def test_an_assessment_error_is_a_marked_window_with_verdict_error():
    from dataclasses import replace

    cfg = replace(CFG, loops=[replace(CFG.loops[0], reps=29)])   # too few replicates for 95% percentile ranks
    runner = StreamRunner(cfg, mode="inline")
    runner.feed("plant/a/L1/y", encode_samples(np.arange(100.0), np.random.default_rng(1).standard_normal(100)))
    res = runner.close()
    (rec,) = res.windows["L1"]
    assert rec["error"].startswith("InvalidParameterError: reps:") and rec["harris"] is None
    assert rec["flags"][-1].startswith("not assessed: InvalidParameterError: reps:")
    assert res.summary[0].verdict == "error"
