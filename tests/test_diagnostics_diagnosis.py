"""The ordered per-loop diagnosis and its JSON form."""
from __future__ import annotations

import json

import numpy as np
import pytest

from cpa_stream.diagnostics.diagnosis import diagnose_loop, diagnose_plant, diagnose_window
from cpa_stream.diagnostics.oscillation import detect_oscillation
from cpa_stream.assess.validity import check_validity
from cpa_stream.sim.stiction import pi_fopdt_loop, simulate_valve_loop

RNG = np.random.default_rng(5)


def _json_round_trip(d):
    js = d.to_dict()
    assert json.loads(json.dumps(js, allow_nan=False)) == js
    return js


def test_frozen_sensor_first_and_not_assessable():
    d = diagnose_window(np.full(800, 12.0), op=RNG.standard_normal(800), name="FIC1", xi=3.0)
    assert d.codes()[0] == "frozen" and not d.assessable
    assert "sluggish" not in d.codes()                    # no tuning advice on a dead window
    assert _json_round_trip(d)["primary"].startswith("sensor frozen")


def test_not_controlling_op_saturated():
    """The issue's case: PV ≈ 0 against SP 2.5, OP wound up to 80 %."""
    pv = 1e-3 * RNG.standard_normal(1000)
    op = np.r_[50 + RNG.standard_normal(100), np.full(900, 80.0)]
    d = diagnose_window(pv, op=op, sp=np.full(1000, 2.5), name="TIC7", xi=2.2)
    assert d.primary.startswith("not controlling: OP saturated")


def test_sticky_loop_diagnosis_orders_valve_then_oscillation():
    sim = simulate_valve_loop(3.0, 1.0, 3000, seed=21, walk_std=0.005, loop=pi_fopdt_loop(kc=1.0, ti_s=8.0))
    d = diagnose_window(sim["pv"][0], op=sim["op"][0], sp=sim["sp"][0], name="FIC101", ts_s=10.0,
                        delay_samples=3, xi=6.0)
    assert d.codes()[:2] == ("stiction", "oscillation")
    assert d.primary == "check valve: stiction likely"
    assert d.items[0].value == pytest.approx(3.0, rel=0.15)           # the dead band S of the valve
    assert "sluggish" not in d.codes()
    _json_round_trip(d)


def test_sluggish_from_numbers():
    from scipy.signal import lfilter
    y = lfilter([1], [1, -0.95], RNG.standard_normal(2000))
    d = diagnose_loop("LIC3", validity=check_validity(y), oscillation=detect_oscillation(y), xi=8.0)
    assert d.primary == "retune: sluggish"
    d2 = diagnose_loop("LIC3", xi=1.2, settling_time_s=900.0, settling_limit_s=300.0)
    assert d2.codes() == ("sluggish",)


def test_healthy_loop_is_ok():
    y = RNG.standard_normal(2000)
    d = diagnose_window(y, op=RNG.standard_normal(2000), name="PIC1", xi=1.1, delay_samples=2)
    assert d.codes() == ("ok",) and d.primary == "no action"


def test_plant_wide_shared_oscillation_message():
    t = np.arange(2000)
    loops = {n: {"pv": np.sin(2 * np.pi * t / p) + 0.3 * RNG.standard_normal(2000), "ts_s": 10.0}
             for n, p in (("FIC101", 72), ("LIC204", 70), ("XIC9", 73.5), ("TIC3", 9))}
    out = diagnose_plant(loops)
    assert out["FIC101"].items[0].message == "oscillation at 12 min shared with LIC204, XIC9"
    assert "shared" not in out["TIC3"].items[0].message
    assert out["TIC3"].items[0].value == pytest.approx(90.0, rel=0.05)


@pytest.mark.parametrize("n", [64, 97, 200])
@pytest.mark.parametrize("kind", ["constant", "pure sine", "step", "noise"])
def test_awkward_windows_always_diagnosed(kind, n):
    t = np.arange(n)
    op = {"constant": np.full(n, 5.0), "pure sine": np.sin(t / 15.0), "step": (t >= n // 2) * 1.0,
          "noise": RNG.standard_normal(n)}[kind]
    d = diagnose_window(-op if kind != "constant" else np.full(n, 1.0), op=op, delay_samples=2, xi=3.0)
    assert d.items and d.primary
    _json_round_trip(d)
