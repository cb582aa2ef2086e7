"""model = "auto": AR or ARMA per window by BIC on a common sample (cpa_stream.models.model_class)."""
from __future__ import annotations

import json

import numpy as np
from scipy.signal import lfilter

from cpa_stream.assess.assessment import AssessmentConfig, assess_window
from cpa_stream.assess.bootstrap import residual_bootstrap
from cpa_stream.config import Defaults, config_from_dict
from cpa_stream.models.model_class import choose_model_class
from cpa_stream.models.model_select import select_model


def _harris(n, seed):
    """The thesis example ψ = C/A (integral action: C has a zero on the unit circle)."""
    ctrl_den = np.array([0.33, -0.1, 0.0, 0.0, -0.23])
    num = np.convolve([1, -0.4], ctrl_den)
    den = np.convolve([1, -0.67], ctrl_den) + np.r_[0, 0, 0, 0, 0.33 * 0.7, -0.33 * 0.47]
    a = np.random.default_rng(seed).normal(0.0, 0.6, n + 500)
    return lfilter(num / num[0], den / den[0], a)[500:]


def _ar1(n, seed):
    return lfilter([1.0], [1.0, -0.8], np.random.default_rng(seed).standard_normal(n + 300))[300:]


def test_integral_action_loop_chooses_arma():
    c = choose_model_class(_harris(1000, 1), max_order=20, arma_order=(5, 5))
    assert c.model == "arma" and c.name == "arma(5,5)"
    assert c.bic_arma < c.bic_ar and c.hold_back == max(c.ar_order, 5) and c.nobs == 1000 - c.hold_back


def test_ar_loop_chooses_ar():
    c = choose_model_class(_ar1(1000, 2), max_order=20, arma_order=(5, 5))
    assert c.model == "ar" and c.name == f"ar({c.ar_order})" and c.bic_ar < c.bic_arma


def test_criteria_are_select_model_bic_on_the_common_sample():
    y = _harris(600, 3)
    c = choose_model_class(y, max_order=12, arma_order=(2, 2), order=6)
    ref = select_model(y, [("ar", 6), ("arma", (2, 2))], ic="bic")
    assert c.ar_order == 6 and (c.bic_ar, c.bic_arma) == tuple(ref.criterion[0])
    assert c.model == ("arma" if ref.best[0] == 1 else "ar")


def test_window_too_short_for_the_arma_candidate_stays_ar():
    c = choose_model_class(_ar1(30, 4), max_order=3, arma_order=(5, 5))
    assert c.model == "ar" and np.isnan(c.bic_arma)


def test_auto_bootstrap_runs_the_chosen_route_and_reports_it():
    cfg = AssessmentConfig(reps=39, model="auto", methods=("percentile",))
    res = residual_bootstrap(_harris(1000, 1), delay_samples=4, config=cfg, seed=0)
    assert res.model == "arma(5,5)" and res.model_choice.model == "arma" and res.ma.size == 6
    ar_only = residual_bootstrap(_harris(1000, 1), delay_samples=4, config=AssessmentConfig(
        reps=39, model="arma", methods=("percentile",)), seed=0)
    np.testing.assert_array_equal(res.replicates["xi"], ar_only.replicates["xi"])  # the same ARMA route
    res_ar = residual_bootstrap(_ar1(800, 5), delay_samples=2, config=cfg, seed=0)
    assert res_ar.model == f"ar({res_ar.order})" and res_ar.model_choice.model == "ar"


def test_window_record_names_the_chosen_class():
    w = assess_window(_ar1(800, 6), delay_samples=2, config=AssessmentConfig(reps=39, model="auto"), seed=1)
    d = json.loads(json.dumps(w.to_dict()))
    assert d["model"] == f"ar({d['order']})"
    assert d["diagnostics"]["model_rule"] == "bic" and d["diagnostics"]["reselect_order"] is True
    assert d["diagnostics"]["bic_ar"] < d["diagnostics"]["bic_arma"]


def test_auto_is_the_pipeline_default_and_parses():
    assert Defaults().model == "auto"
    loop = {"name": "L", "y": "a/y", "ts_s": 1.0, "delay_samples": 2, "model": "auto"}
    cfg = config_from_dict({"defaults": {"model": "ar"}, "loop": [loop]})
    assert cfg.loops[0].model == "auto"


def test_validate_coverage_accepts_auto(capsys):
    from cpa_stream.cli.main import main

    rc = main(["validate", "coverage", "--model", "auto", "--arma-order", "2,1", "--n", "200", "--mc", "2",
               "--reps", "39", "--seed", "1", "--no-progress", "--json", "-"])
    doc = json.loads(capsys.readouterr().out)
    assert rc == 0 and "delta" not in doc["by_n"]["200"]["methods"]
