"""Stiction methods against hand-made shapes and simulated loops with a known (S, J) valve."""
from __future__ import annotations

import numpy as np
import pytest

from cpa_stream.diagnostics.bicoherence import apparent_stiction, bicoherence, fit_ellipse, nonlinearity_test
from cpa_stream.diagnostics.stiction import cross_correlation, curve_fit_test, detect_stiction, horch_test
from cpa_stream.errors import InvalidParameterError
from cpa_stream.sim.stiction import pi_fopdt_loop, simulate_valve_loop

T = np.arange(3000)


def _square_triangle(period=100):
    pv = np.sign(np.sin(2 * np.pi * T / period))
    op = -np.cumsum(pv)
    return op - op.mean(), pv


def test_cross_correlation_lag_of_a_delay():
    rng = np.random.default_rng(0)
    u = rng.standard_normal(2000)
    y = np.r_[np.zeros(5), u[:-5]]
    lags, r = cross_correlation(u, y, 10)
    assert lags[np.argmax(r)] == 5 and r.max() == pytest.approx(1.0, abs=0.01)


@pytest.mark.parametrize("phase_deg, expected", [(0, 0.0), (30, 1 / 3), (60, 2 / 3), (90, 1.0)])
def test_horch_oddness_is_phase_over_90_degrees(phase_deg, expected):
    w = 2 * np.pi / 100
    op = np.sin(w * T)
    pv = -np.sin(w * T - np.deg2rad(phase_deg))          # even (−1 at lag 0) when in phase
    assert horch_test(op, pv).score == pytest.approx(expected, abs=0.02)


def test_horch_removes_known_delay():
    op, pv = np.sin(2 * np.pi * T / 100), -np.sin(2 * np.pi * (T - 20) / 100)   # 20 samples = 72°
    assert horch_test(op, pv).verdict == "stiction"
    assert horch_test(op, pv, delay_samples=20).verdict == "no stiction"


def test_curve_fit_triangle_versus_sine():
    op, _ = _square_triangle()
    assert curve_fit_test(op).score > 0.8
    assert curve_fit_test(np.sin(2 * np.pi * T / 100)).score < 0.2


def test_ellipse_width_hand_checked():
    t = np.linspace(0, 2 * np.pi, 500, endpoint=False)
    # OP amplitude 4, PV lags 30°: chord along OP through the centre 2·4·sin 30° = 4
    chord, extent = apparent_stiction(4 * np.cos(t) + 50, 2 * np.cos(t - np.pi / 6) + 10)
    assert chord == pytest.approx(4.0, rel=1e-6) and extent == pytest.approx(8.0, rel=1e-6)
    assert np.all(np.isnan(fit_ellipse(np.arange(10.0), np.arange(10.0))))   # a line is no ellipse


def test_bicoherence_of_coupled_harmonics():
    rng = np.random.default_rng(1)
    w = 2 * np.pi * 8 / 64                                 # bin 8 of a 64-point segment
    t = np.arange(6400)
    x = np.cos(w * t) + np.cos(2 * w * t) + 0.05 * rng.standard_normal(t.size)
    b = bicoherence(x, nfft=64)
    k = np.flatnonzero((b.f1 == 8 / 64) & (b.f2 == 8 / 64))[0]
    assert b.bic2[k] > 0.9 and np.median(b.bic2) < 0.1
    gauss = [nonlinearity_test(rng.standard_normal(3000)).nonlinear for _ in range(20)]
    assert sum(gauss) <= 2


@pytest.fixture(scope="module")
def loops():
    base = dict(walk_std=0.005, loop=pi_fopdt_loop(kc=1.0, ti_s=8.0))
    return {
        "sticky": simulate_valve_loop(3.0, 1.0, 3000, reps=4, seed=11, **base),
        "aggressive": simulate_valve_loop(0.0, 0.0, 3000, reps=4, seed=12, **{**base, "loop": pi_fopdt_loop(kc=5.0, ti_s=5.0)}),
        "slow sine": simulate_valve_loop(0.0, 0.0, 3000, reps=4, seed=13, sine_amplitude=1.0, sine_period_samples=200, **base),
        "quiet": simulate_valve_loop(0.0, 0.0, 3000, reps=4, seed=14, **base),
    }


def _run(d, k):
    """The verdicts and the OP cycle span; the (S, J) fit has its own tests (test_diagnostics_stiction_size.py)."""
    return detect_stiction(d["op"][k], d["pv"][k], d["sp"][k], estimate_size=False)


def test_sticky_valve_found_by_two_methods(loops):
    for k in range(4):
        r = _run(loops["sticky"], k)
        assert r.likely and r.method("horch1999").verdict == r.method("he2007").verdict == "stiction"
        assert np.isfinite(r.apparent_stiction) and 0 < r.apparent_stiction < 3 * 3.0


@pytest.mark.parametrize("case", ["aggressive", "slow sine", "quiet"])
def test_linear_loops_not_called_sticky(loops, case):
    for k in range(4):
        r = _run(loops[case], k)
        assert not r.likely, r.to_dict()


def test_slow_external_oscillation_is_horchs_false_alarm(loops):
    """Documented limitation: below the integral corner the CCF of a linear loop is odd too."""
    r = _run(loops["slow sine"], 0)
    assert r.method("horch1999").verdict == "stiction" and r.method("he2007").verdict == "no stiction"


def test_stiction_result_to_dict_is_json_safe(loops):
    import json
    d = _run(loops["quiet"], 0).to_dict()
    assert json.loads(json.dumps(d, allow_nan=False)) == d


def test_input_checks():
    with pytest.raises(InvalidParameterError, match="one length"):
        detect_stiction(np.zeros(100), np.zeros(90))
    with pytest.raises(InvalidParameterError, match=">= 64 finite"):
        horch_test(np.r_[np.zeros(99), np.nan], np.zeros(100))


def test_op_cycle_span_estimates_s(loops):
    """The OP travels S between a reversal and the slip: the span of a S = 3 valve's cycle is ≈ 3."""
    spans = [_run(loops["sticky"], k).dead_band for k in range(4)]
    assert np.all(np.abs(np.array(spans) / 3.0 - 1) < 0.15), spans
    assert np.isnan(_run(loops["quiet"], 0).dead_band)


def test_triangle_span_hand_checked():
    op, _ = _square_triangle(100)             # triangle of slope ±1 over 50-sample half cycles: span 50
    assert curve_fit_test(op).apparent_stiction == pytest.approx(50, rel=0.03)
