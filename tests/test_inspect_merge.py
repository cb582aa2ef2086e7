"""Recordings of a killed and restarted worker unite by (loop, window): real .rrd files, read back by Rerun."""
from __future__ import annotations

import argparse
import copy
import json

import pytest

from cpa_stream.cli.main import main
from replay.rrd import merge_recordings, read_recording, union_recordings
from cpa_stream.errors import DataFileError
from cpa_stream.cli.options import add_rerun_args, recording_target
from recorders.rerun_sink import RerunSink, make_blueprint, open_recording

LOOP = "FIC101"


def _assessed(w: int, xi_shift: float = 0.0) -> dict:
    """A window record shaped like ``stream_runner.window_record`` of an assessed window."""
    xi = 1.3 + 0.05 * w + xi_shift
    return {
        "start_s": 50.0 * w, "end_s": 50.0 * w + 99, "n": 100, "stationary": True, "order": 3,
        "harris": {"xi": xi, "eta": 1 / xi, "bias": 0.01, "se": 0.05,
                   "ci": {"normal": [xi - 0.1, xi + 0.1], "bc_percentile": [xi - 0.08, xi + 0.12]}},
        "settling_time": {"value": 6, "bias": 0.0, "se": 1.0, "ci": {"bc_percentile": [5, 9]}},
        "flags": [], "window": w, "start_index": 50 * w, "complete": True, "seed": 7000 + w,
        "point": {"order": 3, "sigma2": 0.36, "xi": xi + 0.001, "eta": 1 / (xi + 0.001)}, "error": None,
    }


def _placeholder(w: int, why: str = "y") -> dict:
    """The incomplete window a restarted worker records for grid rows before its first (history) sample."""
    return {"start_s": 50.0 * w, "end_s": 50.0 * w + 99, "n": 100, "stationary": None, "order": None,
            "flags": [f"incomplete window ({why}): not assessed"], "window": w, "start_index": 50 * w,
            "complete": False, "seed": 7000 + w, "point": None, "error": None}


def _save(tmp_path, name: str, windows: dict[int, dict], loop: str = LOOP, live: bool = True) -> str:
    parser = argparse.ArgumentParser()
    add_rerun_args(parser)
    args = parser.parse_args(["--save", str(tmp_path / name), "--headless"])
    rec = open_recording(recording_target(args), "cpa-test", recording_id=name, blueprint=make_blueprint([loop]))
    sink = RerunSink(rec)
    if live:
        for w in sorted(windows):
            sink.log_window(loop, windows[w], w)
    else:  # one contiguous block through send_columns
        first = min(windows)
        sink.log_windows(loop, [windows[w] for w in sorted(windows)], first_index=first)
    sink.close()
    return args.save


@pytest.fixture
def restart(tmp_path):
    """Run 1 assessed windows 0..4; run 2 (after resume at 3) holds placeholders 0..3, then 4..9 assessed.

    Window 4 is in both (the kill fell between its put and its resume-log line): same content, its incremental AR
    point estimate different by rounding only.
    """
    first = {w: _assessed(w) for w in range(5)}
    second = {w: _placeholder(w) for w in range(4)} | {w: _assessed(w) for w in range(4, 10)}
    second[4]["point"]["xi"] *= 1 + 1e-11
    a = _save(tmp_path, "run1.rrd", first)
    b = _save(tmp_path, "run2.rrd", second, live=False)
    return a, b, [_assessed(w) for w in range(10)]


def test_files_really_hold_the_placeholders_and_the_overlap(restart):
    a, b, _ = restart
    assert [w["complete"] for w in read_recording(b)[LOOP]] == [False] * 4 + [True] * 6
    assert [w["window"] for w in read_recording(a)[LOOP]] == list(range(5))


@pytest.mark.parametrize("order", ["run1-first", "run2-first"])
def test_restart_unites_by_window_assessed_beats_placeholder(restart, order):
    a, b, expected = restart
    paths = [a, b] if order == "run1-first" else [b, a]
    res = union_recordings(paths)
    assert list(res.loops) == [LOOP]
    wins = res.loops[LOOP]
    assert [w["window"] for w in wins] == list(range(10))
    assert all(w["complete"] for w in wins)
    # the point estimate of window 4 comes from whichever file was read first; everything else is exact
    for w in wins:
        w["point"]["xi"] = pytest.approx(w["point"]["xi"], rel=1e-9)
    assert wins == expected
    assert (res.duplicates, res.superseded) == (1, 4)
    assert res.files == tuple(paths)
    assert merge_recordings(paths) == res.loops


def test_identical_file_twice_is_shown_once(restart):
    a, _, _ = restart
    res = union_recordings([a, a])
    assert res.loops == read_recording(a) and (res.duplicates, res.superseded) == (5, 0)


def test_two_different_assessments_of_one_window_are_a_conflict(tmp_path, restart):
    a, _, _ = restart
    other = {w: _assessed(w) for w in range(3, 6)}
    other[3]["harris"]["xi"] += 0.2  # an overlapping shard with another configuration
    c = _save(tmp_path, "other.rrd", other)
    with pytest.raises(DataFileError, match=r"loop 'FIC101' window 3: two different assessments, in "
                                            r"\S*run1\.rrd and \S*other\.rrd; expected one assessment"):
        union_recordings([a, c])


def test_seed_difference_is_a_conflict_too(tmp_path, restart):
    """Not only numbers: any field of two assessed copies differing (here the seed) is a conflict."""
    a, _, _ = restart
    other = {4: {**_assessed(4), "seed": 1}}
    c = _save(tmp_path, "seed.rrd", other)
    with pytest.raises(DataFileError, match="loop 'FIC101' window 4: two different assessments"):
        union_recordings([c, a])


def test_two_different_placeholders_keep_the_first_and_count_it(tmp_path):
    a = _save(tmp_path, "p1.rrd", {0: _placeholder(0, "y")})
    b = _save(tmp_path, "p2.rrd", {0: _placeholder(0, "u")})
    res = union_recordings([a, b])
    assert res.loops[LOOP] == [_placeholder(0, "y")] and res.superseded == 1


def test_failed_assessment_beats_placeholder_and_loses_to_assessed(tmp_path):
    failed = {**_placeholder(2), "complete": True, "error": "UnstableModelError: root outside the unit circle",
              "flags": []}
    a = _save(tmp_path, "f.rrd", {2: failed})
    b = _save(tmp_path, "p.rrd", {2: _placeholder(2)})
    c = _save(tmp_path, "ok.rrd", {2: _assessed(2)})
    assert union_recordings([b, a]).loops[LOOP] == [failed]
    assert union_recordings([a, c]).loops[LOOP] == [_assessed(2)]


def test_distinct_loops_still_merge_side_by_side(tmp_path):
    a = _save(tmp_path, "l1.rrd", {0: _assessed(0)}, loop="L1")
    b = _save(tmp_path, "l2.rrd", {0: _assessed(0), 1: _assessed(1)}, loop="L2")
    res = union_recordings([b, a])
    assert list(res.loops) == ["L1", "L2"] and len(res.loops["L2"]) == 2
    assert (res.duplicates, res.superseded) == (0, 0)


def test_inspect_shows_the_union(restart, tmp_path, capsys):
    from cpa_stream.cli.main import main

    a, b, expected = restart
    out = tmp_path / "u.json"
    assert main(["inspect", a, b, "--json", str(out)]) == 0
    cap = capsys.readouterr()
    assert "2 recordings united by window: 1 identical window copies shown once, 4 unassessed copies" in cap.err
    table = [line.split()[0] for line in cap.out.splitlines()[2:] if line.strip()]
    assert table == [str(w) for w in range(10)]
    data = json.loads(out.read_text())["loops"][0]
    assert data["loop"] == LOOP and [w["window"] for w in data["windows"]] == list(range(10))
    assert data["windows"][5:] == expected[5:] and all(w["complete"] for w in data["windows"])


def test_inspect_conflict_exits_2_naming_both_files(tmp_path, restart, capsys):
    from cpa_stream.cli.main import main

    a, _, _ = restart
    other = copy.deepcopy({1: _assessed(1)})
    other[1]["settling_time"]["value"] = 12
    c = _save(tmp_path, "clash.rrd", other)
    assert main(["inspect", a, c]) == 2
    err = capsys.readouterr().err
    assert "loop 'FIC101' window 1: two different assessments" in err and "run1.rrd" in err and "clash.rrd" in err


def _save_twice(tmp_path, name: str, first: dict, again: dict, w: int = 2) -> str:
    """One recording holding window ``w`` of one loop twice (what no writer of ours produces: damage)."""
    parser = argparse.ArgumentParser()
    add_rerun_args(parser)
    args = parser.parse_args(["--save", str(tmp_path / name), "--headless"])
    rec = open_recording(recording_target(args), "cpa-test", recording_id=name, blueprint=make_blueprint([LOOP]))
    sink = RerunSink(rec)
    sink.log_window(LOOP, first, w)
    sink.log_window(LOOP, again, w)
    sink.close()
    return args.save


def test_a_window_stored_twice_in_one_file_follows_the_cross_file_rule_not_the_last_copy(tmp_path):
    same = _save_twice(tmp_path, "same.rrd", _assessed(2), copy.deepcopy(_assessed(2)))
    assert [w["window"] for w in read_recording(same)[LOOP]] == [2]
    assert union_recordings([same]).duplicates == 1
    better = _save_twice(tmp_path, "better.rrd", _assessed(2), _placeholder(2))
    assert read_recording(better)[LOOP] == [json.loads(json.dumps(_assessed(2)))]   # not the later placeholder
    clash = _save_twice(tmp_path, "clash.rrd", _assessed(2), _assessed(2, xi_shift=0.3))
    with pytest.raises(DataFileError, match=r"loop 'FIC101' window 2: two different assessments, in .*clash\.rrd "
                                            r"and .*clash\.rrd"):
        read_recording(clash)


def test_compare_shows_two_runs_of_one_loop_side_by_side(tmp_path, capsys):
    """Before/after: two different assessments of the same windows are not an error with --compare."""
    before = {w: _assessed(w) for w in range(3)}
    after = copy.deepcopy(before)
    for w in after.values():
        w["harris"]["xi"] += 0.5
    a, b = _save(tmp_path, "before.rrd", before), _save(tmp_path, "after.rrd", after)
    assert main(["inspect", a, b, "--compare", "--json", str(tmp_path / "c.json")]) == 0
    out = capsys.readouterr().out
    assert "before.rrd: ξ [interval] verdict" in out and "Δξ (after.rrd − before.rrd)" in out and "+0.500" in out
    doc = json.loads((tmp_path / "c.json").read_text())
    assert doc["compare"] == ["before.rrd", "after.rrd"] and len(doc["rows"]) == 3
    assert doc["rows"][0]["delta_xi"] == pytest.approx(0.5)
    assert main(["inspect", a, b]) == 2            # without --compare, two assessments of one window are refused
