"""`cpa-stream assess`: real data, every input format, the JSON of docs/formats.md#loop-record, exit codes."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.signal import lfilter

from cpa_stream.cli.main import main

TE = Path(__file__).parent / "data" / "tennessee-eastman"
WINDOW_KEYS = {"start_s", "end_s", "n", "stationary", "order", "harris", "settling_time"}
CI_KEYS = {"normal", "bc_normal", "percentile", "bc_percentile", "basic_log"}


def _assess(tmp_path, *argv, rc: int = 0) -> dict:
    out = tmp_path / "out.json"
    assert main(["assess", *map(str, argv), "--json", str(out), "--quiet"]) == rc
    doc = json.loads(out.read_text())
    assert list(doc) == ["loops"], "assess writes the same {'loops': [...]} document as replay and inspect"
    return doc["loops"][0] if len(doc["loops"]) == 1 else doc["loops"]


def _te(tmp_path, name):
    # reactor temperature XMEAS(9), 3-min samples, after the fault onset (rows 161..960);
    # b = 2: one sample of transport/measurement lag plus the ZOH sample
    return _assess(tmp_path, TE / name, "--column", 9, "--ts", 180, "--delay", 2, "--rows", "161:960",
                   "--reps", 300, "--seed", 1, "--loop", "TI-XMEAS9")["windows"][0]


def test_tennessee_eastman_reactor_temperature_normal_vs_fault14(tmp_path):
    normal, fault = _te(tmp_path, "d00_te.dat"), _te(tmp_path, "d14_te.dat")
    lo_n, hi_n = normal["harris"]["ci"]["bc_percentile"]
    lo_f, hi_f = fault["harris"]["ci"]["bc_percentile"]
    # well regulated: near minimum variance; sticking valve: an order of magnitude worse
    assert 1.0 <= lo_n <= normal["harris"]["xi"] <= hi_n < 2.0
    assert lo_f > 5 * hi_n
    assert fault["harris"]["eta"] < 0.2 < 0.7 < normal["harris"]["eta"]


def test_design_json_shape_and_windows(tmp_path):
    rng = np.random.default_rng(3)
    y = lfilter([1, -0.4], [1, -0.8], rng.standard_normal(1300))[300:]
    p = tmp_path / "loop.csv"
    p.write_text("t,y\n" + "\n".join(f"{k * 2.0},{float(v)!r}" for k, v in enumerate(y)))
    rep = _assess(tmp_path, p, "--column", "y", "--delay", 1, "--window", 400, "--hop", 200, "--reps", 100)
    assert rep["loop"] == "y"
    wins = rep["windows"]
    assert [w["start_s"] for w in wins] == [0.0, 400.0, 800.0, 1200.0]
    for w in wins:
        assert WINDOW_KEYS <= set(w)
        assert {"xi", "eta", "bias", "se", "ci"} <= set(w["harris"]) and set(w["harris"]["ci"]) == CI_KEYS
        assert set(w["settling_time"]["ci"]) == CI_KEYS
        assert w["n"] == 400 and w["harris"]["xi"] >= 1.0


def test_same_seed_same_result_and_mcap_equals_csv(tmp_path):
    from recorders.mcap_log import write_signals

    rng = np.random.default_rng(4)
    y = lfilter([1], [1, -0.6], rng.standard_normal(700))[100:]
    t = np.arange(600.0)
    csv = tmp_path / "a.csv"
    csv.write_text("t,y\n" + "\n".join(f"{float(a)!r},{float(b)!r}" for a, b in zip(t, y)))
    log = tmp_path / "a.mcap"
    write_signals(log, {"plant/u1/L7/y": (t, y)}, batch_size=37)
    common = ("--delay", 2, "--reps", 80, "--seed", 9, "--window", 300, "--hop", 150, "--loop", "L7")
    from_csv = _assess(tmp_path, csv, "--column", "y", *common)
    from_mcap = _assess(tmp_path, log, *common)
    assert from_csv == from_mcap == _assess(tmp_path, csv, "--column", "y", *common)


def test_nan_window_is_marked_not_faked(tmp_path):
    y = lfilter([1], [1, -0.5], np.random.default_rng(5).standard_normal(600))
    y[450] = np.nan
    p = tmp_path / "n.csv"
    p.write_text("y\n" + "\n".join("nan" if np.isnan(v) else repr(float(v)) for v in y))
    wins = _assess(tmp_path, p, "--column", "y", "--delay", 1, "--window", 300, "--hop", 300, "--reps", 60,
                   rc=3)["windows"]                      # results written, one window refused: exit 3
    assert wins[0]["harris"] is not None
    assert wins[1]["harris"] is None and any("not assessed" in f for f in wins[1]["flags"])


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        ((), "--delay: the Harris horizon b"),
        (("--delay", "2", "--methods", "normal,bogus"), "--methods: unknown bogus"),
        (("--delay", "2", "--order", "x"), "--order: expected an integer or 'aic'"),
        (("--delay", "2", "--rows", "5:1"), "--rows: '5:1' is outside"),
    ],
    ids=["no-delay", "bad-method", "bad-order", "bad-rows"],
)
def test_bad_arguments_exit_2_with_reason(capsys, extra, match):
    assert main(["assess", str(TE / "d00_te.dat"), "--column", "9", *extra]) == 2
    assert match in capsys.readouterr().err


def test_missing_file_and_column_exit_2(capsys, tmp_path):
    assert main(["assess", str(tmp_path / "nope.csv"), "--column", "y", "--delay", "1"]) == 2
    assert "no such data file" in capsys.readouterr().err
    assert main(["assess", str(TE / "d00_te.dat"), "--column", "99", "--delay", "1"]) == 2
    assert "no column '99'" in capsys.readouterr().err


def test_assess_writes_recording_that_inspect_reads(tmp_path):
    from replay.rrd import read_recording

    rrd = tmp_path / "a.rrd"
    rep = _assess(tmp_path, TE / "d00_te.dat", "--column", 9, "--delay", 2, "--reps", 60, "--window", 480,
                  "--save", rrd)
    back = read_recording(rrd)
    assert back[rep["loop"]] == rep["windows"]


def test_recording_of_unstable_windows_is_valid_json_and_has_summary(tmp_path):
    """Short windows of the faulty TE data fit unstable point models (ξ = inf): null, never inf, in JSON and .rrd."""
    from replay.rrd import read_recording, read_scalars

    rrd = tmp_path / "u.rrd"
    rep = _assess(tmp_path, TE / "d14_te.dat", "--column", 9, "--ts", 180, "--delay", 2, "--window", 200,
                  "--hop", 100, "--reps", 60, "--model", "ar", "--save", rrd, rc=3)   # one window refused (unstable fit): exit 3
    assert read_recording(rrd)[rep["loop"]] == rep["windows"]
    _, assessed = read_scalars(rrd, "summary/loops_assessed")
    assert assessed.tolist() == [1.0]
    from rerun.chunk import RrdReader

    rows = sum(c.num_rows for c in RrdReader(str(rrd)).stream().to_chunks()
               if str(c.entity_path).strip("/") == f"loops/{rep['loop']}/signals/y" and not c.is_static)
    assert rows == 960  # the raw PV is in the recording too
