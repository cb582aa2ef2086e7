"""`cpa-stream validate coverage|order`: the JSON of docs/formats.md#coverage-document, resumable chunk directory, outputs, bad input."""
from __future__ import annotations

import json

import pytest

from cpa_stream.cli.main import main

SMALL = ["validate", "coverage", "--model", "ar", "--n", "100,200", "--mc", "4", "--reps", "39", "--order", "4", "--seed", "3",
         "--no-progress"]


def _run(argv, capsys):
    rc = main(argv)
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_coverage_json_has_the_design_shape(tmp_path, capsys):
    rc, out, _ = _run(SMALL + ["--json", "-", "--b-grid", "39"], capsys)
    assert rc == 0
    doc = json.loads(out)
    assert doc["scenario"] == "harris-example"
    assert doc["true"]["xi"] == pytest.approx(1.516078, abs=1e-6) and doc["true"]["settling_time"] == 6
    assert set(doc["by_n"]) == {"100", "200"}
    d = doc["by_n"]["200"]
    assert set(d["truth"]) >= {"mean", "var", "quantiles"} and set(d["truth"]["quantiles"]) == {"0.025", "0.5", "0.975"}
    assert set(d["methods"]) == {"normal", "bc_normal", "percentile", "bc_percentile", "normal_method", "delta"}
    for c in d["methods"].values():
        assert set(c) >= {"coverage", "coverage_se", "mean_width", "mean_bias_estimate", "mean_se_estimate"}
        assert 0.0 <= c["coverage"] <= 1.0
    assert d["methods"]["delta"]["mean_bias_estimate"] is None  # analytic methods have no bias estimate
    assert set(d["settling_time"]["methods"]) == {"normal", "bc_normal", "percentile", "bc_percentile"}
    assert set(d["by_b"]) == {"39"} and sum(d["order_histogram"].values()) == 4


def test_chunk_dir_resumes_and_refuses_other_settings(tmp_path, capsys):
    chunks = tmp_path / "chunks"
    args = SMALL + ["--chunk-dir", str(chunks), "--chunk-size", "2", "--json", str(tmp_path / "a.json")]
    assert _run(args, capsys)[0] == 0
    files = sorted(p.name for p in chunks.iterdir())
    assert files == ["n100_000000-000002.json", "n100_000002-000004.json", "n200_000000-000002.json",
                     "n200_000002-000004.json", "study.json"]
    # resume: a chunk's windows are read back, not recomputed; tamper with one to prove it is read
    path = chunks / "n200_000000-000002.json"
    recs = json.loads(path.read_text())
    recs[0]["estimate"]["xi"] = 99.0
    path.write_text(json.dumps(recs))
    assert _run(args[:-1] + [str(tmp_path / "b.json")], capsys)[0] == 0
    a, b = (json.loads((tmp_path / f"{k}.json").read_text()) for k in "ab")
    assert b["by_n"]["200"]["truth"]["mean"] > a["by_n"]["200"]["truth"]["mean"] + 20
    assert b["by_n"]["100"]["truth"] == a["by_n"]["100"]["truth"]
    rc, _, err = _run([x if x != "39" else "49" for x in args], capsys)
    assert rc == 2 and "--chunk-dir" in err and "different settings (reps)" in err


def test_bad_input_exits_2_with_the_reason(capsys):
    rc, _, err = _run(["validate", "coverage", "--n", "10x", "--mc", "4"], capsys)
    assert rc == 2 and "--n: expected comma-separated integers, got '10x'" in err
    rc, _, err = _run(SMALL + ["--methods", "normal,bogus"], capsys)
    assert rc == 2 and "--methods: unknown method(s) ['bogus']" in err
    rc, _, err = _run(SMALL + ["--methods", "delta"], capsys)
    assert rc == 2 and "--methods: expected at least one bootstrap method" in err
    rc, _, err = _run(SMALL + ["--arma-order", "5"], capsys)
    assert rc == 2 and "--arma-order: expected P,Q, got '5'" in err
    rc, _, err = _run(["validate", "order", "--n", "100", "--mc", "4", "--arma", "5"], capsys)
    assert rc == 2 and "--arma: expected P,Q, got '5'" in err
    rc, _, err = _run(SMALL + ["--model", "arma", "--methods", "normal,delta"], capsys)
    assert rc == 2 and "the ARMA route has only the normal method" in err


@pytest.mark.slow
def test_order_study_table_recording_and_plots(tmp_path, capsys):
    rrd, plots = tmp_path / "o.rrd", tmp_path / "plots"
    rc, out, _ = _run(["validate", "order", "--n", "200", "--mc", "20", "--fixed", "10", "--seed", "1",
                       "--save", str(rrd), "--plot", str(plots), "--json", str(tmp_path / "o.json")], capsys)
    assert rc == 0 and "ar(10)" in out and "AIC orders:" in out
    doc = json.loads((tmp_path / "o.json").read_text())
    assert doc["by_n"]["200"]["models"]["ar(10)"]["pseudo_true"] == pytest.approx(1.299, abs=5e-4)
    assert rrd.stat().st_size > 0
    assert sorted(p.name for p in plots.iterdir()) == ["order_orders_n200.png", "order_vs_n.png"]


def test_coverage_recording_holds_the_document(tmp_path, capsys):
    from rerun.chunk import RrdReader  # noqa: F401 - reading back needs only the chunk reader

    rrd = tmp_path / "c.rrd"
    assert _run(SMALL + ["--save", str(rrd), "--plot", str(tmp_path / "p")], capsys)[0] == 0
    paths = set()
    for chunk in RrdReader(str(rrd)).stream().to_chunks():
        paths.add(str(chunk.entity_path))
    paths = {p.lstrip("/") for p in paths}
    # the paths recorders.blueprints.validation_tab draws
    assert {"validation/coverage/percentile", "validation/width/percentile", "validation/coverage/nominal",
            "validation/coverage/delta", "validation/coverage/document"} <= paths
    assert (tmp_path / "p" / "coverage_vs_n.png").exists()
