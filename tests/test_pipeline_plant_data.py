"""Plant data through the pipeline: set-point and mode aware windows, validity refusals, the diagnosis in the record."""
from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.signal import lfilter

from cpa_stream.config import load_config
from cpa_stream.errors import ConfigError
from cpa_stream.sim.stiction import pi_fopdt_loop, pi_level_loop, simulate_valve_loop
from cpa_stream.stream import Pipeline
from cpa_stream.stream.records import window_record

BASE = '''
[defaults]
window = {window}
hop = {window}
reps = 49
level = 0.9
max_order = 8
stationarity = "off"
backlog = "keep_all"
{extra}
[[loop]]
name = "FIC1"
ts_s = 1.0
t0_s = 0.0
{horizon}
y = "plant/a/FIC1/y"
{signals}
'''


def _run(signals: dict[str, np.ndarray], *, extra: str = "", horizon: str = "delay_samples = 2",
         window: int = 400) -> list[dict]:
    lines = "\n".join(f'{k} = "plant/a/FIC1/{k}"' for k in signals if k != "y")
    cfg = load_config(BASE.format(extra=extra, horizon=horizon, signals=lines, window=window))
    out = []
    with Pipeline(cfg, on_result=out.append, mode="inline") as pipe:
        n = len(signals["y"])
        t = np.arange(n, dtype=float)
        for k, v in signals.items():
            pipe.feed(f"plant/a/FIC1/{k}", (t, np.asarray(v, float)))
    recs = [window_record(r) for r in sorted(out, key=lambda r: r.window)]
    json.dumps(recs, allow_nan=False)
    return recs


def _noise(n: int, seed: int = 0, pole: float = 0.7) -> np.ndarray:
    return lfilter([1.0], [1.0, -pole], np.random.default_rng(seed).standard_normal(n))


def test_with_a_set_point_the_control_error_is_assessed_by_default_and_moves_are_flagged():
    n = 1200
    r = np.r_[np.zeros(600), np.full(600, 5.0)]                          # one step, inside window 1
    y = r + _noise(n)
    recs = _run({"y": y, "r": r})
    assert [w["assessed_on"] for w in recs] == ["error"] * 3
    assert not any("set-point moved" in f for f in recs[0]["flags"] + recs[2]["flags"])
    assert any(f.startswith("set-point moved 1 time") for f in recs[1]["flags"])
    on_pv = _run({"y": y, "r": r}, extra='assess_on = "pv"')
    assert [w["assessed_on"] for w in on_pv] == ["pv"] * 3
    # the error removes the set-point's step: ξ on the error of window 0 equals ξ on the PV of window 0 (r = 0 there)
    assert recs[0]["harris"]["xi"] == pytest.approx(on_pv[0]["harris"]["xi"], rel=1e-9)


def test_only_automatic_spans_are_assessed_and_the_service_factor_is_reported():
    n = 1200
    mode = np.r_[np.ones(400), np.r_[np.ones(300), np.zeros(100)], np.full(400, 2.0)]   # auto, partly manual, cascade
    recs = _run({"y": _noise(n), "mode": mode})
    assert recs[0]["harris"] is not None and recs[2]["harris"] is not None
    assert recs[1]["harris"] is None and recs[1]["flags"] == [
        "not assessed: loop not in automatic/cascade for 100 of 400 samples (service factor 75%)"]
    assert [w["service_factor"] for w in recs] == [1.0, 0.75, 1.0]


def test_a_dead_tag_is_refused_with_its_reason_and_diagnosed_as_a_frozen_sensor():
    recs = _run({"y": np.full(800, 3.5e-44)})
    for w in recs:
        assert w["harris"] is None and w["flags"][0].startswith("not assessed: dead tag")
        assert w["diagnosis"]["primary"].startswith("sensor frozen")


def test_a_saturated_op_is_not_controlling():
    n = 800
    op = np.r_[50 + np.random.default_rng(1).standard_normal(40), np.full(n - 40, 100.0)]
    recs = _run({"y": 1e-3 * _noise(n), "u": op, "r": np.full(n, 2.5)}, extra="op_limits = [0, 100]")
    assert all(w["harris"] is None for w in recs)
    assert all(w["diagnosis"]["primary"].startswith("not controlling: OP saturated") for w in recs), recs[0]


def test_dead_time_in_seconds_sets_the_horizon_and_the_diagnosis_rides_in_the_record():
    recs = _run({"y": _noise(800)}, horizon="dead_time_s = 1.5")        # b = floor(1.5 / 1) + 1 = 2
    ref = _run({"y": _noise(800)})
    assert [w["harris"]["xi"] for w in recs] == [w["harris"]["xi"] for w in ref]
    assert all(isinstance(w["diagnosis"], dict) and "items" in w["diagnosis"] for w in recs)


def test_diagnostics_can_be_switched_off_but_validity_never_is():
    recs = _run({"y": _noise(800)}, extra="diagnostics = false")
    assert all(w["diagnosis"] is None and w["harris"] is not None for w in recs)
    dead = _run({"y": np.full(800, 7.0)}, extra="diagnostics = false")
    assert all(w["harris"] is None and w["diagnosis"]["primary"].startswith("sensor frozen") for w in dead)


@pytest.mark.slow
def test_a_sticky_valve_is_named_in_the_pipeline_diagnosis():
    sim = simulate_valve_loop(3.0, 1.0, 2000, seed=21, walk_std=0.005, loop=pi_fopdt_loop(kc=1.0, ti_s=8.0))
    recs = _run({"y": sim["pv"][0], "u": sim["op"][0], "r": sim["sp"][0]}, window=1000)
    codes = [it["code"] for w in recs for it in w["diagnosis"]["items"]]
    assert "stiction" in codes, [w["diagnosis"] for w in recs]


@pytest.mark.slow
def test_a_level_loop_configured_as_integrating_gets_its_valve_named_and_sized():
    """``process = "integrating"``: Horch's OP–PV test does not apply to a level, so without the key the
    sticky valve of this level loop is only an oscillation; with it, stiction with (S, J) near the truth."""
    sim = simulate_valve_loop(3.0, 1.0, 1000, seed=1, walk_std=0.005, loop=pi_level_loop())
    signals = {"y": sim["pv"][0], "u": sim["op"][0], "r": sim["sp"][0]}
    (plain,) = _run(signals, window=1000)
    (level,) = _run(signals, window=1000, extra='process = "integrating"')
    assert "stiction" not in [it["code"] for it in plain["diagnosis"]["items"]]
    item = next(it for it in level["diagnosis"]["items"] if it["code"] == "stiction")
    assert item["estimate"]["s"] == pytest.approx(3.0, rel=0.03) and item["estimate"]["j"] == pytest.approx(1.0, abs=0.2)


def test_a_process_that_is_neither_is_a_config_error():
    with pytest.raises(ConfigError, match="process.*'self_regulating', 'integrating'"):
        load_config(BASE.format(extra='process = "level"', horizon="delay_samples = 2", signals="", window=400))


def test_loops_oscillating_with_one_period_are_grouped_in_the_summary():
    from cpa_stream.payload import encode_samples
    from cpa_stream.stream.runner import StreamRunner, summary_table

    text = BASE.format(extra="", horizon="delay_samples = 2", signals="", window=1000)
    text += "".join(f'''
[[loop]]
name = "{name}"
ts_s = 1.0
t0_s = 0.0
delay_samples = 2
y = "plant/a/{name}/y"
''' for name in ("LIC2", "TIC3"))
    cfg = load_config(text)
    rng = np.random.default_rng(3)
    t = np.arange(1000.0)
    waves = {"FIC1": np.sin(2 * np.pi * t / 50), "LIC2": np.sin(2 * np.pi * t / 51 + 1), "TIC3": _noise(1000)}
    runner = StreamRunner(cfg, mode="inline")
    for name, y in waves.items():
        runner.feed(f"plant/a/{name}/y", encode_samples(t, y + 0.2 * rng.standard_normal(1000)))
    res = runner.close()
    by = {s.loop: s for s in res.summary}
    assert by["FIC1"].diagnosis["shared_with"] == ["LIC2"] and by["LIC2"].diagnosis["shared_with"] == ["FIC1"]
    assert "shared_with" not in (by["TIC3"].diagnosis or {})
    table = summary_table(res.summary)
    assert "diagnosis" in table.splitlines()[0] and "common root cause" in table


def test_assess_takes_op_sp_and_mode_columns_of_a_historian_export(tmp_path, capsys):
    from cpa_stream.cli.main import main

    n = 1200
    rng = np.random.default_rng(4)
    sp = np.r_[np.full(600, 2.0), np.full(600, 3.0)]
    pv = sp + _noise(n, seed=4)
    op = 50 + rng.standard_normal(n)
    mode = np.r_[np.ones(1000), np.zeros(200)]
    rows = "\n".join(f"{k},{pv[k]:.6f},{op[k]:.6f},{sp[k]:.6f},{int(mode[k])}" for k in range(n))
    (tmp_path / "h.csv").write_text("t,FIC1.PV,FIC1.OP,FIC1.SP,FIC1.MODE\n" + rows + "\n")
    rc = main(["assess", str(tmp_path / "h.csv"), "--column", "FIC1.PV", "--op-column", "FIC1.OP", "--sp-column",
               "FIC1.SP", "--mode-column", "FIC1.MODE", "--delay", "2", "--window", "400", "--reps", "49", "--quiet",
               "--json", str(tmp_path / "h.json")])
    assert rc == 3                                     # the manual span is refused: a partial result, said on stderr
    (loop,) = json.loads((tmp_path / "h.json").read_text())["loops"]
    wins = loop["windows"]
    assert [w["assessed_on"] for w in wins] == ["error", "error", None]
    assert any(f.startswith("set-point moved") for f in wins[1]["flags"])
    assert wins[2]["flags"][0].startswith("not assessed: loop not in automatic/cascade")
    assert "window(s) refused" in capsys.readouterr().err
