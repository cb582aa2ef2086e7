"""The (S, J) Hammerstein fit against valves with a known truth, and no estimate on a healthy valve."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from cpa_stream.diagnostics.diagnosis import diagnose_window
from cpa_stream.diagnostics.stiction import detect_stiction
from cpa_stream.diagnostics.stiction_size import fit_stiction_size, replay_valve
from cpa_stream.errors import InvalidParameterError
from cpa_stream.sim.stiction import ValveState, apply_stiction, simulate_valve_loop


def test_replay_matches_the_simulator_valve_once_in_step():
    op = 10 * np.sin(2 * np.pi * np.arange(400) / 100)
    out = replay_valve(op, [4.0, 2.0], [1.0, 0.0])
    for row, (s, j) in zip(out, ((4.0, 1.0), (2.0, 0.0))):
        np.testing.assert_allclose(row[100:], apply_stiction(op, s, j)[100:])


def test_valve_state_broadcasts_over_candidates():
    v = ValveState(np.array([1.0, 3.0]), np.array([0.0, 0.0]))
    steps = [v(x).tolist() for x in (0.0, 2.0, 2.5)]
    assert steps == [[0.0, 0.0], [1.5, 0.0], [2.0, 0.0]]


def _open_loop(s, j, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(3000)
    op = 3 * np.sin(2 * np.pi * t / 80) + 0.05 * np.cumsum(rng.standard_normal(t.size)) + 0.05 * rng.standard_normal(t.size)
    a = np.exp(-0.1)                                       # e^{−2s}/(10s+1) at Ts = 1 s
    pv = signal.lfilter([0, 0, 0, 1 - a], [1, -a], apply_stiction(op, s, j))
    return op, pv + 0.03 * signal.lfilter([1], [1, -0.8], rng.standard_normal(t.size))


@pytest.mark.parametrize("s, j", [(3.0, 1.5), (2.0, 1.0), (3.0, 0.6)])
def test_open_loop_recovers_s_and_j(s, j):
    fit = fit_stiction_size(*_open_loop(s, j), segments=0)
    assert fit.estimable
    assert fit.s == pytest.approx(s, rel=0.06) and fit.j == pytest.approx(j, abs=0.1 * s)


@pytest.mark.slow
@pytest.mark.parametrize("s, j", [(3.0, 1.5), (2.0, 0.4)])
def test_closed_loop_s_within_a_few_percent_and_intervals_bracket_it(s, j):
    d = simulate_valve_loop(s, j, 3000, seed=3, walk_std=0.005)
    fit = fit_stiction_size(d["op"][0], d["pv"][0])
    assert fit.estimable and fit.s == pytest.approx(s, rel=0.08)
    assert fit.s_interval[0] <= fit.s <= fit.s_interval[1] and fit.j_interval[0] <= fit.j <= fit.j_interval[1]
    assert 0.0 <= fit.j <= fit.s and len(fit.j_segments) == 3
    assert "S ≈" in fit.describe() and fit.to_dict()["j_interval"][1] >= fit.j


def test_healthy_valve_gets_no_estimate():
    d = simulate_valve_loop(0.0, 0.0, 3000, seed=4, walk_std=0.005)
    fit = fit_stiction_size(d["op"][0], d["pv"][0], segments=0)
    assert not fit.estimable and np.isnan(fit.j) and "linear" in fit.reason
    r = detect_stiction(d["op"][0], d["pv"][0], d["sp"][0])
    assert not r.likely and r.size is None and r.to_dict()["size"] is None


def test_estimate_reaches_the_diagnosis_item_and_its_json():
    d = simulate_valve_loop(3.0, 1.5, 3000, seed=0, walk_std=0.005)
    diag = diagnose_window(d["pv"][0], op=d["op"][0], sp=d["sp"][0], delay_samples=3)
    item = next(i for i in diag.items if i.code in ("stiction", "stiction_possible"))
    assert item.estimate is not None and item.estimate.estimable and "J ≈" in item.message
    js = next(i for i in diag.to_dict()["items"] if i["code"] == item.code)
    assert js["estimate"]["s"] == pytest.approx(3.0, rel=0.08)
    assert set(js["estimate"]) >= {"s", "j", "s_interval", "j_interval", "lr_linear", "method"}
    assert all("estimate" not in i for i in diag.to_dict()["items"] if i["code"] != item.code)


def test_bad_input_is_named():
    with pytest.raises(InvalidParameterError, match="op, pv: expected two 1-D finite arrays"):
        fit_stiction_size(np.zeros(100), np.zeros(100))
    assert fit_stiction_size(np.zeros(300), np.arange(300.0)).reason == "the OP does not move"
