"""Every interval formula (T2.13–T2.21) against a hand computation on fixed replicates.

The hand computations use the standard library only (``statistics``), not the
module under test, and the order statistics are picked by literal 1-based ranks
worked out in the comments.
"""
from __future__ import annotations

import statistics
from statistics import NormalDist

import numpy as np
import pytest

from cpa_stream.errors import InsufficientDataError, InvalidParameterError
from cpa_stream.assess.intervals import (
    ALL_METHODS,
    INTERVAL_METHODS,
    bc_normal_interval,
    bc_percentile_interval,
    bootstrap_t_interval,
    check_methods,
    normal_interval,
    percentile_interval,
    summarise,
)

Z975 = 1.959963984540054  # Γ⁻¹(0.975)

# 39 fixed "replicates" (unsorted on purpose); sorted they are REPS_SORTED.
REPS = [1.52, 1.31, 1.77, 1.44, 1.60, 1.38, 1.49, 1.95, 1.41, 1.56, 1.47, 1.63, 1.29,
        1.50, 1.58, 1.35, 1.71, 1.46, 1.53, 1.42, 1.66, 1.39, 1.48, 1.55, 1.82, 1.45,
        1.51, 1.33, 1.62, 1.43, 1.57, 1.68, 1.40, 1.54, 1.36, 1.59, 1.74, 1.47, 1.61]
REPS_SORTED = sorted(REPS)
EST = 1.47  # Φ̂: 14 replicates are strictly below it (1.29 … 1.46), two tie with it


def _location_grid():
    """Grid-bootstrap draws of a pure location family on log(ξ − 1) around EST."""
    from cpa_stream.assess.grid_bootstrap import GridDraws

    u = np.linspace(-2.5, 0.5, 9)
    return GridDraws(u, u[:, None] + np.linspace(-0.4, 0.4, 39)[None, :], np.ones(9, bool))


def test_fixture_facts():
    assert len(REPS) == 39
    assert sum(r < EST for r in REPS) == 14
    assert REPS_SORTED[:4] == [1.29, 1.31, 1.33, 1.35] and REPS_SORTED[-4:] == [1.74, 1.77, 1.82, 1.95]


def test_normal_t2_16():
    se = statistics.stdev(REPS)  # sample std, ddof = 1 (T2.15)
    lo, hi = normal_interval(EST, REPS, 0.95)
    assert lo == pytest.approx(EST - Z975 * se, abs=1e-12)
    assert hi == pytest.approx(EST + Z975 * se, abs=1e-12)


def test_bc_normal_t2_17_shifts_by_bias():
    mean, se = statistics.fmean(REPS), statistics.stdev(REPS)
    bias = mean - EST
    lo, hi = bc_normal_interval(EST, REPS, 0.95)
    assert lo == pytest.approx(EST - bias - Z975 * se, abs=1e-12)
    assert hi == pytest.approx(EST - bias + Z975 * se, abs=1e-12)


def test_percentile_t2_20_integer_ranks():
    # B = 39, α = 0.05: (B+1)α/2 = 1 and (B+1)(1−α/2) = 39 → the extremes
    assert percentile_interval(EST, REPS, 0.95) == (1.29, 1.95)
    # level 0.80: (40)(0.1) = 4 and 36 → 4th and 36th order statistics
    assert percentile_interval(EST, REPS, 0.80) == (1.35, 1.74)


def test_percentile_non_integer_ranks_round_outwards():
    # B = 39, level 0.90: (40)(0.05) = 2 exactly; level 0.85: (40)(0.075) = 3.0; level 0.86: 2.8 → floor 2, ceil 37.2 → 38
    assert percentile_interval(EST, REPS, 0.90) == (REPS_SORTED[1], REPS_SORTED[37])
    assert percentile_interval(EST, REPS, 0.86) == (REPS_SORTED[1], REPS_SORTED[37])
    # B = 40 at 95 %: 41 · 0.025 = 1.025 → rank 1; 41 · 0.975 = 39.975 → rank 40
    reps40 = REPS + [2.10]
    assert percentile_interval(EST, reps40, 0.95) == (1.29, 2.10)


def test_bc_percentile_t2_21():
    # z0 = Γ⁻¹((14 + 2/2)/39) = Γ⁻¹(15/39) = −0.293381 (the two ties with Φ̂ count one half each);
    # α1 = Γ(2z0 − 1.96) = 0.005437 → rank floor(40·0.005437) = 0 → clamped to 1;
    # α2 = Γ(2z0 + 1.96) = 0.915172 → rank ceil(40·0.915172) = ceil(36.61) = 37
    nd = NormalDist()
    z0 = nd.inv_cdf(15 / 39)
    assert z0 == pytest.approx(-0.293381, abs=1e-6)
    assert nd.cdf(2 * z0 + Z975) * 40 == pytest.approx(36.607, abs=1e-3)
    assert bc_percentile_interval(EST, REPS, 0.95) == (1.29, REPS_SORTED[36])
    assert REPS_SORTED[36] == 1.77


def test_bc_percentile_integer_statistic_with_ties():
    # τ_s-like replicates: 10 below, 20 tied with Φ̂ = 6, 9 above. Mid-rank z0 = Γ⁻¹(20/39) = +0.032142,
    # α1 = Γ(0.064284 − 1.959964) = 0.029035 → rank floor(1.16) = 1; α2 = Γ(0.064284 + 1.959964) = 0.978460
    # → rank ceil(39.14) = 40 → clamped to 39. Counting ties as "not below" would give z0 = Γ⁻¹(10/39) < 0.
    reps = [5.0] * 10 + [6.0] * 20 + [8.0] * 9
    assert NormalDist().inv_cdf(20 / 39) == pytest.approx(0.032142, abs=1e-6)
    assert bc_percentile_interval(6.0, reps, 0.95) == (5.0, 8.0)


def test_bc_percentile_shifts_upper_rank_near_the_median():
    # Φ̂ = 1.52 → 20 of 39 below → z0 = Γ⁻¹(20/39) = +0.032142; at 80 %: α1 = Γ(0.0643 − 1.2816) = 0.11175,
    # rank floor(4.47) = 4; α2 = Γ(0.0643 + 1.2816) = 0.91082, rank ceil(36.43) = 37 (percentile: 4 and 36)
    assert bc_percentile_interval(1.52, REPS, 0.80) == (1.35, 1.77)
    assert percentile_interval(1.52, REPS, 0.80) == (1.35, 1.74)


def test_bootstrap_t_t2_18_19():
    se_b = statistics.stdev(REPS)
    se_in = [0.1] * 39
    # T*_j = (x_j − 1.47)/0.1; B = 39 at 95 % picks the extremes: T_max = 4.8, T_min = −1.8
    lo, hi = bootstrap_t_interval(EST, REPS, 0.95, se_inner=se_in)
    assert lo == pytest.approx(EST - 4.8 * se_b, abs=1e-9)
    assert hi == pytest.approx(EST + 1.8 * se_b, abs=1e-9)


def test_bootstrap_t_skips_zero_inner_se():
    se_in = [0.1] * 39
    se_in[REPS.index(1.95)] = 0.0  # the largest replicate gives no T*
    se_b = statistics.stdev(REPS)  # se_B still uses every replicate
    lo, hi = bootstrap_t_interval(EST, REPS, 0.95, se_inner=se_in)
    # 38 T* values: ranks floor(39·0.025) = 0 → 1 and ceil(39·0.975) = ceil(38.025) = 39 → clamped to 38
    assert lo == pytest.approx(EST - 3.5 * se_b, abs=1e-9)  # next largest 1.82 → T = 3.5
    assert hi == pytest.approx(EST + 1.8 * se_b, abs=1e-9)


def test_summarise_bias_se_and_truncation():
    mean, se = statistics.fmean(REPS), statistics.stdev(REPS)
    est = summarise(EST, REPS, methods=ALL_METHODS, se_inner=[0.1] * 39, lower_bound=1.45,
                   inner=REPS[::-1],  # the fdb_* methods take a second level: any one per replicate will do
                   grid=_location_grid())  # and grid its constrained draws
    assert est.bias == pytest.approx(mean - EST, abs=1e-12)  # T2.13
    assert est.bias_corrected == pytest.approx(2 * EST - mean, abs=1e-12)  # T2.14
    assert est.se == pytest.approx(se, abs=1e-12)  # T2.15
    assert est.bias_negligible == (abs(mean - EST) < 0.25 * se)
    assert est.bias_negligible is False  # the bias here is 0.0574 > 0.25 · 0.1457 = 0.0364
    assert set(est.ci) == set(ALL_METHODS)
    assert est.ci["percentile"] == (1.45, 1.95)  # 1.29 truncated up to the bound
    assert all(lo >= 1.45 for lo, _ in est.ci.values())


def test_upper_truncation_for_eta():
    etas = [1.0 / r for r in REPS]
    est = summarise(1 / EST, etas, methods=("percentile", "normal"), upper_bound=0.7)
    assert est.ci["percentile"] == (pytest.approx(1 / 1.95), 0.7)
    assert max(hi for _, hi in est.ci.values()) == 0.7


def test_truncation_at_one_when_replicates_straddle_it():
    reps = np.array(REPS) - 0.45  # lowest replicates now below 1
    est = summarise(1.02, reps, methods=("normal", "percentile"), lower_bound=1.0)
    assert est.ci["percentile"][0] == 1.0 and est.ci["normal"][0] == 1.0


def test_negligible_bias():
    reps = np.array(REPS) - statistics.fmean(REPS) + EST  # mean(Φ*) = Φ̂ exactly
    est = summarise(EST, reps, methods=("normal",))
    assert est.bias == pytest.approx(0, abs=1e-12) and est.bias_negligible


def test_registry_is_keyed_by_the_literal():
    assert tuple(INTERVAL_METHODS) == ALL_METHODS


def test_errors():
    with pytest.raises(InvalidParameterError, match=r"methods: unknown interval method\(s\) \['abc'\]; valid: \['normal'"):
        check_methods(("normal", "abc"))
    with pytest.raises(InvalidParameterError, match="methods: expected at least one of"):
        check_methods(())
    with pytest.raises(InvalidParameterError, match="level: expected a confidence level strictly between 0 and 1, got 95"):
        summarise(EST, REPS, level=95)
    with pytest.raises(InvalidParameterError, match="se_inner: the bootstrap_t method needs the nested-bootstrap"):
        bootstrap_t_interval(EST, REPS, 0.95)
    with pytest.raises(InvalidParameterError, match=r"se_inner: expected shape \(39,\) \(one per replicate\), got \(3,\)"):
        bootstrap_t_interval(EST, REPS, 0.95, se_inner=[0.1, 0.1, 0.1])
    with pytest.raises(InsufficientDataError, match="replicates: at least 2 finite replicates are needed, got 1"):
        normal_interval(EST, [1.0, np.nan, np.inf], 0.95)
    with pytest.raises(InsufficientDataError, match="se_inner: at least 2 replicates with a positive inner se"):
        bootstrap_t_interval(EST, REPS, 0.95, se_inner=[0.0] * 39)


def test_non_finite_replicates_are_excluded():
    with_nan = REPS + [np.nan, np.inf]
    assert percentile_interval(EST, with_nan, 0.95) == percentile_interval(EST, REPS, 0.95)
