"""MCAP → pipeline replay: equals live on the same samples, survives a cut log; ``replay --publish``."""
from __future__ import annotations

import json
import textwrap

import numpy as np
import pytest
from helpers_zenoh import START_S, free_port, spawn
from scipy.signal import lfilter

from replay.rrd import read_recording
from cpa_stream.stream.runner import StreamRunner
from cpa_stream.cli.main import main
from cpa_stream.config import load_config
from cpa_stream.payload import encode_samples
from recorders.mcap_log import write_signals
from replay.to_pipeline import replay_config, replay_to_pipeline

Y, U = "plant/a/L1/y", "plant/a/L1/u"
TOML = textwrap.dedent(f"""\
    [defaults]
    window = 200
    hop = 100
    reps = 49
    max_order = 6
    seed = 3
    backlog = "keep_all"
    [[loop]]
    name = "L1"
    ts_s = 0.5
    delay_samples = 3
    y = "{Y}"
    u = "{U}"
    """)


def _signals(n=700):
    rng = np.random.default_rng(5)
    t = 1000.0 + 0.5 * np.arange(n)
    return {Y: (t, lfilter([1, -0.3], [1, -0.8], rng.standard_normal(n))), U: (t, rng.standard_normal(n))}


@pytest.fixture()
def log(tmp_path):
    path = tmp_path / "log.mcap"
    write_signals(path, _signals(), batch_size=50)
    (tmp_path / "loops.toml").write_text(TOML)
    return path, tmp_path / "loops.toml"


def test_replay_cli_equals_live_feeding_with_other_batching(log, tmp_path, capsys):
    path, cfg = log
    assert main(["replay", str(path), "--config", str(cfg), "--save", str(tmp_path / "r.rrd"),
                 "--json", str(tmp_path / "r.json")]) == 0
    rec = read_recording(tmp_path / "r.rrd")["L1"]
    js = json.loads((tmp_path / "r.json").read_text())
    assert [w["window"] for w in rec] == [0, 1, 2, 3, 4, 5] and js["loops"][0]["windows"] == rec
    assert js["replay"]["messages"] == 28 and js["stats"]["samples_in"] == 1400
    # live: one-sample messages, interleaved, on the worker thread
    live = StreamRunner(load_config(cfg))
    sig = _signals()
    for k in range(700):
        for topic in (U, Y):
            live.feed(topic, encode_samples(sig[topic][0][k:k + 1], sig[topic][1][k:k + 1]))
    assert live.close().windows["L1"] == rec
    out = capsys.readouterr().out
    assert out.splitlines()[1].startswith("L1") and "windows 6 (6 assessed" in out


def test_a_cut_log_is_replayed_up_to_the_cut_and_says_so(log, tmp_path):
    path, cfg = log
    write_signals(path, _signals(), batch_size=50, chunk_size=2048)   # several chunks, so a cut keeps some
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    runner = StreamRunner(replay_config(load_config(cfg)))
    rep = replay_to_pipeline(cut, runner.feed)
    res = runner.close()
    assert rep.read.stopped_early and rep.read.error
    assert 0 < rep.messages < 28 and res.stats["samples_in"] == 50 * rep.messages


def test_replay_config_never_skips_a_window():
    cfg = replay_config(load_config(TOML.replace('backlog = "keep_all"', 'backlog = "coalesce"')))
    assert cfg.defaults.backlog == "keep_all" and {u.backlog for u in cfg.units} == {"keep_all"}


@pytest.mark.slow
def test_replay_publish_puts_every_message_on_zenoh(log, tmp_path):
    path, _ = log
    port = free_port()
    rec = spawn(["cpa_stream.cli.main", "record", "--out", str(tmp_path / "copy.mcap"), "-l", f"tcp/127.0.0.1:{port}",
                 "--max-messages", "28", "--duration", "600", "--json", "-"])
    rec.wait_for("cpa-stream record: recording", timeout=START_S)
    # replay waits (on the publishers' matching status) for the recorder's subscriber: its own start is the slow part
    pub = spawn(["cpa_stream.cli.main", "replay", str(path), "--publish", "--speed", "0", "--wait-subscribers", "120",
                 "-e", f"tcp/127.0.0.1:{port}", "-l", "tcp/127.0.0.1:0", "--json", "-"])
    prc, pout, perr = pub.finish(timeout=START_S + 120)
    rrc, rout, rerr = rec.finish(timeout=120)
    assert (prc, rrc) == (0, 0), perr + rerr
    assert json.loads(pout)["messages"] == 28 == json.loads(rout)["messages"]


def test_replay_says_what_it_wrote_and_counts_unknown_topics_apart_from_messages(log, tmp_path, capsys, monkeypatch):
    path, cfg = log
    monkeypatch.chdir(tmp_path)
    text = TOML.replace(f'u = "{U}"\n', "")                     # the u topic is now unknown to the config
    (tmp_path / "y_only.toml").write_text(text)
    assert main(["replay", str(path), "--config", str(tmp_path / "y_only.toml")]) == 0
    out = capsys.readouterr()
    said = out.out + out.err
    assert "recording written to replay.rrd" in said and (tmp_path / "replay.rrd").exists()
    assert "unknown topics 1 (14 messages)" in said
