"""Scenario library, mismatch specifications, dither and the simulate CLI (cpa_stream.sim)."""
from __future__ import annotations

import io
import json

import numpy as np
import pytest

from cpa_stream.sim.dither import DitherSpec
from cpa_stream.sim.mismatch import MISMATCH_PRESETS, Mismatch, parse_mismatch
from cpa_stream.sim.plant import DisturbanceModel
from cpa_stream.sim.scenarios import get_scenario, list_scenarios
from cpa_stream.sim.transfer import discretise, fopdt, lags


def test_every_scenario_builds_and_runs_stably():
    assert {"harris-example", "fopdt-imc", "higher-order-imc", "third-order-fopdt", "shell-dmc", "mimo-3x3"} <= set(list_scenarios())
    for name in list_scenarios():
        sc = get_scenario(name)
        res = sc.simulate(duration_s=50 * sc.ts_s, seed=0, reps=2)
        assert res.y.shape[-1] == 50 and np.all(np.isfinite(res.y)) and res.scenario == name
        assert res.output_names == sc.loop.plant.output_names


def test_shell_model_is_the_prett_morari_block_with_exact_delays():
    g = get_scenario("shell-dmc").loop.plant
    np.testing.assert_allclose(g.gain(), [[4.05, 1.77, 5.88], [5.39, 5.72, 6.90], [4.38, 4.42, 7.20]], rtol=1e-10)
    # θ/Ts + 1 rounded up for fractional delays: 27→3, 28→3, 18→2, 14→2, 15→2, 20→3 (integer), 22→3, 0→1
    assert g.delay_samples().tolist() == [[3, 3, 3], [2, 2, 2], [3, 3, 1]]


def test_shell_presets_change_only_the_named_elements():
    base = get_scenario("shell-dmc").loop
    ex1 = get_scenario("shell-dmc", mismatch="shell-example-1").loop
    ex2 = get_scenario("shell-dmc", mismatch="shell-example-2").loop
    np.testing.assert_allclose(ex1.model.gain(), base.model.gain())
    diff1 = ~np.isclose(ex1.plant.gain(), base.plant.gain())
    assert np.argwhere(diff1).tolist() == [[1, 0]] and ex1.plant[1, 0].gain == pytest.approx(6.1)
    np.testing.assert_allclose(ex1.plant[1, 0].step_response(20), discretise(fopdt(6.1, 45, 21), 10.0).step_response(20))
    diff2 = ~np.isclose(ex2.plant.gain(), base.plant.gain())
    assert np.argwhere(diff2).tolist() == [[1, 0], [1, 1], [2, 0]]
    assert ex2.plant[2, 0].gain == pytest.approx(5.0) and ex2.plant[1, 1].delay_samples == 4
    assert len(MISMATCH_PRESETS["shell-example-2-as-printed"]) == 3


def test_mismatch_vocabulary_on_a_continuous_element():
    model = fopdt(2.0, 10.0, 5.0)
    cases = {
        "G11:gain=1.5": fopdt(3.0, 10.0, 5.0),
        "G11:dead_time_s=2.5": fopdt(2.0, 10.0, 7.5),
        "G11:tau=2": fopdt(2.0, 20.0, 5.0),
        "G11:extra_lag_s=3": lags(2.0, (10.0, 3.0), (), 5.0),
        "y/u:gain=0.5,dead_time_samples=2": fopdt(1.0, 10.0, 7.0),
        "G11:fopdt=1/4/0.5": fopdt(1.0, 4.0, 0.5),
    }
    for spec, truth in cases.items():
        sc = get_scenario("fopdt-imc", mismatch=spec)
        np.testing.assert_allclose(sc.loop.plant[0, 0].step_response(40), discretise(truth, 1.0).step_response(40), atol=1e-12, err_msg=spec)
        np.testing.assert_allclose(sc.loop.model[0, 0].step_response(40), discretise(model, 1.0).step_response(40), atol=1e-12)


def test_missing_interaction_and_discrete_mismatch():
    sc = get_scenario("mimo-3x3", mismatch="G21:missing")
    assert sc.loop.model[1, 0] is None and sc.loop.plant[1, 0] is not None
    sc = get_scenario("mimo-3x3", mismatch=Mismatch("y1", "u3", replace=fopdt(0.4, 5.0, 2.0)))
    assert sc.loop.model[0, 2] is None and sc.loop.plant[0, 2].gain == pytest.approx(0.4)
    h = get_scenario("harris-example", mismatch="G11:gain=1.2,dead_time_samples=1").loop
    assert h.plant[0, 0].delay_samples == 5 and h.plant[0, 0].gain == pytest.approx(1.2)
    assert h.model[0, 0].delay_samples == 4


def test_parse_mismatch_forms():
    assert parse_mismatch(None) == () and parse_mismatch("shell-example-1") == MISMATCH_PRESETS["shell-example-1"]
    two = parse_mismatch("G21:gain=1.2;y1/u3:tau=0.5,missing")
    assert two == (Mismatch(1, 0, gain_ratio=1.2), Mismatch("y1", "u3", tau_ratio=0.5, missing_interaction=True))
    assert parse_mismatch([two[0], "G12:dead_time_s=4"])[1] == Mismatch(0, 1, dead_time_s=4.0)


def test_disturbance_and_parameters_change_independently_of_the_process():
    dist = DisturbanceModel.diagonal([fopdt(1.0, 2.0)], 0.7, 1.0)
    sc = get_scenario("fopdt-imc", disturbance=dist, lambda_s=3.0, setpoint_dither_variance=0.0)
    base = get_scenario("fopdt-imc")
    np.testing.assert_allclose(sc.loop.plant[0, 0].num, base.loop.plant[0, 0].num)
    assert sc.loop.disturbance is dist and sc.loop.setpoint_dither is None
    assert not np.allclose(sc.loop.controller.k[0, 0].num, base.loop.controller.k[0, 0].num)
    res = sc.simulate(3000, seed=4)
    assert res.a.var() == pytest.approx(0.7, rel=0.1) and np.all(res.rd == 0)


def test_reference_c_and_fopdt_imc_controller_gains():
    sc = get_scenario("higher-order-imc")
    assert sc.loop.controller.k[0, 0].gain == pytest.approx(1 / 1.3, rel=1e-9)
    assert sc.loop.plant[0, 0].delay_samples == 17 and sc.loop.model[0, 0].delay_samples == 5
    res = sc.simulate(4000, seed=2)
    assert res.rd.var() == pytest.approx(0.5, rel=0.1)


@pytest.mark.parametrize("kind", ["white", "prbs"])
def test_dither_variance_and_independence(kind):
    d = DitherSpec(kind, variance=0.5, clock_samples=3 if kind == "prbs" else 1)
    x = d.generate(np.random.default_rng(0), (4, 2, 6000))
    assert x.var() == pytest.approx(0.5, rel=0.05)
    assert abs(np.corrcoef(x[:, 0].ravel(), x[:, 1].ravel())[0, 1]) < 0.03
    if kind == "prbs":
        assert np.allclose(np.abs(x), np.sqrt(0.5)) and np.all(x[..., 0::3] == x[..., 1::3])
    only = DitherSpec(kind, 1.0, channels=(1,)).generate(np.random.default_rng(0), (2, 3, 10))
    assert np.all(only[:, [0, 2]] == 0) and np.any(only[:, 1] != 0)


def test_prbs_setpoint_dither_in_a_scenario():
    res = get_scenario("fopdt-imc", dither_kind="prbs", dither_clock_samples=5).simulate(500, seed=1)
    assert np.unique(np.round(res.rd, 12)).size == 2


def test_replicate_and_signals_views():
    res = get_scenario("harris-example").simulate(100, seed=1, reps=3)
    one = res.replicate(2)
    np.testing.assert_array_equal(one.y, res.y[2])
    assert set(res.signals()) == {"r", "rd", "ud", "u", "y", "yhat", "eps", "v", "a"}
    np.testing.assert_allclose(res.t_s[:3], [0.0, 1.0, 2.0])


# ---------------------------------------------------------------- CLI
def _read_mcap(path):
    from mcap.reader import make_reader

    out: dict[str, list] = {}
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            out.setdefault(channel.topic, []).append(json.loads(message.data))
    return out


def test_cli_simulate_writes_design_topics_to_mcap(tmp_path):
    from cpa_stream.cli.main import main

    out, js = tmp_path / "sim.mcap", tmp_path / "sim.json"
    rc = main(["simulate", "shell-dmc", "--duration", "1000", "--seed", "3", "--mismatch", "shell-example-1",
               "--mcap", str(out), "--json", str(js), "--batch", "30"])
    assert rc == 0
    logged = _read_mcap(out)
    assert "plant/shell-dmc/y2/eps" in logged and "plant/shell-dmc/u1/ud" in logged and len(logged) == 21
    msgs = logged["plant/shell-dmc/y2/eps"]
    t = np.concatenate([m["t"] for m in msgs])
    v = np.concatenate([m["v"] for m in msgs])
    ref = get_scenario("shell-dmc", mismatch="shell-example-1").simulate(duration_s=1000, seed=3)
    np.testing.assert_allclose(t, ref.t_s)
    np.testing.assert_allclose(v, ref.eps[1], rtol=1e-15)
    summary = json.loads(js.read_text())
    assert summary["n_samples"] == 100 and summary["mcap"]["messages"] == 21 * 4


def test_cli_simulate_siso_topics_and_bad_input(tmp_path, capsys):
    from cpa_stream.cli.main import main

    assert main(["simulate", "harris-example", "--duration", "20", "--seed", "1", "--json", "-", "--prefix", "site"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert "site/harris-example/harris-example/y" in summary["topics"]      # the loop is named after the scenario
    assert "site/harris-example/harris-example/ud" in summary["topics"]
    assert main(["simulate", "harris-example", "--duration", "20", "--seed", "1", "--json", "-", "--loop", "TIC101"]) == 0
    assert sorted(json.loads(capsys.readouterr().out)["topics"]) == [
        f"plant/harris-example/TIC101/{s}" for s in ("eps", "r", "rd", "u", "ud", "y", "yhat")]
    assert main(["simulate", "harris-example", "--duration", "20", "--json", "-", "--loop", "a/b"]) == 2
    assert "--loop: expected one tag without '/', got 'a/b'" in capsys.readouterr().err
    assert main(["simulate", "harris-example", "--duration", "20", "--param", "lambda_s=2", "--json", "-"]) == 2
    assert "unknown parameter(s) ['lambda_s']" in capsys.readouterr().err
    assert main(["simulate", "no-such", "--duration", "20", "--json", "-"]) == 2
    assert "unknown scenario 'no-such'" in capsys.readouterr().err
    assert main(["simulate", "harris-example", "--duration", "1e12", "--json", "-"]) == 2    # not 8 TB of memory
    assert "--duration 1e+12 s at ts_s = 1 s is 1e+12 samples per signal; at most 100_000_000" in capsys.readouterr().err


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_cli_simulate_publishes_on_zenoh_to_a_separate_process():
    """Real sessions over loopback: this process subscribes, a child process runs the CLI."""
    import os
    import subprocess
    import sys
    import threading

    from cpa_stream.bus.zenoh_session import make_config, open_session

    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    got: dict[str, list] = {}
    lock = threading.Lock()

    def take(sample):
        with lock:
            got.setdefault(str(sample.key_expr), []).append(json.loads(sample.payload.to_bytes()))

    with open_session(make_config("peer", listen=[endpoint], connect=[])) as session:
        sub = session.declare_subscriber("plant/**", take)
        cmd = [sys.executable, "-m", "cpa_stream.cli.main", "simulate", "harris-example", "--duration", "40",
               "--seed", "5", "--publish", "-e", endpoint, "-l", "tcp/127.0.0.1:0", "--speed", "0",
               "--batch", "10", "--wait-subscribers", "120"]
        env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=400, env=env,
                              cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
        assert proc.returncode == 0, proc.stderr
        import time

        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and sum(len(m) for m in got.values()) < 28:
            time.sleep(0.05)
        sub.undeclare()
    assert len(got) == 7 and all(len(m) == 4 for m in got.values())
    y = np.concatenate([m["v"] for m in sorted(got["plant/harris-example/harris-example/y"], key=lambda m: m["t"][0])])
    ref = get_scenario("harris-example").simulate(duration_s=40, seed=5)
    np.testing.assert_allclose(y, ref.y[0])
