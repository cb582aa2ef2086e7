"""A large plant's recording opens on the overview (ranking + per-area table, no view per loop), its blueprint
sent as the default only; ``cpa-stream area`` writes one area as a recording of its own (docs/formats.md#large-plants).

Everything is read back through Rerun's own reader (``rerun.chunk.RrdReader``) and ``rerun rrd print``; an area's
recording is also photographed in the web viewer by tests/test_viewer_browser.py
(``test_what_a_plant_engineer_sees_in_a_real_browser``).
"""
from __future__ import annotations

import math
import os
import subprocess
from collections import Counter

import pytest
from rerun.chunk import RrdReader

from cpa_stream.cli.main import main
from recorders.area_records import AREAS, area_records_path
from recorders.areas import plant_areas
from recorders.blueprints import MAX_LOOP_TABS, SUMMARY, TREND_LOOPS, make_blueprint
from recorders.rerun_sink import RecordingTarget, open_loop_sink
from replay.area_copy import area_application_id, write_area
from replay.rrd import active_tabs, read_recording
from replay.viewer_browser import rerun_binary
from replay.viewer_snapshot import recording_layout

N_LOOPS, ALARM = MAX_LOOP_TABS + 10, 2.0


def _window(k: int, xi: float) -> dict:
    return {"start_s": 300.0 * k, "end_s": 300.0 * k + 599, "n": 600, "stationary": True, "order": 4,
            "harris": {"xi": xi, "eta": 1 / xi, "bias": 0.0, "se": 0.1, "ci": {"bc_percentile": [xi - 0.3, xi + 0.3]}},
            "settling_time": {"value": 8, "bias": 0, "se": 1, "ci": {"bc_percentile": [5, 14]}}}


def write_plant(path, n: int = N_LOOPS, *, windows: int = 2) -> dict[str, list[str]]:
    """``n`` loops in areas ``north/a1`` (odd) and ``south`` (even) as the pipeline's sink writes them; L00007 is
    the worst of ``north/a1`` (ξ 6), L00010 of ``south`` (ξ 5)."""
    topics = {f"L{k:05d}": f"plant/{'north/a1' if k % 2 else 'south'}/L{k:05d}/y" for k in range(n)}
    areas = plant_areas(topics)
    sink = open_loop_sink(RecordingTarget(save=str(path)), "cpa-area-test", list(topics), alarm_xi=ALARM,
                          signals={lp: {"y", "u"} for lp in topics}, areas=areas)
    latest = {}
    for k, lp in enumerate(topics):
        xi = {7: 6.0, 10: 5.0}.get(k, 1.0 + (k % 9) / 10)
        ws = [_window(j, xi) for j in range(windows)]
        sink.log_windows(lp, ws)
        latest[lp] = ws[-1]
    sink.log_summary(latest, reopen=True)
    sink.close()
    return areas


@pytest.fixture(scope="module")
def plant(tmp_path_factory):
    path = tmp_path_factory.mktemp("plant") / "plant.rrd"
    return path, write_plant(path)


def _activations(path) -> list[str]:
    out = subprocess.run([str(rerun_binary()), "rrd", "print", str(path)], capture_output=True, text=True,
                         timeout=120, env={**os.environ, "RERUN_ANALYTICS": "false"}).stdout
    return [ln for ln in out.splitlines() if ln.startswith("BlueprintActivationCommand")]


def _view_names(path) -> list[str]:
    reader = RrdReader(str(path))
    names = []
    for store in reader.blueprints():
        for chunk in reader.stream(store=store).to_chunks():
            batch = chunk.to_record_batch()
            for col in batch.schema.names:
                if col.endswith("ViewBlueprint:display_name"):
                    names += [v[0] if isinstance(v, list) else v for v in batch.column(col).to_pylist()]
    return names


def _text(path, entity: str) -> str:
    for chunk in RrdReader(str(path)).stream().to_chunks():
        if str(chunk.entity_path).strip("/") == entity:
            batch = chunk.to_record_batch()
            col = next(c for c in batch.schema.names if c.endswith("TextDocument:text"))
            text = batch.column(col).to_pylist()[-1]
            return text[0] if isinstance(text, list) else text
    raise AssertionError(f"no {entity} in {path}")


def test_a_large_plant_opens_on_the_overview_sent_as_the_default_only(plant):
    path, areas = plant
    assert sorted(areas) == ["north/a1", "south"]
    assert len(RrdReader(str(path)).blueprints()) == 1                  # not re-sent to open on the worst loop
    acts = _activations(path)
    assert acts and all("make_active: false, make_default: true" in a for a in acts), acts
    names = _view_names(path)
    assert any(n.startswith("plant areas") for n in names) and any(n.startswith("loop ranking") for n in names)
    assert not any(n.startswith("Harris index") for n in names), "the overview has no loop views"
    assert len(names) < 10
    table = _text(path, SUMMARY["areas"])
    rows = [ln.split("|")[1].strip() for ln in table.splitlines() if ln.startswith("| ") and "---" not in ln][1:]
    assert rows == ["north/a1", "south"], table                          # worst loop first: ξ 6 before ξ 5
    assert "| north/a1 | 30 | 30 | 1 |" in table and "L00007" in table and "cpa-stream area plant.rrd" in table
    assert recording_layout(path).areas == {a: tuple(lps) for a, lps in areas.items()}


def test_a_small_plant_keeps_its_loop_tabs_and_opens_on_the_worst_loop(tmp_path):
    path = tmp_path / "small.rrd"
    write_plant(path, 3)
    assert len(RrdReader(str(path)).blueprints()) == 2                  # the default and the re-sent active one
    assert any(a.endswith("make_active: true, make_default: true)") for a in _activations(path))
    assert any(n.startswith("Harris index") for n in _view_names(path))
    assert all(n != SUMMARY["areas"] for n in (str(c.entity_path).strip("/")
                                                for c in RrdReader(str(path)).stream().to_chunks()))


def test_the_overview_blueprint_has_no_tab_per_loop():
    loops = [f"L{k}" for k in range(10_000)]
    bp = make_blueprint(loops, alarm_xi=ALARM, areas={"a": loops[:5000], "b": loops[5000:]})
    tabs = bp.root_container.contents[0].contents
    assert [t.name for t in tabs] == ["plant summary"]
    assert len(make_blueprint(loops[:50], areas={"a": loops[:50]}).root_container.contents[0].contents) == 51


def test_an_area_is_written_as_a_recording_of_its_own(plant, tmp_path):
    path, areas = plant
    out = tmp_path / "north.rrd"
    res = write_area(path, "north/a1", out, tabs=4)
    assert res.worst == "L00007" and set(res.loops) == set(areas["north/a1"]) and res.loops[0] == "L00007"
    reader = RrdReader(str(out))
    (store,) = reader.recordings()
    assert store.application_id == area_application_id("cpa-area-test", "north/a1") == "cpa-area-test-area-north-a1"
    (bp,) = reader.blueprints()                                          # one blueprint: the default
    assert bp.application_id == store.application_id
    assert all("make_active: false, make_default: true" in a for a in _activations(out))
    loops_in = {str(c.entity_path).strip("/").split("/")[1] for c in reader.stream().to_chunks()
                if str(c.entity_path).startswith("/loops/")}
    assert loops_in == set(areas["north/a1"])
    assert read_recording(out) == {lp: ws for lp, ws in read_recording(path).items() if lp in loops_in}
    names = _view_names(out)
    assert sum(n.startswith("Harris index") for n in names) == 4         # the 4 worst loops' tabs
    assert active_tabs(out) == ["L00007"]                               # it opens on the area's worst loop
    ranking = _text(out, SUMMARY["ranking"])
    assert "**30 loops**" in ranking and "| 1 | L00007 |" in ranking and "L00010" not in ranking


def test_the_area_verb_lists_writes_and_refuses(plant, tmp_path, capsys):
    path, _ = plant
    assert main(["area", str(path)]) == 0
    listing = capsys.readouterr().out
    assert listing.index("north/a1") < listing.index("south")
    out = tmp_path / "s.rrd"
    assert main(["area", str(path), "south", "--out", str(out), "--tabs", "2"]) == 0
    assert "south: 30 loops" in capsys.readouterr().err and math.isfinite(out.stat().st_size)
    assert main(["area", str(path), "east"]) == 2
    assert "area: expected one of south, north/a1; got 'east'" in capsys.readouterr().err
    assert main(["area", str(path), "south", "--out", str(path)]) == 2
    small = tmp_path / "old.rrd"
    rec_args = make_blueprint(["L1"])
    import rerun as rr

    rec = rr.RecordingStream("cpa-old", recording_id="old")
    rec.save(str(small), default_blueprint=rec_args)
    rec.log("loops/L1/harris/xi", rr.Scalars([1.0]))
    rec.flush()
    rec.disconnect()
    assert main(["area", str(small), "x"]) == 2
    assert "names no plant areas" in capsys.readouterr().err


def test_a_loop_tab_of_a_large_plant_points_to_its_area(plant, capsys):
    """The overview has no loop tabs: ``snapshot --tab LOOP`` says which ``area`` command gives that loop's tab."""
    path, areas = plant
    loop = areas["south"][0]
    assert main(["snapshot", str(path), "--tab", loop]) == 2
    err = capsys.readouterr().err
    assert f"got '{loop}'" in err and "cpa-stream area RECORDING south" in err and len(err.strip().splitlines()) == 1


def test_a_large_plants_records_are_one_chunk_per_area_and_the_file_has_its_footer(plant):
    """The web viewer pays per chunk and a chunk holds one entity: a large plant's records are one entity (and,
    written at once, one chunk) per area, ξ per loop only for the overview's trend view (docs/formats.md#large-plants)."""
    path, areas = plant
    reader = RrdReader(str(path))
    reader.store()                                  # Rerun's lazy store needs the footer (manifest)
    chunks = Counter(str(c.entity_path).strip("/") for c in reader.stream().to_chunks())
    assert {e: n for e, n in chunks.items() if e.startswith(f"{AREAS}/")} == {area_records_path(a): 1 for a in areas}
    loops = [lp for lps in areas.values() for lp in lps]
    trend = sorted(loops)[:TREND_LOOPS]
    assert sorted(e for e in chunks if e.startswith("loops/")) == sorted(f"loops/{lp}/harris/xi" for lp in trend)
    wins = read_recording(path)
    assert sorted(wins) == sorted(loops) and {len(ws) for ws in wins.values()} == {2}
    assert wins["L00007"] == [_window(0, 6.0), _window(1, 6.0)]


def test_a_large_plants_live_windows_keep_their_times_through_an_area_copy(tmp_path):
    """``log_window`` (a live ``watch``): records with their wall time, and an unassessed window;
    ``cpa-stream area`` gives each loop its own entities again on every timeline."""
    topics = {f"L{k:05d}": f"plant/{'a' if k % 2 else 'b'}/L{k:05d}/y" for k in range(N_LOOPS)}
    path = tmp_path / "live.rrd"
    sink = open_loop_sink(RecordingTarget(save=str(path)), "cpa-area-live", list(topics), alarm_xi=ALARM,
                          areas=plant_areas(topics))
    wall0 = 1_700_000_000_000_000_000
    for j in range(2):
        for k, lp in enumerate(topics):
            sink.log_window(lp, _window(j, 1.5 + k / 100), j, wall_time_ns=wall0 + j * 10**9 + k)
        sink.log_summary({lp: _window(j, 1.5) for lp in topics})
    odd = {"start_s": 600.0, "end_s": 1199.0, "n": 0, "complete": False, "flags": ["not assessed: a gap"]}
    sink.log_window("L00001", odd, 2)
    sink.close()
    wins = read_recording(path)
    assert wins["L00003"] == [_window(0, 1.53), _window(1, 1.53)] and wins["L00001"][-1] == odd
    events = [c.to_record_batch() for c in RrdReader(str(path)).stream().to_chunks()
              if str(c.entity_path).strip("/") == "events"]
    texts = [t[0] for b in events for t in b.column(next(n for n in b.schema.names if n.endswith(":text"))).to_pylist()]
    assert texts == ["[L00001] window 2: not assessed: a gap"]
    res = write_area(path, "a", tmp_path / "a.rrd", tabs=2)
    assert read_recording(res.path) == {lp: ws for lp, ws in wins.items() if lp in res.loops}
    batch = next(c for c in RrdReader(str(res.path)).stream().to_chunks()
                 if str(c.entity_path).strip("/") == "loops/L00003/harris/xi").to_record_batch()
    assert batch.column("wall_time").cast("int64").to_pylist() == [wall0 + 3, wall0 + 10**9 + 3]
