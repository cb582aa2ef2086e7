"""The validation panel: loop properties, truth against brute-force simulation, the panel study and its CLI."""
from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.signal import lfilter

from cpa_stream.cli.main import main
from cpa_stream.errors import InvalidParameterError
from cpa_stream.validation.panel import (PANEL, draw_innovations, get_loop, panel_burn_in, panel_truth,
                                         panel_windows)
from cpa_stream.validation.panel_study import PanelStudyConfig, panel_study, recommend


def _psi(loop, n=600):
    impulse = np.zeros(n)
    impulse[0] = 1.0
    return lfilter(loop.ma, loop.ar, impulse)


def _damping(z):
    lnr, th = np.log(abs(z)), abs(np.angle(z))
    return -lnr / np.hypot(lnr, th)


def test_the_panel_has_the_loops_issue_15_asks_for():
    assert len(PANEL) >= 8
    th = get_loop("thesis-example")
    assert np.min(np.abs(np.abs(np.roots(th.ma)) - 1.0)) < 1e-9          # integral action: unit-circle MA zero
    assert get_loop("pi-integrated").ma == (1.0,)                           # pure AR: AR route consistent
    assert 0.95 <= np.abs(get_loop("sluggish").poles).max() <= 0.99
    osc = get_loop("oscillating").poles
    dom = osc[np.argmax(np.abs(osc))]
    assert abs(dom.imag) > 0 and 0.1 <= _damping(dom) <= 0.3
    assert 0.9 <= np.abs(np.roots(get_loop("ma-near-unit").ma)).max() <= 0.98
    assert 10 <= get_loop("long-dead-time").delay_samples <= 20
    assert {get_loop("student-t").innovations, get_loop("skewed").innovations} == {"student_t4", "skewed"}
    assert "panel_te_fit.py" in get_loop("te-reactor-temperature").provenance
    for loop in PANEL.values():
        assert np.all(np.abs(loop.poles) < 1.0), loop.name


@pytest.mark.parametrize("name", list(PANEL))
def test_settling_time_is_the_last_lag_above_the_threshold(name):
    loop = get_loop(name)
    psi = _psi(loop)
    above = np.nonzero(psi**2 > 0.3**2)[0]
    assert panel_truth(loop).settling_time == (above[-1] + 1 if above.size else 0)


def _brute_force_xi(loop, n, seed):
    rng = np.random.default_rng(seed)
    burn = panel_burn_in(loop)
    e = draw_innovations(rng, loop.innovations, (burn + n,))
    y = lfilter(loop.ma, loop.ar, e)[burn:]
    y_mv = lfilter(_psi(loop)[: loop.delay_samples], [1.0], e)[burn:]   # the minimum-variance part Σ_{i<b} ψ_i a_{t−i}
    return float(np.var(y) / np.var(y_mv))


@pytest.mark.parametrize("name", list(PANEL))
def test_truth_matches_a_long_simulation(name):
    loop = get_loop(name)
    assert _brute_force_xi(loop, 200_000, 1) == pytest.approx(panel_truth(loop).xi, rel=0.08)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["sluggish", "long-dead-time", "student-t", "skewed"])
def test_truth_matches_a_very_long_simulation(name):
    loop = get_loop(name)
    assert _brute_force_xi(loop, 3_000_000, 2) == pytest.approx(panel_truth(loop).xi, rel=0.025)


@pytest.mark.parametrize("law", ["gaussian", "student_t4", "skewed"])
def test_innovations_have_zero_mean_and_unit_variance(law):
    e = draw_innovations(np.random.default_rng(3), law, (400_000,))
    assert abs(e.mean()) < 0.01 and e.var() == pytest.approx(1.0, rel=0.03)


def test_windows_are_one_block_reproducible_and_stationary():
    loop = get_loop("sluggish")
    a = panel_windows(loop, 300, 4, seed=5)
    assert a.shape == (4, 300) and np.array_equal(a, panel_windows(loop, 300, 4, seed=5))
    assert panel_burn_in(loop) >= np.log(1e-10) / np.log(0.969)


def test_errors():
    with pytest.raises(InvalidParameterError, match=r"loop: expected one of \['thesis-example'"):
        get_loop("nope")
    with pytest.raises(InvalidParameterError, match="innovations: expected 'gaussian'"):
        draw_innovations(np.random.default_rng(0), "cauchy", (3,))
    with pytest.raises(InvalidParameterError, match="methods: 'bootstrap_t' needs a nested bootstrap"):
        PanelStudyConfig(methods=("bootstrap_t",))


def _cell(method, n, cov, below, above):
    return {"loop": "x", "N": n, "statistic": "xi", "method": method, "coverage": cov, "mc_se": 0.01,
            "miss_below": below, "miss_above": above, "mean_width": 1.0, "windows": 1000, "n_failed": 0, "cost_ms": 1.0}


def test_recommend_ranks_by_worst_shortfall_then_spread_and_counts_cells_on_target():
    cells = [_cell("a", 500, 0.95, 0.025, 0.025), _cell("a", 200, 0.93, 0.035, 0.035),
             _cell("b", 500, 0.95, 0.05, 0.0), _cell("b", 200, 0.95, 0.025, 0.025),   # 500: misses one-sided
             _cell("c", 500, 0.90, 0.05, 0.05), _cell("c", 200, 0.99, 0.005, 0.005)]
    rec = recommend(cells)["xi"]
    assert rec["method"] == "b" and rec["cells_on_target"] == 1 and rec["worst_shortfall"] == 0.0
    assert recommend(cells)["xi"] != recommend([c for c in cells if c["method"] != "b"])["xi"]
    assert recommend([c for c in cells if c["method"] != "b"])["xi"]["cells_on_target"] == 2
    other = [dict(c, loop="bad", coverage=0.2, miss_below=0.8, miss_above=0.0) for c in cells if c["method"] == "b"]
    assert recommend(cells + other, exclude=("bad",))["xi"]["method"] == "b"


def test_the_thesis_loop_is_the_only_one_the_ar_route_cannot_reach():
    from cpa_stream.validation.panel_study import MODEL_CLASS_GAP, model_class_gap

    gaps = {name: model_class_gap(panel_truth(loop)) for name, loop in PANEL.items()}
    assert [n for n, g in gaps.items() if g > MODEL_CLASS_GAP] == ["thesis-example"]


def test_panel_study_resumes_from_chunks_to_the_same_numbers(tmp_path):
    args = ["validate", "panel", "--loops", "pi-integrated,te-reactor-temperature", "--n", "200", "--mc", "4",
            "--reps", "39", "--chunk-size", "2", "--seed", "3", "--no-progress", "--chunk-dir", str(tmp_path / "c")]
    assert main(args + ["--json", str(tmp_path / "a.json")]) == 0
    assert len(list((tmp_path / "c").glob("pi-integrated_n200_*.json"))) == 2
    assert main(args + ["--json", str(tmp_path / "b.json")]) == 0
    a, b = (json.loads((tmp_path / f).read_text()) for f in ("a.json", "b.json"))
    strip = lambda d: [{k: v for k, v in c.items() if k != "cost_ms"} for c in d["cells"]]  # noqa: E731
    assert strip(a) == strip(b) and a["recommended"]["xi"]["method"] in {c["method"] for c in a["cells"]}
    direct = panel_study(PanelStudyConfig(loops=("pi-integrated",), n_values=(200,), mc=4, reps=39, seed=3))
    assert strip(direct) == [c for c in strip(a) if c["loop"] == "pi-integrated"]


def test_validate_coverage_accepts_every_panel_loop(tmp_path):
    out = tmp_path / "cov.json"
    assert main(["validate", "coverage", "--scenario", "long-dead-time", "--n", "200", "--mc", "3", "--reps", "39",
                 "--methods", "percentile,basic_log", "--no-progress", "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["true"]["xi"] == pytest.approx(panel_truth(get_loop("long-dead-time")).xi)
    assert set(doc["recommended"]) == {"xi", "settling_time"}


def test_a_larger_mc_extends_a_study_window_for_window(tmp_path):
    base = ["validate", "panel", "--loops", "student-t", "--n", "200", "--reps", "39", "--chunk-size", "2",
            "--seed", "4", "--no-progress", "--kilian-methods", "", "--chunk-dir", str(tmp_path / "c")]
    assert main(base + ["--mc", "2", "--json", str(tmp_path / "a.json")]) == 0
    first = json.loads((tmp_path / "c" / "student-t_n200_000000-000002.json").read_text())
    assert main(base + ["--mc", "4", "--json", str(tmp_path / "b.json")]) == 0
    direct = panel_study(PanelStudyConfig(loops=("student-t",), n_values=(200,), mc=4, reps=39, seed=4,
                                          kilian_methods=()))
    b = json.loads((tmp_path / "b.json").read_text())
    assert [c["coverage"] for c in b["cells"]] == [c["coverage"] for c in direct["cells"]]
    assert json.loads((tmp_path / "c" / "student-t_n200_000000-000002.json").read_text()) == first
