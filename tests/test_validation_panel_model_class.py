"""``model = "auto"`` on the panel: the class-choice count and the panel study's ``--model`` option."""
from __future__ import annotations

import json

import pytest

from cpa_stream.cli.main import main
from cpa_stream.errors import InvalidParameterError
from cpa_stream.validation.panel_model_class import panel_model_choices
from cpa_stream.validation.panel_study import PanelStudyConfig, class_counts, panel_study


def _cfg(**kw) -> PanelStudyConfig:
    return PanelStudyConfig(**{"n_values": (200,), "mc": 3, "reps": 39, "seed": 2, "kilian_methods": (), **kw})


def test_auto_names_each_window_class_and_the_cheap_count_agrees_with_the_study():
    doc = panel_study(_cfg(loops=("thesis-example",), model="auto"))
    (row,) = doc["model_class"]
    assert row["windows"] == 3 and row["arma"] >= 1           # integral action: ARMA on most windows
    (cheap,) = panel_model_choices(("thesis-example",), (200,), mc=3, seed=2)
    assert {k: cheap[k] for k in ("ar", "arma", "failed", "windows")} == {k: row[k] for k in ("ar", "arma", "failed", "windows")}
    assert doc["recommended"]["xi"]["excluded_loops"] == []     # the ARMA route can reach the thesis loop


def test_a_window_that_stays_ar_under_auto_gets_the_ar_route_intervals():
    ar, auto = (panel_study(_cfg(loops=("pi-integrated",), model=m)) for m in ("ar", "auto"))
    assert auto["model_class"][0]["ar"] == 3
    strip = lambda d: [{k: v for k, v in c.items() if k != "cost_ms"} for c in d["cells"]]  # noqa: E731
    assert strip(ar) == strip(auto)


def test_model_option_errors_and_chunk_identity():
    with pytest.raises(InvalidParameterError, match="kilian_methods: Kilian's bootstrap is AR-only"):
        PanelStudyConfig(model="auto")
    with pytest.raises(InvalidParameterError, match="model: expected one of"):
        _cfg(model="var")
    assert "model" not in _cfg().identity() and _cfg(model="auto").identity()["model"] == "auto"
    assert class_counts(["ar(3)", "arma(5,5)", ""]) == {"ar": 1, "arma": 1, "failed": 1, "windows": 3}


def test_cli_choice_only_and_model_auto(tmp_path, capsys):
    out = tmp_path / "c.json"
    assert main(["validate", "panel", "--loops", "pi-integrated,ma-near-unit", "--n", "200", "--mc", "2", "--seed", "1",
                 "--choice-only", "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert [(r["loop"], r["N"], r["windows"]) for r in doc["model_class"]] == [("pi-integrated", 200, 2),
                                                                              ("ma-near-unit", 200, 2)]
    assert "ARMA%" in capsys.readouterr().out
    assert main(["validate", "panel", "--loops", "pi-integrated", "--n", "200", "--mc", "2", "--reps", "39",
                 "--model", "auto", "--no-progress", "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["config"]["model"] == "auto" and doc["config"]["kilian_methods"] == []
    assert "model class" in capsys.readouterr().out
