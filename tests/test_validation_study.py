"""Truth, coverage study (small CI version) and order study against the reference numbers.

Reference values: tests/data/validation_reference.json (copied from the shared
reference, section A). The CI coverage check uses few windows, so its
tolerances are wide and stated: with M windows the Monte Carlo error of a 95 %
coverage is sqrt(0.95·0.05/M) (2.8 points at M = 60); the bands below are about
±4 of those, wide enough not to flake, narrow enough to catch a broken
interval (a method off by a factor in its se, or centred on the wrong value).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from cpa_stream.assess.bootstrap import AssessmentConfig
from cpa_stream.errors import InvalidParameterError
from cpa_stream.assess.indices import impulse_response
from cpa_stream.sim import get_scenario
from cpa_stream.validation import (CoverageStudyConfig, closed_loop_polynomials, coverage_study, order_study,
                                   scenario_truth)

REF = json.loads((Path(__file__).parent / "data" / "validation_reference.json").read_text())


@pytest.fixture(scope="module")
def truth():
    return scenario_truth(get_scenario("harris-example"), max_order=20)


def test_truth_of_the_harris_example(truth):
    assert truth.xi == pytest.approx(REF["xi"], abs=1e-6)
    assert truth.eta == pytest.approx(REF["eta"], abs=1e-6)
    assert truth.settling_time == REF["settling_time"] and truth.delay_samples == REF["delay_samples"]
    psi = impulse_response(truth.ar, truth.ma, 8)
    np.testing.assert_allclose(psi, REF["psi_0_7"], atol=1e-8)
    for p, v in REF["pseudo_true_xi"].items():
        assert truth.pseudo_true_xi[int(p)] == pytest.approx(v, abs=5e-4)


def test_truth_refuses_loops_it_cannot_solve():
    with pytest.raises(InvalidParameterError, match="expected a SISO loop with a transfer-function controller on y"):
        closed_loop_polynomials(get_scenario("shell-dmc"))
    with pytest.raises(InvalidParameterError, match=r"carries dither; the truth assumes y = ψ a only"):
        closed_loop_polynomials(get_scenario("harris-example", setpoint_dither_variance=0.1))
    with pytest.raises(InvalidParameterError, match="max_order: expected an integer >= 1, got 0"):
        scenario_truth(get_scenario("harris-example"), max_order=0)


@pytest.fixture(scope="module")
def arma_ci():
    """CI version of the ARMA(5,5) route: N = 200, M = 30 windows, B = 39 (ARMA refits cost ~0.2 s a window)."""
    cfg = CoverageStudyConfig(n_values=(200,), mc=30, seed=11, analytic=("normal_method",),
                              assessment=AssessmentConfig(reps=39, model="arma"))
    return coverage_study(cfg)


@pytest.mark.slow
def test_ci_coverage_of_the_arma_route_is_near_nominal(arma_ci):
    res = arma_ci.by_n[200]
    for m in ("normal", "bc_normal", "percentile", "bc_percentile"):
        c = res.methods[m]
        assert c.n == 30 and c.n_failed == 0
        assert abs(c.coverage - 0.95) <= 0.16, (m, c.coverage)  # ±4 MC errors at M = 30
        assert c.coverage_se == pytest.approx(np.sqrt(c.coverage * (1 - c.coverage) / 30))
    # the bootstrap se estimates the true spread of ξ̂ (within 40 %; sd of a var estimate at M=30 is ~26 %)
    true_sd = np.sqrt(res.truth.var)
    assert res.methods["normal"].mean_se_estimate == pytest.approx(true_sd, rel=0.4)
    assert res.methods["normal"].coverage_pseudo_true is None  # ARMA(5,5) contains the true model: no pseudo-truth


@pytest.mark.slow
def test_ci_truth_distribution_matches_the_reference(arma_ci):
    ref = REF["arma55_ml_400reps"]["200"]
    t = arma_ci.by_n[200].truth
    assert t.mean == pytest.approx(ref["mean"], abs=0.08)  # sd(ξ̂)/sqrt(30) ≈ 0.022; CSS vs the reference's ML
    assert 0.4 < t.var / ref["var"] < 2.5


@pytest.mark.slow
def test_ar_route_misses_the_truth_but_covers_its_pseudo_truth():
    """AR-route honesty check (docs/methods.md#arma-estimators): AR(10) intervals at N = 1000 sit below ξ = 1.516, around the AR(10) projection."""
    cfg = CoverageStudyConfig(n_values=(1000,), mc=30, seed=12, assessment=AssessmentConfig(reps=99, order=10))
    res = coverage_study(cfg).by_n[1000]
    for m in ("normal", "percentile", "normal_method", "delta"):
        c = res.methods[m]
        assert c.coverage <= 0.2, (m, c.coverage)
        assert c.coverage_pseudo_true >= 0.8, (m, c.coverage_pseudo_true)
    assert res.order_histogram == {10: 30}


class _MemoryStore:
    def __init__(self):
        self.chunks, self.loads = {}, 0

    def load(self, n, start, stop):
        got = self.chunks.get((n, start, stop))
        self.loads += got is not None
        return got

    def save(self, n, start, stop, records):
        self.chunks[(n, start, stop)] = records


def test_chunking_and_resume_do_not_change_results():
    cfg = CoverageStudyConfig(n_values=(100, 200), mc=6, seed=5, b_grid=(39, 59),
                              assessment=AssessmentConfig(reps=59, order=4))
    whole = coverage_study(cfg, chunk_size=6).to_dict()
    store = _MemoryStore()
    chunked = coverage_study(cfg, chunk_size=4, store=store).to_dict()
    assert len(store.chunks) == 4 and store.loads == 0
    resumed = coverage_study(cfg, chunk_size=4, store=store).to_dict()
    assert store.loads == 4
    for doc in (chunked, resumed):
        for n in ("100", "200"):
            assert doc["by_n"][n]["methods"] == whole["by_n"][n]["methods"]
            assert doc["by_n"][n]["truth"] == whole["by_n"][n]["truth"]
            assert doc["by_n"][n]["by_b"] == whole["by_n"][n]["by_b"]
    assert set(whole["by_n"]["200"]["by_b"]) == {"39", "59"}
    assert whole["true"]["xi"] == pytest.approx(REF["xi"], abs=1e-6)


def test_study_config_errors_are_pinned():
    with pytest.raises(InvalidParameterError, match=r"b_grid: every B' must be <= reps \(99\), got \[49, 199\]"):
        CoverageStudyConfig(b_grid=(49, 199), assessment=AssessmentConfig(reps=99))
    with pytest.raises(InvalidParameterError, match="n_values: expected a non-empty sequence of integers >= 20"):
        CoverageStudyConfig(n_values=(10,))
    with pytest.raises(InvalidParameterError, match="analytic: expected some of"):
        CoverageStudyConfig(analytic=("bootstrap",))
    with pytest.raises(InvalidParameterError, match="the ARMA route has only the normal method"):
        CoverageStudyConfig(assessment=AssessmentConfig(reps=99, model="arma"))
    with pytest.raises(InvalidParameterError, match="assessment: expected an AssessmentConfig, got dict"):
        CoverageStudyConfig(assessment={})
    with pytest.raises(InvalidParameterError, match="arma_method: expected 'css' or 'ml', got 'x'"):
        order_study(n_values=(100,), mc=4, arma_method="x")


def test_order_study_ar10_matches_the_reference_at_n1000():
    ref = REF["ar10_ls_4000reps_n1000"]
    res = order_study(n_values=(1000,), mc=300, fixed_orders=(10,), seed=13).by_n[1000]
    d = res.models["ar(10)"]
    se_mean = np.sqrt(ref["var"] / 300)
    assert d.mean == pytest.approx(ref["mean"], abs=4 * se_mean)
    assert 0.7 < d.var / ref["var"] < 1.4  # sd of a variance estimate at M = 300 is ~8 %
    assert d.quantiles["0.975"] < REF["xi"]  # the whole distribution sits below the truth
    assert res.pseudo_true["ar(10)"] == pytest.approx(REF["pseudo_true_xi"]["10"], abs=5e-4)
    assert sum(res.order_histogram.values()) == 300 and min(res.order_histogram) >= 1


@pytest.mark.slow
def test_ci_coverage_of_the_ar_aic_route_matches_the_full_study():
    """CI version of the default route (M = 60, B = 99, N = 200) against the full study's B' = 99 row.

    Tolerance: 3.5 Monte Carlo errors of an M = 60 coverage (e.g. ±0.18 at 0.79, ±0.08 at 0.97).
    """
    exp = json.loads((Path(__file__).parent / "data" / "validation_ci_expected.json").read_text())
    cfg = CoverageStudyConfig(n_values=(200,), mc=60, seed=21, analytic=(),
                              assessment=AssessmentConfig(reps=99, order="aic"))
    res = coverage_study(cfg).by_n[200]
    for m, c_full in exp["coverage_true"].items():
        c = res.methods[m]
        tol = 3.5 * np.sqrt(c_full * (1 - c_full) / 60)
        assert abs(c.coverage - c_full) <= tol, (m, c.coverage, c_full, tol)


@pytest.mark.slow
def test_bootstrap_t_and_profile_likelihood_paths_count_every_window():
    """Tiny run through the nested bootstrap and the (fragile, costly) profile likelihood on the first windows."""
    cfg = CoverageStudyConfig(n_values=(200,), mc=3, seed=22, profile_windows=1,
                              assessment=AssessmentConfig(reps=39, order=2, nested_reps=4,
                                                          methods=("normal", "bootstrap_t")))
    res = coverage_study(cfg).by_n[200]
    bt = res.methods["bootstrap_t"]
    assert bt.n + bt.n_failed == 3 and bt.mean_se_estimate is not None
    prof = res.methods["profile_likelihood"]
    assert prof.n + prof.n_failed == 1  # only the first profile_windows windows, failures counted
    assert prof.mean_bias_estimate is None and prof.mean_se_estimate is None
