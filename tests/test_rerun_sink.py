"""The Rerun sink writes a real .rrd; Rerun's own reader gets every record back."""
from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

from replay.rrd import merge_recordings, read_recording, read_scalars
from cpa_stream.errors import DataFileError
from cpa_stream.cli.options import add_rerun_args, recording_target
from recorders.rerun_sink import RerunSink, make_blueprint, open_recording


def _window(k: int) -> dict:
    xi = 1.2 + 0.1 * k
    return {
        "start_s": 100.0 * k, "end_s": 100.0 * k + 99, "n": 100, "stationary": k != 1, "order": 3 + k,
        "harris": {"xi": xi, "eta": 1 / xi, "bias": 0.01, "se": 0.05,
                   "ci": {"normal": [xi - 0.1, xi + 0.1], "bc_percentile": [xi - 0.08, xi + 0.12]}},
        "settling_time": {"value": 6 + k, "bias": 0.0, "se": 1.0, "ci": {"bc_percentile": [5, 9 + k]}},
    }


def _args(tmp_path, name="r.rrd"):
    parser = argparse.ArgumentParser()
    add_rerun_args(parser)
    return parser.parse_args(["--save", str(tmp_path / name), "--headless"])


def _write(tmp_path, loop: str, name: str, live: bool = False):
    args = _args(tmp_path, name)
    rec = open_recording(recording_target(args), "cpa-test", recording_id=name, blueprint=make_blueprint([loop], alarm_xi=2.0))
    sink = RerunSink(rec, alarm_xi=2.0)
    wins = [_window(k) for k in range(4)]
    if live:
        for k, w in enumerate(wins):
            sink.log_window(loop, w, k)
    else:
        sink.log_windows(loop, wins)
    sink.log_signal(loop, "y", np.arange(50.0), np.sin(np.arange(50.0)))
    sink.log_xcorr(loop, "eps", "rd", np.linspace(-0.1, 0.1, 11), band=0.06, index=3)
    sink.log_event("window 1 not stationary", level="warning", window=1)
    sink.close()
    return args.save, wins


@pytest.mark.parametrize("live", [False, True], ids=["history-send_columns", "live-log"])
def test_windows_round_trip_exactly(tmp_path, live):
    path, wins = _write(tmp_path, "FIC101", "a.rrd", live=live)
    back = read_recording(path)
    assert list(back) == ["FIC101"]
    assert back["FIC101"] == json.loads(json.dumps(wins))
    idx, xi = read_scalars(path, "loops/FIC101/harris/xi")
    np.testing.assert_array_equal(idx, np.arange(4))
    np.testing.assert_allclose(xi, [w["harris"]["xi"] for w in wins])
    _, lo = read_scalars(path, "loops/FIC101/harris/xi/ci_low")
    np.testing.assert_allclose(lo, [w["harris"]["ci"]["bc_percentile"][0] for w in wins])


def test_merge_by_loop_and_identical_copies_once(tmp_path):
    """Loops of several files side by side; the same loop's identical windows in two files appear once
    (a restarted worker; different assessments of one window are tested in test_inspect_merge)."""
    a, wins = _write(tmp_path, "L1", "a.rrd")
    b, _ = _write(tmp_path, "L2", "b.rrd")
    assert list(merge_recordings([a, b])) == ["L1", "L2"]
    c, _ = _write(tmp_path, "L1", "c.rrd")
    assert merge_recordings([a, c])["L1"] == json.loads(json.dumps(wins))


def test_unreadable_file_is_a_clear_error(tmp_path):
    bad = tmp_path / "bad.rrd"
    bad.write_bytes(b"not a recording at all")
    with pytest.raises(DataFileError, match="not a readable .rrd recording"):
        read_recording(bad)


def test_inspect_command_prints_and_writes_json(tmp_path, capsys):
    from cpa_stream.cli.main import main

    path, wins = _write(tmp_path, "FIC101", "i.rrd")
    out_json = tmp_path / "out.json"
    assert main(["inspect", path, "--json", str(out_json)]) == 0
    printed = capsys.readouterr().out
    assert "loop 'FIC101'" in printed and "bc_percentile" in printed
    data = json.loads(out_json.read_text())["loops"][0]
    assert data["loop"] == "FIC101" and data["windows"] == json.loads(json.dumps(wins))


def test_inspect_unknown_loop_exits_2(tmp_path, capsys):
    from cpa_stream.cli.main import main

    path, _ = _write(tmp_path, "FIC101", "j.rrd")
    assert main(["inspect", path, "--loop", "NOPE"]) == 2
    assert "NOPE not in the recording" in capsys.readouterr().err


def test_eta_band_is_etas_own_interval_of_the_records_method(tmp_path):
    """η's band comes from η's interval (normal here: not 1/ξ's bounds), of the method the record recommends."""
    w = _window(0)
    w["harris"]["method"] = "normal"
    w["harris"]["eta_estimate"] = {"value": 0.8, "bias": 0.0, "se": 0.1, "ci": {"normal": [0.62, 0.98]}}
    path = str(tmp_path / "eta.rrd")
    sink = RerunSink(open_recording(recording_target(argparse.Namespace(save=path)), "cpa-test"))
    sink.log_windows("L", [w])
    sink.close()
    _, lo = read_scalars(path, "loops/L/harris/eta/ci_low")
    _, hi = read_scalars(path, "loops/L/harris/eta/ci_high")
    _, xlo = read_scalars(path, "loops/L/harris/xi/ci_low")
    np.testing.assert_allclose([lo[0], hi[0], xlo[0]], [0.62, 0.98, w["harris"]["ci"]["normal"][0]])
