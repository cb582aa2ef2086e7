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
