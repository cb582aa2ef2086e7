"""What a recording holds for the viewer, read back through Rerun's own reader (``rerun.chunk.RrdReader``).

Timelines (plant time as a duration, wall-clock where given), events at their plant time, the
layout per loop (no dither views on a loop without dither), one window drawn as a point with its
interval, the plant summary's named bars, and the mismatch tabs. What a user *sees* of the same
recordings is checked in headless Chromium in ``tests/test_viewer_browser.py``.
"""
from __future__ import annotations

import textwrap

import numpy as np
import pytest
import rerun.blueprint as rrb
from rerun.chunk import RrdReader

from cpa_stream.config import load_config
from cpa_stream.stream.runner import StreamRunner
from recorders.blueprints import SUMMARY, VERDICT_COLOURS, loop_tab, make_blueprint
from recorders.rerun_sink import RecordingTarget, RerunSink, open_loop_sink, open_recording
from recorders.timelines import PLANT_TIME, WALL_TIME

ALARM = 2.0


def _window(k: int, xi: float, **kw) -> dict:
    return {"start_s": 300.0 * k, "end_s": 300.0 * k + 599, "n": 600, "stationary": True, "order": 4,
            "harris": {"xi": xi, "eta": 1 / xi, "bias": 0.0, "se": 0.1, "ci": {"bc_percentile": [xi - 0.3, xi + 0.5]}},
            "settling_time": {"value": 9, "bias": 0, "se": 1, "ci": {"bc_percentile": [6, 14]}}, **kw}


def rows(path, entity: str, *, static: bool = False) -> list[dict]:
    """The rows of ``entity`` on some timeline (``static``: the timeless ones): timelines and components."""
    out = []
    for chunk in RrdReader(str(path)).stream().to_chunks():
        if str(chunk.entity_path).strip("/") == entity and chunk.is_static == static:
            out += chunk.to_record_batch().to_pylist()
    return out


def entities(path) -> set[str]:
    return {str(c.entity_path).strip("/") for c in RrdReader(str(path)).stream().to_chunks()}


def _seconds(td) -> float:
    return td.total_seconds()


def _views(container) -> list:
    """Every view under a blueprint container (depth first)."""
    out = []
    for c in container.contents:
        out += _views(c) if isinstance(c, rrb.Container) else [c]
    return out


# --------------------------------------------------------------------------- timelines
def test_plant_time_is_a_duration_and_wall_clock_a_second_timeline(tmp_path):
    path = tmp_path / "t.rrd"
    sink = RerunSink(open_recording(RecordingTarget(save=str(path)), "t"), alarm_xi=ALARM)
    wall = [1_767_225_600_000_000_000 + k * 300_000_000_000 for k in range(3)]   # 2026-01-01, 5 min apart
    sink.log_windows("L", [_window(k, 1.5) for k in range(3)], wall_times_ns=wall)
    sink.log_signal("L", "y", np.arange(10.0), np.ones(10))
    sink.close()
    xi = rows(path, "loops/L/harris/xi")
    assert [_seconds(r[PLANT_TIME]) for r in xi] == [599.0, 899.0, 1199.0]      # durations, not 1970 dates
    assert [int(r[WALL_TIME].value) for r in xi] == wall
    sig = rows(path, "loops/L/signals/y")
    assert _seconds(sig[-1][PLANT_TIME]) == 9.0 and WALL_TIME not in sig[0]     # no wall clock where none was given


# --------------------------------------------------------------------------- events
def test_window_flags_are_events_at_the_window_end(tmp_path):
    path = tmp_path / "f.rrd"
    sink = RerunSink(open_recording(RecordingTarget(save=str(path)), "t"))
    wins = [_window(0, 1.4), _window(1, 1.6, flags=["non-stationary window (ADF p=0.4, KPSS p=0.01)",
                                                     "12 of 200 replicate fits unstable; left out"])]
    sink.log_windows("L", wins)
    sink.close()
    ev = rows(path, "events")
    assert [(r["window"], _seconds(r[PLANT_TIME])) for r in ev] == [(1, 899.0), (1, 899.0)]
    assert ev[0]["TextLog:text"] == ["[L] window 1: non-stationary window (ADF p=0.4, KPSS p=0.01)"]
    assert ev[1]["TextLog:level"] == ["WARN"]


def test_flag_lines_are_capped_with_one_line_saying_so(tmp_path):
    path = tmp_path / "cap.rrd"
    sink = RerunSink(open_recording(RecordingTarget(save=str(path)), "t"), max_flag_events=3)
    sink.log_windows("L", [_window(k, 1.5, flags=["differenced once before assessment"]) for k in range(5)])
    sink.close()
    texts = [r["TextLog:text"][0] for r in rows(path, "events")]
    assert len(texts) == 4 and texts[-1].startswith("more than 3 window flags")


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


def test_pipeline_events_carry_plant_time_and_never_a_stale_window(tmp_path):
    """Events of the live runner (unknown topics, incomplete windows) sit on the timeline the event view uses."""
    from cpa_stream.payload import encode_samples

    path = tmp_path / "e.rrd"
    sink = RerunSink(open_recording(RecordingTarget(save=str(path)), "t"))
    runner = StreamRunner(CFG, sink=sink, mode="inline")
    q = np.zeros(300, dtype=np.int64)
    q[120] = 1
    runner.feed("plant/a/L1/y", encode_samples(np.arange(300.0), np.random.default_rng(0).standard_normal(300), q))
    runner.feed("plant/b/unknown", b'{"t":0,"v":1}')
    res = runner.close()
    ev = rows(path, "events")
    assert ev and all(PLANT_TIME in r and r[PLANT_TIME] is not None for r in ev)
    text = {r["TextLog:text"][0]: r for r in ev}
    unknown = next(r for t, r in text.items() if t.startswith("unknown_topic"))
    assert unknown.get("window") is None                      # not the index of the last window logged
    incomplete = [r for t, r in text.items() if t.startswith("incomplete_window")]
    ends = {w["window"]: w["end_s"] for w in res.windows["L1"]}
    assert incomplete and {_seconds(r[PLANT_TIME]) for r in incomplete} == {ends[1], ends[2]}   # at the windows' ends


# --------------------------------------------------------------------------- layout
def test_loop_without_dither_has_no_dither_views_and_says_so():
    plain = _views(loop_tab("L", dither=False))
    names = [v.name for v in plain]
    assert not any("cross-correlation" in str(n) for n in names)
    assert any("no dither on this loop" in str(n) for n in names)
    assert any("cross-correlation" in str(v.name) for v in _views(loop_tab("L", dither=True)))
    bp = make_blueprint(["A", "B"], signals={"A": {"y", "u"}, "B": {"y", "u", "rd", "eps"}})
    tabs = bp.root_container.contents[0].contents
    corr = {t.name: any("cross-correlation" in str(v.name) for v in _views(t)) for t in tabs[1:]}
    assert corr == {"A": False, "B": True}
    pv_only = _views(make_blueprint(["P"], signals={"P": {"y"}}).root_container.contents[0].contents[1])
    signal_views = [str(v.name) for v in pv_only if str(v.name).startswith(("process", "controller"))]
    assert signal_views == ["process: PV (blue), SP (grey), prediction ŷ (green) — no OP or dither on this loop"]


def test_one_window_is_a_point_with_its_interval_spanning_the_window(tmp_path):
    path = tmp_path / "one.rrd"
    sink = RerunSink(open_recording(RecordingTarget(save=str(path)), "t"))
    sink.log_windows("L", [_window(0, 3.0)])
    sink.close()
    band = rows(path, "loops/L/harris/xi/band")
    assert [_seconds(r[PLANT_TIME]) for r in band] == [0.0, 599.0]          # the window's data, start to end
    for r in band:   # centre ± σ is exactly the interval [2.7, 3.5]
        mid, var = r["Measurements:values"][0], r["Measurements:variances"][0]
        np.testing.assert_allclose([mid - var ** 0.5, mid + var ** 0.5], [2.7, 3.5])
    xi = rows(path, "loops/L/harris/xi")     # the point at the end, and the value across the window from its start
    assert sorted((_seconds(r[PLANT_TIME]), r.get("window")) for r in xi) == [(0.0, None), (599.0, 0)]
    from replay.rrd import read_scalars

    assert read_scalars(path, "loops/L/harris/xi")[1].tolist() == [3.0]   # by window index: one window
    # every index has a point visualiser besides its line (one window still shows), its band a shaded Measurements
    kinds = {p: [type(x).__name__ for x in (v if isinstance(v, list) else [v])]
             for view in _views(loop_tab("L")) for p, v in (getattr(view, "visualizer_overrides", None) or {}).items()}
    for ent in ("harris/xi", "harris/eta", "settling_time", "order", "stationary"):
        assert kinds[f"loops/L/{ent}"] == ["SeriesLines", "SeriesPoints"], ent
    assert kinds["loops/L/harris/xi/band"] == ["Measurements"]


# --------------------------------------------------------------------------- summary
def test_summary_bars_are_named_by_loop_coloured_by_verdict_over_an_alarm_bar(tmp_path):
    path = tmp_path / "s.rrd"
    sink = open_loop_sink(RecordingTarget(save=str(path)), "t", ["good", "bad", "edge"], alarm_xi=ALARM)
    latest = {"good": _window(0, 1.2), "bad": _window(0, 4.0), "edge": _window(0, 2.1)}
    for lp, w in latest.items():
        sink.log_windows(lp, [w])
    sent = []
    sink.rec.send_blueprint = lambda bp, **kw: sent.append(bp)     # what the viewer would be told to open
    sink.log_summary(latest, reopen=True)
    sink.close()
    ents = entities(path)
    assert {f"{SUMMARY['xi_ranked']}/{lp}" for lp in latest} | {f"{SUMMARY['xi_ranked']}/alarm"} <= ents
    bad = rows(path, f"{SUMMARY['xi_ranked']}/bad")[0]
    assert bad["BarChart:abscissa"] is not None
    colour = bad["BarChart:color"][0]
    assert colour >> 8 == (VERDICT_COLOURS["poor"][0] << 16 | VERDICT_COLOURS["poor"][1] << 8 | VERDICT_COLOURS["poor"][2])
    alarm = rows(path, f"{SUMMARY['xi_ranked']}/alarm")[0]
    assert alarm["BarChart:values"] is not None
    assert len(sent) == 1
    tabs = sent[0].root_container.contents[0]
    assert tabs.active_tab == 2       # tabs: plant summary, good, bad, edge: the worst loop's tab


# --------------------------------------------------------------------------- mismatch
@pytest.fixture(scope="module")
def mismatch_rrd(tmp_path_factory):
    """``cpa-stream simulate`` + ``cpa-stream mismatch --save`` on the SISO example, as a user types them."""
    from pathlib import Path

    from cpa_stream.cli.main import main

    ex = Path(__file__).resolve().parents[1] / "examples"
    work = tmp_path_factory.mktemp("mismatch")
    mcap, out = work / "siso.mcap", work / "mismatch.rrd"
    assert main(["simulate", "--model", str(ex / "siso_imc_model.toml"), "--plant", str(ex / "siso_imc_plant.toml"),
                 "--duration", "3000", "--seed", "4", "--mcap", str(mcap)]) == 0
    assert main(["mismatch", "--model", str(ex / "siso_imc_model.toml"), "--data", str(mcap), "--seed", "1",
                 "--reps", "99", "--save", str(out)]) == 0
    return out


def test_mismatch_tabs_draw_on_one_timeline_with_findings_as_markdown(mismatch_rrd):
    ents = entities(mismatch_rrd)
    assert {"mismatch/y__u/bars/theta", "mismatch/y__u/bars/theta_significant", "mismatch/y__u/bars/band_high",
            "mismatch/findings", "mismatch/iterations/y", "mismatch/gap/y/eps_before"} <= ents
    for ent in ("mismatch/y__u/bars/theta", "mismatch/iterations/y", "mismatch/findings"):   # drawn on any timeline
        assert rows(mismatch_rrd, ent, static=True) and not rows(mismatch_rrd, ent), f"{ent} is not static"
    var = rows(mismatch_rrd, "mismatch/iterations/y", static=True)[0]
    assert var["BarChart:values"] is not None
    md = rows(mismatch_rrd, "mismatch/findings", static=True)[0]
    text = md["TextDocument:text"][0]
    assert md["TextDocument:media_type"] == ["text/markdown"]
    assert "| pair | status |" in text and "\\u2190" not in text and not text.lstrip().startswith("{")
    assert "\\u2190" not in rows(mismatch_rrd, "mismatch/result", static=True)[0]["TextDocument:text"][0]
    assert make_blueprint([], mismatch_pairs=[("y", "u")]).time_panel.timeline == PLANT_TIME
