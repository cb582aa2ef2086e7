"""The (S, J) Hammerstein fit against valves with a known truth, and no estimate on a healthy valve."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from cpa_stream.diagnostics.diagnosis import diagnose_window
from cpa_stream.diagnostics.stiction import detect_stiction
from cpa_stream.diagnostics.stiction_size import fit_stiction_size, replay_valve
from cpa_stream.errors import InvalidParameterError
from cpa_stream.sim.stiction import ValveState, apply_stiction, pi_level_loop, simulate_valve_loop


def test_replay_matches_the_simulator_valve_once_in_step():
    op = 10 * np.sin(2 * np.pi * np.arange(400) / 100)
    out = replay_valve(op, [4.0, 2.0], [1.0, 0.0])
    for row, (s, j) in zip(out, ((4.0, 1.0), (2.0, 0.0))):
        np.testing.assert_allclose(row[100:], apply_stiction(op, s, j)[100:])


def test_valve_state_broadcasts_over_candidates():
    v = ValveState(np.array([1.0, 3.0]), np.array([0.0, 0.0]))
    steps = [v(x).tolist() for x in (0.0, 2.0, 2.5)]
    assert steps == [[0.0, 0.0], [1.5, 0.0], [2.0, 0.0]]


@pytest.mark.parametrize("quantum", [0.0, 0.1])
def test_compiled_replay_equals_the_valve_state_from_either_start(quantum):
    """The compiled replay is :class:`ValveState` stepped per sample, for any start direction (ties included)."""
    rng = np.random.default_rng(1)
    op = signal.lfilter([1], [1, -0.95], rng.standard_normal(1500))
    op = np.round(op / quantum) * quantum if quantum else op
    s = rng.uniform(0.0, 3.0, 20)
    j, d = s * rng.uniform(0.0, 1.0, 20), rng.choice([-1.0, 1.0], 20)
    ref = [ValveState(s, j, direction=x) for x in (1.0, -1.0)]
    ref = np.stack([np.where(d == 1.0, *(v(x) for v in ref)) for x in op], axis=1)
    np.testing.assert_array_equal(replay_valve(op, s, j, d), ref)


def test_closed_loop_j_recovered_where_the_grid_and_arx_10_15_pinned_it_near_zero():
    """Known truth S = 2, J = 1 (one fixed-seed closed-loop window): the refined high-order fit finds J;
    the estimator before (ARX(10, 15) noise model, grid minimum, first-move start) gave J ≈ 0."""
    d = simulate_valve_loop(2.0, 1.0, 3000, seed=4, walk_std=0.005)
    fit = fit_stiction_size(d["op"][0], d["pv"][0], segments=0)
    assert fit.estimable and fit.s == pytest.approx(2.0, rel=0.005) and fit.j == pytest.approx(1.0, abs=0.3)
    old = fit_stiction_size(d["op"][0], d["pv"][0], segments=0, na=10, nb=15, ridge=0, starts="first")
    assert old.j < 0.3 and abs(old.s - 2.0) > abs(fit.s - 2.0)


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
    assert fit.interval == "batch_means" and fit.to_dict()["interval"] == "batch_means"
    lo, hi = fit.s_interval                                            # centred on the window's estimate
    assert hi - fit.s == pytest.approx(fit.s - lo) or lo == 0.0


def test_batch_means_interval_from_the_segment_estimates():
    """``Ŝ ± t_{K−1}·sd/√K`` over the finite segment estimates; fewer than two: none (the profile fallback)."""
    from scipy import stats

    from cpa_stream.diagnostics.stiction_size import _batch_means

    seg = (2.8, 3.1, 3.0)
    half = stats.t.ppf(0.975, 2) * np.std(seg, ddof=1) / np.sqrt(3)
    assert _batch_means(3.0, seg) == pytest.approx((3.0 - half, 3.0 + half))
    assert _batch_means(3.0, (2.8, float("nan"), 3.1))[1] == pytest.approx(
        3.0 + stats.t.ppf(0.975, 1) * np.std((2.8, 3.1), ddof=1) / np.sqrt(2))
    assert _batch_means(3.0, (2.8, float("nan"))) is None and _batch_means(0.1, (0.0, 0.5, 1.0))[0] == 0.0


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
    assert item.estimate is not None and item.estimate.estimable
    assert "J ≈" in item.message and "J may read low" in item.message      # J = S/2 reads 4–12 % of S low
    js = next(i for i in diag.to_dict()["items"] if i["code"] == item.code)
    assert js["estimate"]["s"] == pytest.approx(3.0, rel=0.08)
    assert set(js["estimate"]) >= {"s", "j", "s_interval", "j_interval", "lr_linear", "method"}
    assert all("estimate" not in i for i in diag.to_dict()["items"] if i["code"] != item.code)


@pytest.mark.parametrize("s, j, seed", [(2.0, 1.0, 1), pytest.param(3.0, 1.5, 1, marks=pytest.mark.slow),
                                        pytest.param(0.5, 0.25, 1, marks=pytest.mark.slow)])
def test_a_level_loop_is_fitted_on_the_valve_position(s, j, seed):
    """Integrating plant 0.1 e^{−2s}/s under PI: Δy is regressed on the position m, not Δm (known truth)."""
    d = simulate_valve_loop(s, j, 3000, seed=seed, loop=pi_level_loop(), walk_std=0.005)
    fit = fit_stiction_size(d["op"][0], d["pv"][0], integrating=True, segments=0)
    assert fit.estimable and fit.s == pytest.approx(s, rel=0.02) and fit.j == pytest.approx(j, abs=0.1 * s)


@pytest.mark.slow
def test_a_level_loop_dead_band_has_no_slip_jump_and_a_linear_level_no_estimate():
    d = simulate_valve_loop(2.0, 0.0, 3000, seed=1, loop=pi_level_loop(), walk_std=0.005)
    fit = fit_stiction_size(d["op"][0], d["pv"][0], integrating=True, segments=0)
    assert fit.estimable and fit.s == pytest.approx(2.0, rel=0.05) and fit.j < 0.1
    lin = simulate_valve_loop(0.0, 0.0, 3000, seed=1, loop=pi_level_loop(), walk_std=0.005)
    assert not fit_stiction_size(lin["op"][0], lin["pv"][0], integrating=True, segments=0).estimable


def test_a_barely_moving_candidate_valve_is_no_perfect_fit():
    """A candidate whose replayed position barely moves makes a Gram matrix of rounding noise; its RSS is
    that of the residual (no better than no input), never the difference form's near-zero."""
    d = simulate_valve_loop(2.0, 0.4, 3000, seed=1, reps=2, loop=pi_level_loop(), walk_std=0.005)
    fit = fit_stiction_size(d["op"][1], d["pv"][1], integrating=True, segments=0)
    assert fit.lr_linear < 1e4 and fit.j == pytest.approx(0.4, abs=0.2)      # was 1.9e6 with Ĵ = 1.9


def test_bad_input_is_named():
    with pytest.raises(InvalidParameterError, match="op, pv: expected two 1-D finite arrays"):
        fit_stiction_size(np.zeros(100), np.zeros(100))
    assert fit_stiction_size(np.zeros(300), np.arange(300.0)).reason == "the OP does not move"


def _half_cycle_fits_loop(x, z):
    """The per-half-cycle loop the vectorised He fit replaced (reference)."""
    out = []
    for a, b in zip(z[:-1], z[1:]):
        k = np.arange(int(np.ceil(a)), int(np.floor(b)) + 1)
        if k.size < 4:
            continue
        seg, s = x[k], (k - a) / (b - a)
        sine = np.sin(np.pi * s)
        peak = s[np.argmax(np.abs(seg))]
        tri = np.where(s <= peak, s / max(peak, 1e-9), (1 - s) / max(1 - peak, 1e-9))
        mse = [float(np.mean((seg - (sh @ seg) / (sh @ sh) * sh) ** 2)) for sh in (sine, tri)]
        out.append((mse[0], mse[1], float(np.max(np.abs(seg)))))
    return np.array(out).reshape(-1, 3)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_vectorised_half_cycle_fits_equal_the_loop(seed):
    from cpa_stream.diagnostics.oscillation import zero_crossings
    from cpa_stream.diagnostics.stiction import _half_cycle_fits
    x = signal.lfilter([1], [1, -1.6, 0.8], np.random.default_rng(seed).standard_normal(3000))
    z = zero_crossings(x - x.mean())
    np.testing.assert_allclose(_half_cycle_fits(x - x.mean(), z), _half_cycle_fits_loop(x - x.mean(), z),
                               rtol=1e-9, atol=1e-12)


def _zero_crossings_loop(x, hysteresis):
    """The per-sample loop the vectorised hysteresis crossings replaced (reference)."""
    from cpa_stream.diagnostics.oscillation import zero_crossings
    raw = zero_crossings(x)
    out, state, first, ri = [], None, None, 0
    for b in np.flatnonzero(np.abs(x) > hysteresis):
        sign = x[b] > 0
        if state is None:
            state = sign
        elif sign != state:
            lo = ri
            while ri < raw.size and raw[ri] < b:
                ri += 1
            seg = raw[lo:ri]
            seg = seg[seg > first] if first is not None else seg
            if seg.size:
                out.append(0.5 * (seg[0] + seg[-1]))
            state = sign
        first = b
        while ri < raw.size and raw[ri] < b:
            ri += 1
    return np.asarray(out, dtype=float)


@pytest.mark.parametrize("seed, h", [(0, 0.1), (1, 0.5), (2, 1.0), (3, 0.0001)])
def test_vectorised_hysteresis_crossings_equal_the_loop(seed, h):
    from cpa_stream.diagnostics.oscillation import zero_crossings
    x = signal.lfilter([1], [1, -0.9], np.random.default_rng(seed).standard_normal(2000))
    np.testing.assert_allclose(zero_crossings(x, hysteresis=h), _zero_crossings_loop(x, h))
