"""What a user sees: a recording served by Rerun's own web viewer, opened in headless Chromium.

The recording is written with the real sink and blueprint (two loops, one above the
alarm threshold, signals, ε–dither correlations with their band, events, the plant
summary). The browser test asserts that each view of the loop tab is *drawn*: the
colours of its series sit where the blueprint puts that view, with the shape they
must have (the alarm threshold is a horizontal line across the index plot, the
correlation bars stand over their grey band), and that it is neither blank nor the
loading/welcome screen. A second test photographs what issue 18 asked of the viewer (one window,
no dither, the event log, the summary bars, the mismatch tabs). The browser is
installed by the session fixture when missing; the tests skip, with the reason,
only where it cannot be installed. Both are ``slow``.
"""
from __future__ import annotations

import math
import time

import numpy as np
import pytest

import viewer_helpers as vh
from cpa_stream.errors import ConfigError
from recorders.blueprints import (
    CYCLE, PALETTE, SUMMARY, log_summary, log_xcorr_envelope, make_blueprint, rank_loops,
    ranking_markdown,
)
from recorders.rerun_sink import RerunSink

ALARM = 2.0
LOOPS = ["FIC101", "TIC205"]


def _window(k: int, xi: float) -> dict:
    x = xi * (1 + 0.04 * math.sin(k))
    return {"start_s": 300.0 * k, "end_s": 300.0 * k + 599, "n": 600, "stationary": k != 3, "order": 4 + k % 3,
            "harris": {"xi": x, "eta": 1 / x, "bias": 0.01, "se": 0.1,
                       "ci": {"bc_percentile": [max(1.0, x - 0.4), x + 0.5]}},
            "settling_time": {"value": 8 + k % 4, "bias": 0, "se": 1, "ci": {"bc_percentile": [5, 14]}}}


def write_recording(path, *, active_tab: str | None = "TIC205") -> dict[str, list[dict]]:
    """Two loops as the pipeline's sink writes them; returns the window records."""
    import rerun as rr

    rec = rr.RecordingStream("cpa-viewer-test", recording_id="viewer-test")
    rec.set_log_time_enabled(False)
    rec.save(str(path), default_blueprint=make_blueprint(LOOPS, alarm_xi=ALARM, active_tab=active_tab))
    sink = RerunSink(rec, alarm_xi=ALARM)
    wins = {"FIC101": [_window(k, 1.3) for k in range(8)], "TIC205": [_window(k, 3.4) for k in range(8)]}
    rng = np.random.default_rng(0)
    t = np.arange(0.0, 2700.0)
    for loop, ws in wins.items():
        sink.log_windows(loop, ws)
        y = np.cumsum(rng.standard_normal(t.size)) * 0.05
        sink.log_signal(loop, "y", t, 50 + y)
        sink.log_signal(loop, "r", t, np.full(t.size, 50.0))
        sink.log_signal(loop, "u", t, 20 - 3 * y)
    r = np.array([0.02, -0.05, 0.45, 0.30, 0.12, -0.04, 0.03, 0.01, -0.02, 0.02, 0.0])
    log_xcorr_envelope(rec, "TIC205", "eps", "rd", r, band=0.09, index=7, plant_time_s=2699.0)
    sink.log_event("TIC205 window 3: not stationary (ADF/KPSS)", level="warning", window=3, plant_time_s=1499.0)
    log_summary(rec, {lp: ws[-1] for lp, ws in wins.items()}, alarm_xi=ALARM, window=7, plant_time_s=2699.0)
    sink.close()
    return wins


# --------------------------------------------------------------------------- browser
@pytest.fixture(scope="session")
def browser():
    t0 = time.monotonic()
    setup, why = vh.ensure_browser(timeout_s=600)
    if setup is None:
        pytest.skip(f"headless Chromium unavailable: {why}")
    print(f"\nbrowser ready in {time.monotonic() - t0:.1f} s (chromium {setup.chromium})")
    return setup


def _present(rgb: np.ndarray, colour, box, *, tol: int = 20, min_px: int = 40) -> np.ndarray:
    """Mask of ``colour`` inside ``box`` (fractions x0, x1, y0, y1); asserts enough pixels are there."""
    sub = vh.region(rgb, *box)
    mask = vh.colour_mask(sub, colour, tol)
    assert mask.sum() >= min_px, f"colour {colour} has {mask.sum()} px in region {box}; expected ≥ {min_px}"
    return mask


def _longest_run(flags: np.ndarray) -> tuple[int, int]:
    """``(start, length)`` of the longest run of True (separator lines are 1–2 rows, the envelope many)."""
    best, start = (0, 0), None
    for i, f in enumerate([*flags, False]):
        if f and start is None:
            start = i
        elif not f and start is not None:
            best, start = max(best, (start, i - start), key=lambda r: r[1]), None
    return best


def _loop_tab_drawn(rgb: np.ndarray) -> bool:
    return vh.colour_mask(vh.region(rgb, 0, 0.66, 0.05, 0.45), PALETTE["alarm"], 20).sum() > 100


@pytest.mark.slow   # a Rerun server and a headless browser
def test_loop_tab_is_drawn_in_a_real_browser(tmp_path, browser):
    rrd = tmp_path / "viewer.rrd"
    write_recording(rrd)
    t0 = time.monotonic()
    with vh.ServedRecording(rrd, log_path=tmp_path / "rerun.log") as srv, \
            vh.ViewerPage(browser, srv.viewer_url, width=1400, height=900) as page:
        shot = page.shot_until(tmp_path / "loop.png", _loop_tab_drawn, timeout_s=150)
    print(f"viewer drawn after {time.monotonic() - t0:.1f} s (stable={shot.stable})")
    assert shot.stable, "the page never showed two identical consecutive frames"
    rgb = vh.load_rgb(shot.png)
    w = rgb.shape[1]
    assert vh.distinct_colours(rgb) > 200, "blank or loading screen"
    # top row, left: ξ (blue) with its band (light blue) and the alarm threshold as a horizontal red line
    xi_box = (0.0, 0.66, 0.05, 0.45)
    alarm = _present(rgb, PALETTE["alarm"], xi_box, min_px=150)
    per_row = alarm.sum(axis=1)          # the legend's red dot aside, one long horizontal run
    line_y = int(per_row.argmax())
    assert per_row[line_y - 2:line_y + 3].sum() > 0.3 * w, f"alarm is no horizontal line: {per_row.max()} px"
    xi = _present(rgb, PALETTE["index"], xi_box, tol=55, min_px=150)   # lines are drawn translucent
    xi_rows = np.nonzero(xi.sum(axis=1) > 20)[0]   # rows where the ξ line runs (not the legend's dot)
    assert xi_rows.size and np.median(xi_rows) < line_y, "ξ of the bad loop (3.4) should be drawn above alarm 2"
    _present(rgb, PALETTE["band"], xi_box, min_px=100)
    # top row, right: η in green, never in the ξ plot
    _present(rgb, PALETTE["eta"], (0.66, 1.0, 0.05, 0.45), min_px=100)
    # middle row: settling time (purple), order (brown), stationarity (cyan)
    _present(rgb, PALETTE["settling"], (0.0, 0.5, 0.4, 0.65), min_px=100)
    _present(rgb, PALETTE["order"], (0.45, 0.78, 0.4, 0.65), min_px=50)
    _present(rgb, PALETTE["stationary"], (0.72, 1.0, 0.4, 0.65), min_px=50)
    # bottom row: PV (blue) and SP (grey); OP (orange); correlation bars over their grey band
    _present(rgb, PALETTE["pv"], (0.0, 0.34, 0.6, 0.86), min_px=100)
    _present(rgb, PALETTE["op"], (0.33, 0.67, 0.6, 0.86), min_px=100)
    corr = vh.region(rgb, 0.66, 1.0, 0.6, 0.86)          # bar fills are translucent: match blends
    bars, band = vh.tint_mask(corr, PALETTE["xcorr"]), vh.tint_mask(corr, PALETTE["xcorr_band"])
    assert bars.sum() > 300 and band.sum() > 1000, f"correlation bars {bars.sum()} px, band {band.sum()} px"
    band_top, band_height = _longest_run(band.sum(axis=1) > 0.4 * band.shape[1])   # the envelope spans every lag
    bar_rows = np.nonzero(bars.sum(axis=1) > 5)[0]
    assert band_height > 10 and bar_rows.size, f"envelope {band_height} rows high, bars in {bar_rows.size} rows"
    assert bar_rows.min() < band_top - 5, "significant lags should rise above the ±band"


def _top(mask: np.ndarray, min_px: int = 20) -> int:
    """First row where ``mask`` has at least ``min_px`` pixels (a bar's top; a legend dot is narrower)."""
    rows = np.nonzero(mask.sum(axis=1) >= min_px)[0]
    assert rows.size, "nothing of that colour wide enough to be a bar"
    return int(rows[0])


def _shade(colour, alpha: float = 0.2) -> tuple[int, int, int]:
    """``colour`` at ``alpha`` over the white background: how Rerun fills a ``Measurements`` band."""
    return tuple(int(round(255 + alpha * (c - 255))) for c in colour)


def _photograph(page, tmp_path, rrd, png: str, *, app_id: str | None = None, blueprint=None, ready=None):
    """Serve ``rrd`` (with ``blueprint`` as an .rbl when given, else the recording's own) and take a still frame."""
    paths = [rrd]
    if blueprint is not None:
        rbl = tmp_path / f"{png}.rbl"
        blueprint.save(app_id, str(rbl))
        paths.append(rbl)
    with vh.ServedRecording(*paths, log_path=tmp_path / f"{png}.log") as srv:
        page.goto(srv.viewer_url)
        shot = page.shot_until(tmp_path / png, ready or (lambda rgb: vh.distinct_colours(rgb) > 200), timeout_s=180)
    assert shot.stable, f"{png}: the page never showed two identical consecutive frames"
    return vh.load_rgb(shot.png)


@pytest.mark.slow
def test_what_a_plant_engineer_sees_in_a_real_browser(tmp_path, browser):
    """Issue 18's viewer items, in Rerun's web viewer: one recording each, as the commands write them.

    * ``assess FILE --save`` on one TE window: opens on the (worst) loop's tab, ξ drawn across the
      window with its shaded interval, no correlation view on a loop without dither, the window's
      flags in the event log;
    * (the plant summary, ranked bars coloured by verdict over the pink alarm shade, is drawn by
      ``cpa-stream snapshot`` in ``test_snapshot.py``);
    * ``mismatch --save``: the before/after tab draws on the timeline the recording opens on
      (ε before and after, ε variance per round as bars) and the findings as a Markdown table;
    * (``cpa-stream area`` 's recording of one plant area opens on that area's worst loop: its blueprint's
      active tab is checked through Rerun's reader in ``test_area_layouts.py``).
    """
    from pathlib import Path

    from cpa_stream.cli.main import main

    root = Path(__file__).resolve().parents[1]
    te = tmp_path / "te1.rrd"
    assert main(["assess", str(root / "tests/data/tennessee-eastman/d14_te.dat"), "--column", "9", "--ts", "180",
                 "--delay", "2", "--rows", "161:960", "--reps", "99", "--seed", "1", "--loop", "TI-reactor-T",
                 "--save", str(te), "--quiet"]) == 0
    ex, mcap, mm = root / "examples", tmp_path / "siso.mcap", tmp_path / "mismatch.rrd"
    assert main(["simulate", "--model", str(ex / "siso_imc_model.toml"), "--plant", str(ex / "siso_imc_plant.toml"),
                 "--duration", "3000", "--seed", "4", "--mcap", str(mcap)]) == 0
    assert main(["mismatch", "--model", str(ex / "siso_imc_model.toml"), "--data", str(mcap), "--seed", "1",
                 "--reps", "99", "--save", str(mm)]) == 0
    shade = _shade(PALETTE["band"])
    with vh.ViewerPage(browser, width=1400, height=900) as page:
        # 1. one window, no dither: the recording's own blueprint, re-sent to open on the worst loop
        rgb = _photograph(page, tmp_path, te, "one-window.png",
                          ready=lambda im: vh.colour_mask(vh.region(im, 0, 0.66, 0.1, 0.37), shade, 8).sum() > 5000)
        xi_box = (0.0, 0.66, 0.1, 0.37)
        band = vh.colour_mask(vh.region(rgb, *xi_box), shade, 8)
        assert band.sum() > 0.2 * band.size, f"the interval is no shaded band: {band.sum()} of {band.size} px"
        line = vh.colour_mask(vh.region(rgb, *xi_box), PALETTE["index"], 55).sum(axis=1)   # lines are drawn translucent
        assert line.max() > 0.5 * band.shape[1], f"ξ is not drawn across its window: longest row {line.max()} px"
        corr = vh.tint_mask(vh.region(rgb, 0.5, 1.0, 0.62, 0.8), PALETTE["xcorr_band"]).sum()
        assert corr < 500, f"a correlation band is drawn on a loop without dither ({corr} px)"
        warn = vh.region(rgb, 0.0, 0.6, 0.85, 0.96).reshape(-1, 3).astype(int)
        n_warn = int(((warn[:, 0] > 200) & (warn[:, 1] > 90) & (warn[:, 1] < 175) & (warn[:, 2] < 100)).sum())
        assert n_warn > 120, f"the window's two flags are not in the event log ({n_warn} WARN px)"
        # 2. mismatch: the before/after tab on the recording's timeline, findings as a table
        rgb = _photograph(page, tmp_path, mm, "gap.png", app_id="cpa-stream-mismatch",
                          blueprint=make_blueprint([], mismatch_pairs=[("y", "u")], active_tab="gap: before / after"))
        eps = vh.region(rgb, 0.0, 0.6, 0.08, 0.5)
        before, after = vh.colour_mask(eps, PALETTE["before"], 30).sum(), vh.colour_mask(eps, PALETTE["after"], 30).sum()
        assert before > 1000 and after > 300, f"ε before {before} px, after {after} px"
        var = vh.tint_mask(vh.region(rgb, 0.0, 0.6, 0.52, 0.8), CYCLE[0]).sum()
        assert var > 3000, f"ε variance per round is empty ({var} px)"
        stripes = vh.colour_mask(vh.region(rgb, 0.6, 1.0, 0.08, 0.8), (238, 238, 237), 2).sum()
        assert stripes > 3000, f"the findings are not drawn as a table ({stripes} px of table rows)"
        # (`cpa-stream area`'s recording of one plant area opens on that area's worst loop: its default
        #  blueprint's active tab, read back through Rerun's reader in test_area_layouts.py; a loop tab
        #  is drawn as test_loop_tab_is_drawn_in_a_real_browser shows)


# --------------------------------------------------------------------------- no browser needed
def test_recording_carries_the_summary_and_envelope(tmp_path):
    from rerun.chunk import RrdReader

    rrd = tmp_path / "s.rrd"
    write_recording(rrd)
    ents = {str(c.entity_path).strip("/") for c in RrdReader(str(rrd)).stream().to_chunks()}
    assert {SUMMARY["ranking"], SUMMARY["xi_ranked"], SUMMARY["above_alarm"], SUMMARY["assessed"]} <= ents
    assert {"loops/TIC205/xcorr/eps__rd", "loops/TIC205/xcorr/eps__rd/band_high",
            "loops/TIC205/xcorr/eps__rd/band_low", "loops/TIC205/harris/xi/alarm"} <= ents


def test_ranking_is_worst_first_with_unassessed_last():
    latest = {"A": _window(0, 1.2), "B": _window(0, 5.0), "C": {"harris": None, "flags": ["not assessed: gap"]},
              "D": _window(0, 2.2)}
    ranked = rank_loops(latest, alarm_xi=ALARM)
    assert [r.loop for r in ranked] == ["B", "D", "A", "C"]
    assert [r.rank for r in ranked] == [1, 2, 3, 4]
    assert ranked[0].status == "poor"         # [4.6, 5.5] > 2: the verdict vocabulary of cpa_stream.assess.verdict
    assert ranked[1].status == "marginal"     # 2.2 > 2 but the interval reaches 1.8
    assert ranked[2].status == "ok" and ranked[3].status.startswith("not assessed")
    md = ranking_markdown(ranked, alarm_xi=ALARM)
    rows = [ln for ln in md.splitlines() if ln.startswith("| ") and ln[2].isdigit()]
    assert [ln.split("|")[2].strip() for ln in rows] == ["B", "D", "A", "C"]
    assert "2 above alarm" in md


def test_thousand_loops_stay_navigable():
    loops = [f"L{k:04d}" for k in range(1000)]
    bp = make_blueprint(loops, alarm_xi=ALARM, max_loop_tabs=50)
    tabs = bp.root_container.contents[0].contents
    assert tabs[0].name == "plant summary" and len(tabs) == 51
    latest = {lp: _window(0, 1.0 + (k * 37 % 1000) / 100) for k, lp in enumerate(loops)}
    md = ranking_markdown(rank_loops(latest), max_rows=100)
    assert md.count("\n| ") == 101 and "… and 900 more loops" in md


def test_unknown_active_tab_is_a_clear_error():
    with pytest.raises(ConfigError, match=r"active_tab: expected one of plant summary, L1; got 'L2'"):
        make_blueprint(["L1"], active_tab="L2")
