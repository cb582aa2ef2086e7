"""The (S, J) stiction model against hand-checked valve paths, and the simulator's valve hook."""
from __future__ import annotations

import numpy as np
import pytest

from cpa_stream.errors import InvalidParameterError
from cpa_stream.sim.loop import run_signals, simulate
from cpa_stream.sim.stiction import ChoudhuryValve, apply_stiction, pi_fopdt_loop


def test_linear_valve_is_identity():
    op = np.sin(np.arange(200) / 7.0) + 0.1 * np.arange(200)
    np.testing.assert_array_equal(apply_stiction(op, 0.0, 0.0), op)


def test_sinusoid_through_sticky_valve_hand_checked():
    s, j = 4.0, 1.0
    op = 10 * np.sin(2 * np.pi * np.arange(1000) / 200)
    mv = apply_stiction(op, s, j)
    # moving: mv = op − d (S − J)/2, so the extremes are ±(10 − 1.5)
    assert mv[200:].max() == pytest.approx(8.5, abs=1e-9)
    assert mv[200:].min() == pytest.approx(-8.5, abs=1e-9)
    # after the top the valve stays until the input has come down S from where it stuck
    top = 200 + 50
    stuck = mv[top]
    first_move = top + np.flatnonzero(mv[top:] != stuck)[0]
    assert op[first_move] < 10 - s <= op[first_move - 1]
    # and then it jumps by J (plus however far the sampled input overshot the threshold)
    assert stuck - mv[first_move] == pytest.approx(j + (10 - s - op[first_move]), abs=1e-9)


def test_stop_and_continue_needs_only_j():
    step = ChoudhuryValve(s=2.0, j=0.5).start(1, 1)
    path = [0.0, 3.0, 4.0, 4.0, 4.4, 4.6]   # slip, move, stop, +0.4 < J, +0.6 > J
    mv = [float(step(np.array([[x]]))[0, 0]) for x in path]
    assert mv == pytest.approx([0.0, 2.25, 3.25, 3.25, 3.25, 3.85])


@pytest.mark.parametrize("bad", [{"s": -1.0, "j": 0.0}, {"s": 1.0, "j": float("nan")}])
def test_valve_parameters_checked(bad):
    with pytest.raises(InvalidParameterError, match="expected a finite value >= 0"):
        ChoudhuryValve(**bad)


def test_simulator_with_linear_valve_equals_linear_loop():
    loop = pi_fopdt_loop()
    a = simulate(loop, 800, seed=3, reps=2)
    b = simulate(loop, 800, seed=3, reps=2, valve=ChoudhuryValve(0.0, 0.0))
    np.testing.assert_allclose(b.y, a.y, atol=1e-12)
    np.testing.assert_allclose(b.u, a.u, atol=1e-12)


def test_run_signals_returns_valve_positions_consistent_with_op():
    loop = pi_fopdt_loop(kc=0.6, ti_s=10.0)
    rng = np.random.default_rng(0)
    n = 1500
    v = np.cumsum(rng.standard_normal((1, 1, n)), axis=-1) * 0.02
    r = np.ones_like(v)
    out = run_signals(loop, v, r, np.zeros_like(v), valve=ChoudhuryValve(3.0, 1.0))
    np.testing.assert_allclose(out["mv"][0, 0], apply_stiction(out["u"][0, 0], 3.0, 1.0), atol=1e-12)
    assert np.mean(np.diff(out["mv"][0, 0]) == 0) > 0.5      # the valve spends most time stuck
