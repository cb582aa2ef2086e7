"""``info`` says what a log or file holds; ``init`` writes a loop file from it that ``assess`` runs as it is."""
from __future__ import annotations

import json

import numpy as np
from scipy.signal import lfilter

from cpa_stream.cli.main import main
from cpa_stream.cli.init import group_signals
from cpa_stream.config import load_config
from recorders.mcap_log import write_signals


def _log(tmp_path):
    rng = np.random.default_rng(2)
    n = 1500
    t = 100.0 + 2.0 * np.arange(n)
    u = rng.standard_normal(n)                                     # an open-loop-like excited OP: b is identifiable
    y = lfilter([0, 0, 0, 0.8], [1, -0.5], u) + 0.2 * rng.standard_normal(n)
    path = tmp_path / "plant.mcap"
    write_signals(path, {"plant/a1/FIC7/y": (t, y), "plant/a1/FIC7/u": (t, u), "plant/a1/TIC9/y": (t, rng.standard_normal(n))},
                  batch_size=100)
    return path


def test_info_lists_topics_counts_and_sample_time(tmp_path, capsys):
    path = _log(tmp_path)
    assert main(["info", str(path), "--json", str(tmp_path / "i.json")]) == 0
    out = capsys.readouterr().out
    assert "plant/a1/FIC7/u" in out and "sample time [s]" in out
    doc = json.loads((tmp_path / "i.json").read_text())
    sig = {s["name"]: s for s in doc["signals"]}
    assert sig["plant/a1/FIC7/y"]["messages"] == 15 and sig["plant/a1/FIC7/y"]["samples"] == 1500
    assert sig["plant/a1/FIC7/y"]["ts_s"] == 2.0 and sig["plant/a1/FIC7/y"]["t_first"] == 100.0


def test_init_writes_a_config_that_assess_runs(tmp_path, capsys):
    path = _log(tmp_path)
    assert main(["init", str(path)]) == 0
    text = capsys.readouterr().out
    cfg = load_config(text)
    loops = {lp.name: lp for lp in cfg.loops}
    assert set(loops) == {"FIC7", "TIC9"} and loops["FIC7"].ts_s == 2.0 and loops["FIC7"].signals["u"] == "plant/a1/FIC7/u"
    assert loops["FIC7"].delay_samples == 3                         # y_t = 0.8 u_{t-3}: the first lag u reaches y
    assert loops["TIC9"].delay_samples == 1 and "no OP signal" in text
    (tmp_path / "loops.toml").write_text(text)
    assert main(["assess", str(path), "--config", str(tmp_path / "loops.toml"), "--reps", "99", "--quiet"]) == 0


def test_table_columns_group_by_tag_and_suffix():
    got = group_signals(["FIC101.PV", "FIC101.OP", "FIC101.SP", "FIC101.MODE", "LIC2_pv", "TI9"], mcap=False)
    assert got == {"FIC101": {"y": "FIC101.PV", "u": "FIC101.OP", "r": "FIC101.SP", "mode": "FIC101.MODE"},
                   "LIC2": {"y": "LIC2_pv"}, "TI9": {"y": "TI9"}}


def test_init_estimates_the_dead_time_across_missing_cells(tmp_path, capsys):
    """A CSV export with blank cells: the estimate uses the longest unbroken stretch of PV and OP."""
    from cpa_stream.cli.init import _longest_finite_run

    pv, op = np.r_[1.0, np.nan, 2, 3, 4, 5, np.nan], np.r_[1.0, 1, 1, 1, np.nan, 1, 1]
    assert [a.tolist() for a in _longest_finite_run(pv, op)] == [[2.0, 3.0], [1.0, 1.0]]
    assert _longest_finite_run(np.full(3, np.nan), np.ones(3))[0].size == 0
    rng = np.random.default_rng(2)
    n = 1500
    u = rng.standard_normal(n)
    y = lfilter([0, 0, 0, 0.8], [1, -0.5], u) + 0.2 * rng.standard_normal(n)
    y[40], u[1300] = np.nan, np.nan                                # two blank cells
    rows = "\n".join(f"{2.0 * k},{'' if np.isnan(y[k]) else y[k]},{'' if np.isnan(u[k]) else u[k]}" for k in range(n))
    path = tmp_path / "export.csv"
    path.write_text("t,FIC7.PV,FIC7.OP\n" + rows + "\n")
    main(["init", str(path)])
    text = capsys.readouterr().out
    loops = {lp.name: lp for lp in load_config(text).loops}
    assert loops["FIC7"].delay_samples == 3, text
