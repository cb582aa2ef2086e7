"""``cpa-stream demo`` end to end: simulated plant → embedded loopback Zenoh → pipeline → demo.rrd."""
from __future__ import annotations

import json

import pytest
from helpers_zenoh import START_S, spawn

from replay.rrd import read_recording, read_scalars
from cpa_stream.cli.demo import DEMO_LOOPS, demo_config, demo_signals
from cpa_stream.cli.main import main


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("demo")
    proc = spawn(["cpa_stream.cli.main", "demo", "--duration", "1000", "--reps", "49", "--out", str(tmp / "d.rrd"),
                  "--json", str(tmp / "d.json")], cwd=tmp)
    rc, out, err = proc.finish(timeout=START_S + 240)
    assert rc == 0, err
    return tmp, out, err, json.loads((tmp / "d.json").read_text())


@pytest.mark.slow
def test_demo_writes_a_readable_recording_with_every_loop(demo):
    tmp, out, _, js = demo
    rec = read_recording(tmp / "d.rrd")
    assert set(rec) == {lp.name for lp in DEMO_LOOPS}
    # 1000 samples, window 500, hop 250: windows at 0, 250, 500
    assert all([w["window"] for w in rec[k]] == [0, 1, 2] for k in rec)
    assert rec == {lp["loop"]: lp["windows"] for lp in js["loops"]}
    idx, xi = read_scalars(tmp / "d.rrd", "loops/oscillating/harris/xi")
    assert idx.tolist() == [0, 1, 2] and xi.tolist() == [w["harris"]["xi"] for w in rec["oscillating"]]


@pytest.mark.slow
def test_every_sample_crossed_zenoh(demo):
    _, _, err, js = demo
    z = js["zenoh"]
    assert z["endpoint"].startswith("tcp/127.0.0.1:") and z["published"] == z["received"] > 0
    n_topics = sum(len(lp.signals) for lp in DEMO_LOOPS)
    assert js["stats"]["samples_in"] == 1000 * n_topics
    assert f"{z['published']} messages published on {z['endpoint']}, {z['received']} received over Zenoh" in err


@pytest.mark.slow
def test_summary_table_separates_the_detuned_loop(demo):
    _, out, _, js = demo
    rows = {r["loop"]: r for r in js["summary"]}
    assert rows["oscillating"]["xi"] > rows["tuned"]["xi"] and rows["oscillating"]["xi"] > rows["harris"]["xi"]
    lo, hi = rows["harris"]["xi_ci"]
    assert 1.0 <= lo < hi
    for name, r in rows.items():
        assert r["windows"] == r["assessed"] == 3
        line = next(ln for ln in out.splitlines() if ln.startswith(name + " "))
        assert f"{r['xi']:.3f}" in line and r["verdict"] in line


@pytest.mark.slow
def test_xcorr_view_has_content_for_the_dithered_loop(demo):
    tmp, *_ = demo
    from rerun.chunk import RrdReader

    paths = {str(c.entity_path).strip("/") for c in RrdReader(str(tmp / "d.rrd")).stream().to_chunks()}
    assert "loops/oscillating/xcorr/eps__rd" in paths and "loops/oscillating/xcorr/eps__rd/band_high" in paths
    assert {"loops/tuned/signals/y", "loops/oscillating/signals/eps"} <= paths
    assert not any(p.startswith("loops/tuned/xcorr") for p in paths)


def test_demo_config_and_signals_agree():
    cfg = demo_config(reps=40, seed=3)
    sig = demo_signals(600.0, seed=3)
    assert sorted(t for u in cfg.loops for t in u.signals.values()) == sorted(sig)
    assert all(len(t) == 600 for t, _ in sig.values())
    assert {u.backlog for u in cfg.loops} == {"keep_all"}


@pytest.mark.parametrize("argv, match", [
    (["--duration", "100"], r"--duration: expected >= 600 plant seconds .* got 100"),
    (["--speed", "-1"], r"--speed: expected >= 0 .* got -1"),
    (["--reps", "3"], r"--reps: expected >= 10 bootstrap replicates, got 3"),
])
def test_bad_options_are_refused_with_the_reason(argv, match, capsys):
    from cpa_stream.cli import demo as demo_cli
    from cpa_stream.cli.main import build_parser
    from cpa_stream.errors import InvalidParameterError

    with pytest.raises(InvalidParameterError, match=match):
        demo_cli.run(build_parser().parse_args(["demo", *argv]))
    assert main(["demo", *argv]) == 2 and "error: --" in capsys.readouterr().err


@pytest.mark.slow
def test_demo_recording_ranks_the_loops_and_draws_the_alarm_line(demo):
    """The blueprint opens on the plant summary: the runner must write it, and the alarm line per loop."""
    tmp, *_ = demo
    from recorders.blueprints import SUMMARY

    from replay.rrd import read_scalars

    _, assessed = read_scalars(tmp / "d.rrd", SUMMARY["assessed"])
    assert assessed.size >= 1 and assessed[-1] == 3.0
    _, alarm = read_scalars(tmp / "d.rrd", "loops/oscillating/harris/xi/alarm")
    assert alarm.size > 0 and set(alarm.tolist()) == {2.0}
