"""`cpa-stream simulate --model` → MCAP / CSV → `cpa-stream mismatch`: files, JSON, corrected model, report, recording."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from cpa_stream.cli.main import main
from cpa_stream.config.model_file import load_model

EX = Path(__file__).resolve().parents[1] / "examples"


@pytest.fixture(scope="module")
def siso_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("wf")
    rc = main(["simulate", "--model", str(EX / "siso_imc_model.toml"), "--plant", str(EX / "siso_imc_plant.toml"),
               "--duration", "3000", "--seed", "4", "--mcap", str(d / "run.mcap")])
    assert rc == 0
    rc = main(["mismatch", "--model", str(EX / "siso_imc_model.toml"), "--data", str(d / "run.mcap"), "--seed", "1",
               "--json", str(d / "out.json"), "--report", str(d / "rep.md"), "--out-model", str(d / "fixed.toml"),
               "--save", str(d / "out.rrd")])
    assert rc == 0
    return d


def test_mcap_run_names_dead_time_and_gain_and_writes_the_corrected_model(siso_run):
    doc = json.loads((siso_run / "out.json").read_text())
    effects = {r["effect"]: r for r in doc["findings"]}
    assert set(effects) == {"dead_time", "gain"}            # the plant file: gain 1.3x, dead time +2 s
    # dead time is fitted continuously (issue 17), so it is 2 samples to within its interval, not the integer 2
    lo, hi = effects["dead_time"]["ci"]
    assert lo <= 2 <= hi and effects["dead_time"]["estimate"] == pytest.approx(2, abs=0.05)
    assert effects["dead_time"]["direction"] == "under"
    lo, hi = effects["gain"]["ci"]
    assert lo <= 1.3 <= hi and effects["gain"]["direction"] == "under"
    fixed = load_model(siso_run / "fixed.toml")
    el = fixed.elements[(0, 0)]
    assert el.dead_time_s == pytest.approx(4.0, abs=0.05) and el.gain == pytest.approx(2.6, rel=0.03)
    assert doc["gap"]["variance_reduction"]["y"] > 0.5


def test_report_and_recording(siso_run):
    md = (siso_run / "rep.md").read_text()
    assert "| y←u | mismatch | gain |" in md and "![Prediction error before/after (held out)](rep_eps.png)" in md
    for png in ("rep_eps.png", "rep_theta.png"):
        assert (siso_run / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    from rerun.chunk import RrdReader

    paths = {c.entity_path for c in RrdReader(str(siso_run / "out.rrd")).stream().to_chunks()}
    assert {"/mismatch/y__u/theta", "/mismatch/y__u/theta/ci_low", "/mismatch/gap/y/eps_after", "/mismatch/result", "/events"} <= paths


def test_csv_mimo_missing_interaction(tmp_path, capsys):
    from cpa_stream.config.model_file import write_model
    from cpa_stream.mismatch.workflow.cases import draw_case

    case = draw_case(12, kind="missing_interaction", n_samples=3000)
    write_model(case.model, tmp_path / "model.toml")
    d = case.data
    cols = {"t": np.arange(d.n) * d.ts_s, **{o: d.y[i] for i, o in enumerate(case.model.outputs)},
            **{u: d.u[j] for j, u in enumerate(case.model.inputs)}, **{f"ud:{u}": d.ud[j] for j, u in enumerate(case.model.inputs)}}
    rows = np.column_stack(list(cols.values()))
    np.savetxt(tmp_path / "data.csv", rows, delimiter=",", header=",".join(cols), comments="", fmt="%.10g")
    capsys.readouterr()
    rc = main(["mismatch", "--model", str(tmp_path / "model.toml"), "--data", str(tmp_path / "data.csv"), "--seed", "2", "--json", "-"])
    assert rc == 0
    doc = json.loads(capsys.readouterr().out)
    (t,) = case.truth
    named = [r for r in doc["findings"] if r["effect"] != "none"]
    assert [(r["output"], r["input"], r["effect"]) for r in named] == [
        (case.model.outputs[t.i], case.model.inputs[t.j], "missing_interaction")]


@pytest.mark.parametrize("argv, match", [
    (["mismatch", "--model", "{bad}", "--data", "{csv}"], r"unknown key\(s\) \['oops'\]"),
    (["mismatch", "--model", str(EX / "siso_imc_model.toml"), "--data", "{csv}"], r"no column 'u'"),
    (["mismatch", "--model", str(EX / "siso_imc_model.toml"), "--data", "{csv}", "--holdout", "0.95"],
     r"--holdout: expected a fraction in \[0, 0.9\), got 0.95"),
    (["simulate", "harris-example", "--model", str(EX / "siso_imc_model.toml"), "--duration", "10", "--json", "-"],
     r"SCENARIO / --model: give exactly one"),
    (["simulate", "--model", str(EX / "siso_imc_model.toml"), "--mismatch", "G11:gain=2", "--duration", "10", "--json", "-"],
     r"--mismatch / --param: scenario options"),
], ids=["model-key", "data-column", "holdout", "scenario-and-model", "model-and-mismatch"])
def test_bad_input_exits_2_with_the_reason(tmp_path, capsys, argv, match):
    import re

    bad = tmp_path / "bad.toml"
    bad.write_text((EX / "siso_imc_model.toml").read_text() + "oops = 1\n")
    csv = tmp_path / "d.csv"
    csv.write_text("t,y,ud:u\n0,1,0.5\n1,2,-0.5\n")
    argv = [a.replace("{bad}", str(bad)).replace("{csv}", str(csv)) for a in argv]
    assert main(argv) == 2
    assert re.search(match, capsys.readouterr().err)
