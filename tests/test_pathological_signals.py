"""Signals no simulator of ours makes: every window gets an assessment or a reason, never a traceback.

Found by feeding `assess` a panel of odd series (a noise-free sinusoid, a totaliser far from zero, a
scale of 1e150, a near-constant tag): the stationarity test's AR fit raised out of the window job
(the loop lost every window, and the run then blamed the window length), ADF read a level of 1e9 with
unit noise as a unit root, and statsmodels' warnings reached the user's terminal.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from cpa_stream.cli.main import main

N = 900


def _ar(seed: int = 7) -> np.ndarray:
    e = np.random.default_rng(seed).standard_normal(N)
    x = np.zeros(N)
    for i in range(1, N):
        x[i] = 0.8 * x[i - 1] + e[i]
    return x


def _assess(tmp_path, capsys, y: np.ndarray, name: str) -> tuple[int, list[dict], str]:
    path = tmp_path / f"{name}.csv"
    path.write_text("t,y\n" + "".join(f"{i},{float(v)!r}\n" for i, v in enumerate(y)))
    out = tmp_path / f"{name}.json"
    rc = main(["assess", str(path), "--column", "y", "--delay", "3", "--reps", "40", "--window", "300",
               "--json", str(out), "--quiet"])
    err = capsys.readouterr().err
    return rc, json.loads(out.read_text())["loops"][0]["windows"] if out.exists() else [], err


ODD = {
    "noise-free-sinusoid": np.sin(2 * np.pi * np.arange(N) / 50),
    "near-constant": 5 + 1e-12 * np.random.default_rng(1).standard_normal(N),
    "alternating": (-1.0) ** np.arange(N),
    "exponential-growth": np.exp(np.arange(N) / 100),
    "single-spike": np.where(np.arange(N) == 450, 1e6, 0.0) + 0.01 * np.random.default_rng(2).standard_normal(N),
}


@pytest.mark.parametrize("name", list(ODD))
def test_an_odd_signal_gets_a_result_or_a_reason_per_window_and_no_traceback(tmp_path, capsys, name):
    rc, windows, err = _assess(tmp_path, capsys, ODD[name], name)
    assert rc in (0, 3), err
    assert len(windows) == N // 300                      # every window is in the record: none lost
    for w in windows:
        if w["harris"] is None:
            assert any(f.startswith(("not assessed", "incomplete")) for f in w["flags"]), w["flags"]
    assert "Traceback" not in err and "Warning" not in err and "longer than the data" not in err, err


def test_a_noise_free_sinusoid_is_refused_naming_the_recursion_and_diagnosed_as_an_oscillation(tmp_path, capsys):
    rc, windows, err = _assess(tmp_path, capsys, ODD["noise-free-sinusoid"], "sine")
    assert rc == 3 and "window(s) refused" in err
    assert all("exact recursion" in w["flags"][-1] and "no innovations to assess" in w["flags"][-1] for w in windows)
    assert all("oscillation" in w["diagnosis"]["primary"] for w in windows)


@pytest.mark.parametrize("scale, offset", [(1e150, 0.0), (1.0, 1e9), (1e-3, 1e5)])
def test_the_index_and_the_stationarity_verdict_do_not_depend_on_units_or_level(tmp_path, capsys, scale, offset):
    base = _ar()
    rc0, ref, _ = _assess(tmp_path, capsys, base, "base")
    rc, got, err = _assess(tmp_path, capsys, offset + scale * base, "scaled")
    assert rc == rc0 == 0, err
    assert "Warning" not in err, err
    for a, b in zip(ref, got):
        assert b["harris"]["xi"] == pytest.approx(a["harris"]["xi"], rel=1e-6)
        assert b["stationary"] == a["stationary"] and b["flags"] == a["flags"]


@pytest.mark.parametrize("assess_on", ["auto", "error"])
def test_a_gappy_set_point_is_assessed_on_the_pv_with_the_reason_or_refused_when_the_error_is_asked_for(
        tmp_path, capsys, assess_on):
    y = _ar()
    r = np.where(np.arange(N) % 97 == 0, np.nan, 0.0)      # the SP tag drops a sample now and then
    path = tmp_path / "sp.csv"
    path.write_text("t,y,r\n" + "".join(f"{i},{float(a)!r},{float(b)!r}\n" for i, (a, b) in enumerate(zip(y, r))))
    (tmp_path / "loops.toml").write_text(
        f'[defaults]\nwindow = 300\nreps = 40\nassess_on = "{assess_on}"\n'
        '[[loop]]\nname = "FIC1"\nts_s = 1.0\ndelay_samples = 3\ny = "y"\nr = "r"\n')
    out = tmp_path / "o.json"
    rc = main(["assess", str(path), "--config", str(tmp_path / "loops.toml"), "--json", str(out), "--quiet"])
    err = capsys.readouterr().err
    windows = json.loads(out.read_text())["loops"][0]["windows"]
    assert rc == 3 and "non-finite rows (r " in err, err             # the lost SP samples are counted
    for w in windows:
        if assess_on == "auto":
            assert w["assessed_on"] == "pv" and w["harris"]["xi"] > 1
            assert any(f.startswith("set-point r missing in") and f.endswith("assessed on the PV") for f in w["flags"])
            assert w["diagnosis"]["primary"]
        else:
            assert w["harris"] is None and w["flags"][-1].startswith("not assessed: set-point r missing in")


def test_a_window_with_mode_samples_missing_says_the_mode_is_unknown_not_manual(tmp_path, capsys):
    y = _ar()
    mode = np.where((np.arange(N) >= 310) & (np.arange(N) < 320), np.nan, 1.0)   # the MODE tag drops 10 samples
    mode[650:660] = 0.0                                                        # and a real manual spell
    path = tmp_path / "m.csv"
    path.write_text("t,y,mode\n" + "".join(f"{i},{float(a)!r},{float(b)!r}\n" for i, (a, b) in enumerate(zip(y, mode))))
    out = tmp_path / "o.json"
    assert main(["assess", str(path), "--column", "y", "--mode-column", "mode", "--delay", "3", "--reps", "40",
                 "--window", "300", "--json", str(out), "--quiet"]) == 3
    capsys.readouterr()
    flags = [w["flags"] for w in json.loads(out.read_text())["loops"][0]["windows"]]
    assert flags[1] == ["not assessed: mode unknown (no valid mode sample) for 10 of 300 samples (service factor 97%)"]
    assert flags[2] == ["not assessed: loop not in automatic/cascade for 10 of 300 samples (service factor 97%)"]
