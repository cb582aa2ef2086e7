"""Dead time from OP→PV data, and the sensitivity of ξ to the horizon."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cpa_stream.diagnostics.deadtime import estimate_dead_time, harris_sensitivity
from cpa_stream.errors import InvalidParameterError
from cpa_stream.assess.indices import harris_index
from cpa_stream.sim.dither import DitherSpec
from cpa_stream.sim.loop import simulate
from cpa_stream.sim.stiction import pi_fopdt_loop


@pytest.mark.parametrize("delay", [1, 4, 12])
def test_open_loop_delay_exact(delay):
    rng = np.random.default_rng(delay)
    from scipy.signal import lfilter
    op = lfilter([1], [1, -0.7], rng.standard_normal(3000))        # coloured OP: needs the prewhitening
    pv = np.r_[np.zeros(delay), lfilter([0.5], [1, -0.8], op)[:-delay]] + 0.2 * rng.standard_normal(3000)
    est = estimate_dead_time(op, pv, ts_s=10.0, seed=0)
    assert est.estimable and est.delay_samples == delay
    assert est.dead_time_s == pytest.approx(10.0 * (delay - 1))
    assert est.interval[0] <= delay <= est.interval[1]


@pytest.mark.parametrize("dead_time_s, b", [(2.0, 3), (5.0, 6)])
def test_closed_loop_with_setpoint_moves(dead_time_s, b):
    loop = pi_fopdt_loop(dead_time_s=dead_time_s, kc=0.4, ti_s=10.0)
    assert loop.plant.delay_samples()[0, 0] == b
    res = simulate(dataclasses.replace(loop, setpoint_dither=DitherSpec("prbs", 1.0, 10)), 3000, seed=2)
    assert estimate_dead_time(res.u[0], res.y[0], seed=0).delay_samples == b


def test_routine_closed_loop_is_not_identifiable():
    res = simulate(pi_fopdt_loop(), 3000, seed=2)
    est = estimate_dead_time(res.u[0], res.y[0], seed=0)
    assert not est.estimable and est.delay_samples is None and "feedback" in est.reason


def test_no_relation_no_estimate():
    rng = np.random.default_rng(1)
    est = estimate_dead_time(rng.standard_normal(1000), rng.standard_normal(1000), seed=0)
    assert not est.estimable and est.reason.startswith("OP moves too small")


def test_harris_sensitivity_matches_indices():
    from scipy.signal import lfilter
    y = lfilter([1, -0.4], [1, -0.67], np.random.default_rng(3).standard_normal(4000))
    s = harris_sensitivity(y, 3, order=6)
    from cpa_stream.models.ar import fit_ar
    ar = fit_ar(y, order=6, residuals=False).ar[0]
    assert s.delays == (2, 3, 4)
    np.testing.assert_allclose(s.xi, [harris_index(ar, delay_samples=d) for d in (2, 3, 4)])
    assert s.ratio == pytest.approx(max(s.xi) / min(s.xi))
    assert harris_sensitivity(y, 1, order=6).delays == (1, 2)


def test_white_noise_is_insensitive():
    s = harris_sensitivity(np.random.default_rng(0).standard_normal(3000), 3)
    assert not s.warn and s.ratio < 1.1


def test_errors():
    with pytest.raises(InvalidParameterError, match="integer >= 1"):
        harris_sensitivity(np.zeros(100), 0)
    with pytest.raises(InvalidParameterError, match="4·max_lag"):
        estimate_dead_time(np.zeros(100), np.zeros(100))


def test_unfittable_op_gives_a_reason():
    t = np.arange(600)
    est = estimate_dead_time(np.full(600, 5.0), np.sin(t / 9.0))
    assert not est.estimable and est.reason.startswith("OP is constant at 5")
    assert est.to_dict()["dead_time_s"] is None
    frozen_pv = estimate_dead_time(np.random.default_rng(1).standard_normal(600), np.full(600, 2.0))
    assert not frozen_pv.estimable and frozen_pv.reason.startswith("PV is constant at 2")
