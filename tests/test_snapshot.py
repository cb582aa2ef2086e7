"""``cpa-stream snapshot``: a recording's layout read back, its tabs named, the pictures drawn in a real browser."""
from __future__ import annotations

from pathlib import Path

import pytest
from test_viewer_browser import ALARM, LOOPS, _top, browser, write_recording  # noqa: F401  (the browser fixture)

from cpa_stream.cli.main import main
from cpa_stream.cli.snapshot import parse_tab
from recorders.blueprints import SUMMARY, VERDICT_COLOURS
from replay.viewer_snapshot import recording_layout, tab_file_name


@pytest.fixture(scope="module")
def rrd(tmp_path_factory):
    path = tmp_path_factory.mktemp("snap") / "two.rrd"
    write_recording(path)
    return path


def test_the_layout_is_read_back_from_the_recording(rrd):
    lay = recording_layout(rrd)
    assert lay.application_id == "cpa-viewer-test" and lay.loops == tuple(LOOPS) and lay.alarm_xi == ALARM
    assert lay.signals["FIC101"] == {"y", "r", "u"} and "rd" in lay.signals["TIC205"]   # ε–dither data: dithered
    assert lay.mismatch_pairs == () and lay.validation_methods == ()
    tabs = lay.blueprint("TIC205").root_container.contents[0]
    assert [t.name for t in tabs.contents] == ["plant summary", *LOOPS] and tabs.active_tab == 2
    panel = lay.blueprint("TIC205", "wall_time").time_panel
    assert str(panel.timeline) == "wall_time"


def test_a_loop_recording_says_its_own_layout(tmp_path):
    """``open_loop_sink`` writes its blueprint arguments (``layout``): the configured roles, not only the tapped ones."""
    from recorders.rerun_sink import RecordingTarget, open_loop_sink

    path = tmp_path / "own.rrd"
    sink = open_loop_sink(RecordingTarget(save=str(path)), "cpa-own", ["B1", "A2"], alarm_xi=3.0,
                          signals={"B1": {"y", "u"}, "A2": {"y", "u", "rd", "eps"}})
    sink.close()                                            # no window, no signal logged
    lay = recording_layout(path)
    assert (lay.loops, lay.alarm_xi) == (("B1", "A2"), 3.0)
    assert lay.signals == {"B1": {"y", "u"}, "A2": {"y", "u", "rd", "eps"}}


def test_the_ranked_bars_have_no_legend_of_entity_paths(rrd):
    """Rerun 0.41 names a bar chart's series by its entity path (``/summary/xi_ranked/TIC205``): legend off,
    the title names the verdict colours instead."""
    summary = recording_layout(rrd).blueprint().root_container.contents[0].contents[0]
    bars = next(v for v in summary.contents[1].contents if getattr(v, "origin", None) == SUMMARY["xi_ranked"])
    assert "red poor, orange marginal, purple slow, green ok" in bars.name
    assert bars.properties["PlotLegend"].visible.as_arrow_array().to_pylist() == [False]


def test_tab_names_become_file_names():
    assert tab_file_name("gap: before / after") == "gap-before-after" and tab_file_name("θ̂ y1←u2") == "theta-y1-u2"
    assert parse_tab("plant summary=te.png", "rec", Path("out")) == ("plant summary", Path("out/te.png"))
    assert parse_tab("FIC101", "rec", Path("out")) == ("FIC101", Path("out/rec-fic101.png"))


def test_bad_snapshot_requests_are_one_line_errors(rrd, tmp_path, capsys, monkeypatch):
    assert main(["snapshot", str(rrd), "--tab", "TIC999"]) == 2
    assert "--tab: expected one of plant summary, FIC101, TIC205; got 'TIC999'" in capsys.readouterr().err
    assert main(["snapshot", str(tmp_path / "none.rrd")]) == 2
    assert "no such recording" in capsys.readouterr().err
    assert main(["snapshot", str(rrd), "--size", "big"]) == 2
    assert "--size: expected WIDTHxHEIGHT in pixels, got 'big'" in capsys.readouterr().err
    assert main(["snapshot", str(rrd), "--timeline", "wall_time"]) == 2
    assert "--timeline: name the tab(s) to draw on it with --tab" in capsys.readouterr().err
    monkeypatch.setenv("PATH", str(tmp_path))             # no chromium, no node on this PATH
    assert main(["snapshot", str(rrd), "--out-dir", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "no browser to draw with (no chromium)" in err and "--install-browser" in err


@pytest.mark.slow   # a Rerun server and a headless browser
def test_snapshot_draws_the_summary_in_a_real_browser(rrd, tmp_path, browser, capsys):
    import viewer_helpers as vh

    assert main(["snapshot", str(rrd), "--tab", "plant summary=summary.png", "--out-dir", str(tmp_path),
                 "--timeout", "400"]) == 0
    assert "plant summary -> " in capsys.readouterr().err
    rgb = vh.load_rgb(tmp_path / "summary.png")
    bars = vh.region(rgb, 0.6, 1.0, 0.08, 0.32)
    poor, ok = vh.tint_mask(bars, VERDICT_COLOURS["poor"]), vh.tint_mask(bars, VERDICT_COLOURS["ok"])
    pink = vh.colour_mask(bars, (246, 210, 210), 8)                 # the alarm shade
    assert poor.sum() > 2000 and ok.sum() > 1000 and pink.sum() > 2000, (poor.sum(), ok.sum(), pink.sum())
    assert _top(poor) < _top(pink) < _top(ok), "the poor bar should rise above the alarm shade, the ok bar stay in it"
