"""End to end over real Zenoh: publisher process → ``watch`` process and ``record`` process.

One scripted run (module fixture) carries a clean loop and a loop with every
kind of flaw docs/formats.md#alignment-and-gaps names (a gap, NaN marked bad, a bad-quality value, an
out-of-order batch, a late sample, a duplicated batch), plus a foreign key and
a malformed payload. The tests then check that

* the ``.rrd`` that watch wrote equals, window by window, the pipeline run
  directly on the MCAP the recorder wrote (replay/to_pipeline.py), same seed;
* the recorder → replay round trip lost no sample;
* every flaw is counted, reaches ``--json`` and the ``events`` TextLog;
* a separate process ``get``s ``cpa/**`` and receives the latest result per key,
  and a foreign ``put`` on ``cpa/**`` does not change what the bus answers.
"""
from __future__ import annotations

import json
import signal
import textwrap
import time

import numpy as np
import pytest
from helpers_zenoh import REPO, free_port, peer_code, spawn
from scipy.signal import lfilter

from replay.rrd import read_recording
from cpa_stream.stream.runner import StreamRunner
from cpa_stream.config import load_config
from cpa_stream.payload import encode_samples
from replay.to_pipeline import replay_config, replay_to_pipeline

N = 1000
CLEAN, FLAWED = "plant/t/CLEAN/y", "plant/t/CLEAN/u"
BAD = "plant/t/BAD/y"
FOREIGN = "plant/t/ZZZ/y"
CONFIG = textwrap.dedent(f"""\
    [defaults]
    window = 200
    hop = 100
    reps = 49
    max_order = 6
    seed = 7
    backlog = "keep_all"
    methods = ["percentile", "bc_percentile"]
    [[loop]]
    name = "CLEAN"
    ts_s = 1.0
    delay_samples = 2
    y = "{CLEAN}"
    u = "{FLAWED}"
    [[loop]]
    name = "BAD"
    ts_s = 1.0
    delay_samples = 2
    stationarity = "off"
    reorder_samples = 32
    y = "{BAD}"
    """)


def _ar(seed: int) -> np.ndarray:
    return lfilter([1.0], [1.0, -0.6], np.random.default_rng(seed).standard_normal(N))


def _script() -> tuple[list[tuple[str, str]], dict]:
    """(key, payload) in sending order, and the flaws it contains."""
    t = np.arange(N, dtype=float)
    y, u, b = _ar(1), _ar(2), _ar(3)
    q = np.zeros(N, dtype=np.int64)
    b[300], q[300], q[301] = np.nan, 1, 2           # NaN marked bad; a finite value with bad quality
    keep = np.ones(N, bool)
    keep[100:105] = False                           # a 5-sample gap in BAD/y
    msgs: list[tuple[str, bytes]] = []
    for s in range(0, N, 10):
        sl = slice(s, s + 10)
        msgs.append((CLEAN, encode_samples(t[sl], y[sl])))
        msgs.append((FLAWED, encode_samples(t[sl], u[sl])))
        k = keep[sl]
        if k.any():
            msgs.append((BAD, encode_samples(t[sl][k], b[sl][k], q[sl][k])))
        if s == 700:                                # the same batch again: 10 duplicates
            msgs.append(msgs[-1])
        if s == 600:                                # a sample for a row already final: late
            msgs.append((BAD, encode_samples([500.0], [0.0])))
    i = next(k for k, (key, p) in enumerate(msgs) if key == BAD and p.startswith(b'{"t":[400.0'))
    j = next(k for k, (key, p) in enumerate(msgs) if key == BAD and p.startswith(b'{"t":[410.0'))
    msgs[i], msgs[j] = msgs[j], msgs[i]             # out of order, inside the reorder window: put in place
    msgs.insert(50, (FOREIGN, encode_samples([0.0], [1.0])))
    msgs.insert(60, (BAD, b'{"t": [1, 2], "v": [1]'))
    flaws = {"gaps": 5, "bad_quality": 2, "duplicates": 10, "late": 1, "unknown": 1, "malformed": 1}
    return [(k, p.decode()) for k, p in msgs], flaws


PUBLISHER = """
import json, time, zenoh
from recorders.publisher import declare_publishers, wait_matching
msgs = json.load(open({path!r}))
pubs = declare_publishers(session, sorted({{k for k, _ in msgs}}))
assert wait_matching([pubs[k] for k in {wait!r}], 20), "no subscriber"
time.sleep(0.5)
for k, p in msgs:
    pubs[k].put(p.encode(), timestamp=session.new_timestamp())
time.sleep(1.5)  # closing the session drops what is still queued
print("published", len(msgs), file=sys.stderr, flush=True)
"""

QUERY = """
import json
session.put("cpa/CLEAN/harris", b'{{"xi": -1}}')   # a foreign write: the bus must not act on it
time.sleep(0.3)
deadline = time.monotonic() + 20
while True:
    got = {{}}
    for r in session.get("cpa/**", timeout=3):
        if r.ok is not None:
            got[str(r.ok.key_expr)] = json.loads(r.ok.payload.to_bytes())
    if got.get("cpa/CLEAN/harris", {{}}).get("window") == {window} or time.monotonic() > deadline:
        break
    time.sleep(0.2)
print(json.dumps(got))
"""


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("watch")
    cfg = tmp / "loops.toml"
    cfg.write_text(CONFIG)
    msgs, flaws = _script()
    (tmp / "msgs.json").write_text(json.dumps(msgs))
    pw, pr = free_port(), free_port()
    watch = spawn(["cpa_stream.cli.main", "watch", "--config", str(cfg), "--key", "plant/**", "-l",
                   f"tcp/127.0.0.1:{pw}", "--save", str(tmp / "watch.rrd"), "--json", str(tmp / "watch.json")])
    rec = spawn(["cpa_stream.cli.main", "record", "--key", "plant/**", "--out", str(tmp / "log.mcap"), "-l",
                 f"tcp/127.0.0.1:{pr}", "--json", "-"])
    procs = [watch, rec]
    try:
        watch.wait_for("cpa-stream watch: watching", timeout=30)
        rec.wait_for("cpa-stream record: recording", timeout=30)
        pub = spawn(peer_code(connect_ports=[pw, pr]) + PUBLISHER.format(path=str(tmp / "msgs.json"),
                                                                          wait=[CLEAN, BAD]))
        procs.append(pub)
        rc, _, err = pub.finish(timeout=60)
        assert rc == 0, err
        # windows 0..7 of CLEAN end before the last 16 (reorder) rows: assessed live, before the stop
        query = spawn(peer_code(connect_ports=[pw]) + QUERY.format(window=7))
        procs.append(query)
        rc, qout, err = query.finish(timeout=60)
        assert rc == 0, err
        watch.popen.send_signal(signal.SIGINT)
        rec.popen.send_signal(signal.SIGTERM)
        wrc, wout, werr = watch.finish(timeout=60)
        rrc, rout, rerr = rec.finish(timeout=30)
        assert (wrc, rrc) == (0, 0), werr + rerr
    finally:
        for p in procs:
            p.kill()
    return {"tmp": tmp, "cfg": cfg, "msgs": msgs, "flaws": flaws, "query": json.loads(qout),
            "watch_json": json.loads((tmp / "watch.json").read_text()), "watch_out": wout,
            "record": json.loads(rout)}


@pytest.fixture(scope="module")
def replayed(run):
    runner = StreamRunner(replay_config(load_config(run["cfg"])))
    rep = replay_to_pipeline(run["tmp"] / "log.mcap", runner.feed)
    return rep, runner.close()


def test_watch_recording_equals_the_pipeline_on_the_recorded_log(run, replayed):
    live = read_recording(run["tmp"] / "watch.rrd")
    _, res = replayed
    assert set(live) == {"CLEAN", "BAD"}
    assert len(live["CLEAN"]) == 9 and len(live["BAD"]) == 9   # N = 1000, window 200, hop 100
    for loop in live:
        assert live[loop] == res.windows[loop], loop
    assert [w["window"] for w in live["CLEAN"]] == list(range(9))
    xi = [w["harris"]["xi"] for w in live["CLEAN"]]
    assert all(x > 1 for x in xi) and len(set(xi)) == len(xi)   # real, distinct assessments
    assert run["watch_json"]["loops"] == [{"loop": k, "windows": v} for k, v in res.windows.items()]


def test_recorder_to_replay_round_trip_loses_nothing(run, replayed):
    rep, res = replayed
    sent = len(run["msgs"])
    assert run["record"]["messages"] == sent == rep.messages
    assert run["watch_json"]["source"]["messages"] == sent
    assert run["watch_json"]["stats"] == res.stats | {"queue_depth": 0, "max_queue_depth":
                                                      run["watch_json"]["stats"]["max_queue_depth"]}
    published = sum(len(json.loads(p)["t"]) if p.endswith("}") and key != FOREIGN else 0 for key, p in run["msgs"])
    assert res.stats["samples_in"] == published


def test_every_flaw_is_counted_in_json_and_the_events_log(run):
    st, flaws = run["watch_json"]["stats"], run["flaws"]
    bad = st["loops"]["BAD"]
    assert sum(bad["gaps"].values()) == flaws["gaps"]
    assert sum(bad["bad_quality"].values()) + sum(bad["non_finite"].values()) == flaws["bad_quality"]
    assert sum(bad["duplicates"].values()) == flaws["duplicates"]
    assert sum(bad["late"].values()) == flaws["late"]
    assert st["unknown_topics"] == {FOREIGN: 1} and st["bad_messages"] == flaws["malformed"]
    clean = st["loops"]["CLEAN"]
    assert sum(sum(clean[k].values()) for k in ("gaps", "bad_quality", "late", "duplicates")) == 0
    events = _text_log(run["tmp"] / "watch.rrd")
    for kind in ("gap:", "bad_samples:", "duplicate", "late", "unknown_topic:", "bad_message:", "incomplete_window:"):
        assert any(kind in e for e in events), (kind, events)
    incomplete = [w for w in run["watch_json"]["loops"][1]["windows"] if not w["complete"]]
    assert [w["window"] for w in incomplete] == [0, 1, 2, 3]     # windows holding rows 100..104 and 300..301
    assert all(w["harris"] is None if "harris" in w else True for w in incomplete)
    assert "gaps" in run["watch_out"] and "malformed messages 1" in run["watch_out"]


def _text_log(path) -> list[str]:
    from rerun.chunk import RrdReader

    out = []
    for chunk in RrdReader(str(path)).stream().to_chunks():
        if str(chunk.entity_path).strip("/") == "events":
            batch = chunk.to_record_batch()
            for name in batch.schema.names:
                if name.endswith("TextLog:text"):
                    out += [t[0] if isinstance(t, list) else t for t in batch.column(name).to_pylist()]
    return out


def test_a_separate_process_gets_the_latest_result_per_key(run):
    got = run["query"]
    final = {lp["loop"]: lp["windows"] for lp in run["watch_json"]["loops"]}
    assert {"cpa/CLEAN/harris", "cpa/CLEAN/settling_time", "cpa/CLEAN/window", "cpa/BAD/window"} <= set(got)
    h = got["cpa/CLEAN/harris"]
    assert h["window"] == 7 and h["xi"] != -1                    # the foreign put changed nothing
    assert h["xi"] == final["CLEAN"][7]["harris"]["xi"] and h["ci"] == final["CLEAN"][7]["harris"]["ci"]
    assert got["cpa/CLEAN/settling_time"]["value"] == final["CLEAN"][7]["settling_time"]["value"]
    assert got["cpa/CLEAN/window"]["window"] == 7


PACED = """
from recorders.publisher import declare_publishers, wait_matching
from cpa_stream.payload import encode_samples
keys = ["plant/d/FIC1/y", "plant/d/FIC1/u", "plant/d/TIC2/y", "plant/d/TIC2/mode"]
pubs = declare_publishers(session, keys)
assert wait_matching(pubs.values(), 20)
for s in range(0, 400, 10):
    for k in keys:
        pubs[k].put(encode_samples([float(t) for t in range(s, s + 10)], [0.5] * 10))
    time.sleep(0.05)
time.sleep(1.0)
print("done", file=sys.stderr, flush=True)
"""


def test_watch_without_config_discovers_the_loops_and_loses_nothing(tmp_path):
    port = free_port()
    watch = spawn(["cpa_stream.cli.main", "watch", "--key", "plant/**", "--ts", "1", "--delay", "2", "--discover", "3",
                   "-l", f"tcp/127.0.0.1:{port}", "--save", str(tmp_path / "w.rrd"), "--json", "-"])
    try:
        watch.wait_for("discovering loops", timeout=30)
        pub = spawn(peer_code(connect_ports=[port]) + PACED)
        rc, _, err = pub.finish(timeout=60)
        assert rc == 0, err
        watch.popen.send_signal(signal.SIGTERM)
        wrc, out, werr = watch.finish(timeout=60)
    finally:
        watch.kill()
    assert wrc == 0, werr
    js = json.loads(out)
    assert set(js["stats"]["loops"]) == {"FIC1", "TIC2"}
    assert js["source"]["messages"] == 160 and js["stats"]["samples_in"] == 1600   # 'mode' is a signal of TIC2
    assert js["stats"]["unknown_topics"] == {}
    assert read_recording(tmp_path / "w.rrd") == {}                 # valid file; 400 samples < one window
