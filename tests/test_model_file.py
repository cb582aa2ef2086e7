"""Process model files (docs/formats.md#process-model-file): parse, validate, round-trip, build the simulator objects."""
from __future__ import annotations

import numpy as np
import pytest

from cpa_stream.errors import ConfigError
from cpa_stream.config.model_file import (
    ElementSpec,
    dumps_model,
    load_model,
    loads_model,
    write_model,
)
from cpa_stream.sim.transfer import discretise, fopdt

BASE = """
ts_s = 10.0
outputs = ["y1", "y2"]
inputs = ["u1", "u2"]

[[model]]
output = "y1"
input = "u1"
gain = 4.05
tau_s = [50.0]
dead_time_s = 27.0

[[model]]
output = "y2"
input = "u2"
num = [2.0, 1.0]
den = [30.0, 11.0, 1.0]
dead_time_s = 10.0

[controller]
kind = "dmc"
prediction_horizon = 50
control_horizon = 3
move_suppression = 1.01
"""


def test_parse_builds_the_discretised_matrix_with_exact_dead_time():
    pm = loads_model(BASE)
    assert pm.shape == (2, 2) and set(pm.elements) == {(0, 0), (1, 1)}
    tf = pm.tf_matrix()
    ref = discretise(fopdt(4.05, 50.0, 27.0), 10.0)
    np.testing.assert_allclose(tf[0, 0].impulse_response(30), ref.impulse_response(30), atol=1e-12)
    assert tf[0, 1] is None and tf.delay_samples()[1, 1] == 2   # 10 s = 1 sample + ZOH
    assert tf.gain()[1, 1] == pytest.approx(1.0)


def test_round_trip_through_text_and_file(tmp_path):
    pm = loads_model(BASE)
    assert loads_model(dumps_model(pm)) == pm
    pm2 = pm.with_element(1, 0, ElementSpec(gain=0.5, tau_s=(7.0, 3.0), lead_s=(2.0,), dead_time_s=0.0, theta_fir=(0.0, 0.1, -0.05)))
    path = tmp_path / "m.toml"
    write_model(pm2, path, header="corrected\nsecond line")
    back = load_model(path)
    assert back == pm2
    assert path.read_text().startswith("# corrected\n# second line\n")
    g = back.tf_matrix()[1, 0]
    assert g.gain == pytest.approx(0.5 + 0.05)   # FIR term adds its gain


def test_controller_specs_build_simulator_controllers():
    pm = loads_model(BASE)
    assert pm.controller.build(pm.tf_matrix()).prediction_horizon == 50
    siso = loads_model('ts_s = 1.0\noutputs = ["y"]\ninputs = ["u"]\n[[model]]\noutput = "y"\ninput = "u"\n'
                       'gain = 2.0\ntau_s = [8.0]\ndead_time_s = 2.0\n[controller]\nkind = "imc"\nlambda_s = 6.0\n')
    q = siso.controller.build(siso)
    assert q.feedback == "eps" and q.k[0, 0].gain * 2.0 == pytest.approx(1.0)
    pi = loads_model(BASE.replace('kind = "dmc"\nprediction_horizon = 50\ncontrol_horizon = 3\nmove_suppression = 1.01',
                                  'kind = "pi"\nkc = [0.1, 0.2]\nti_s = [50.0, 60.0]'))
    assert pi.controller.build(pi.tf_matrix()).name == "pi"


@pytest.mark.parametrize("text, match", [
    (BASE + "\nextra = 1\n", r"unknown key\(s\) \['extra'\]"),
    (BASE.replace("gain = 4.05", "gain = 4.05\ngian = 1"), r"model\[0\]: unknown key\(s\) \['gian'\]"),
    (BASE.replace("move_suppression = 1.01", "move_supression = 1.01"), r"controller: unknown key\(s\) \['move_supression'\]"),
    (BASE.replace('kind = "dmc"', 'kind = "mpc"'), r"controller.kind: expected one of \['dmc', 'imc', 'pi'\], got 'mpc'"),
    (BASE.replace("ts_s = 10.0", "ts_s = -1"), r"ts_s: expected a sample time > 0 in seconds, got -1"),
    (BASE.replace('outputs = ["y1", "y2"]', 'outputs = ["y1", "y1"]'), r"outputs: expected a non-empty list of distinct names"),
    (BASE.replace('output = "y1"', 'output = "y9"'), r"model\[0\].output: expected one of \['y1', 'y2'\], got 'y9'"),
    (BASE.replace("dead_time_s = 27.0", "dead_time_s = -2.0"), r"model\[0\].dead_time_s: expected one number >= 0"),
    (BASE.replace("tau_s = [50.0]", "tau_s = [0.0]"), r"model\[0\].tau_s: expected finite positive numbers"),
    (BASE.replace("gain = 4.05", "gain = 4.05\nnum = [1.0]"), r"model\[0\]: give either gain \(\+ tau_s, lead_s\) or num \+ den"),
    (BASE.replace("den = [30.0, 11.0, 1.0]\n", ""), r"model\[1\]: num and den go together"),
    (BASE.replace("num = [2.0, 1.0]", "num = [1.0, 2.0, 1.0, 1.0]"), r"model\[1\]: num: an improper transfer function"),
    (BASE.replace('output = "y2"\ninput = "u2"', 'output = "y1"\ninput = "u1"'), r"model\[1\]: a second entry for y1/u1"),
    (BASE.replace("gain = 4.05", 'gain = "big"'), r"model\[0\].gain: expected a number or a list of numbers, got 'big'"),
    ("ts_s = 1.0\noutputs = [\"y\"]\ninputs = [\"u\"]\n", r"model: expected at least one \[\[model\]\] entry"),
    ("ts_s = 1.0\noutputs = [\"y\"\n", r"not valid TOML"),
    (BASE.replace('kind = "dmc"\nprediction_horizon = 50\ncontrol_horizon = 3\nmove_suppression = 1.01', 'kind = "imc"'),
     r"controller: kind 'imc' needs lambda_s"),
    (BASE.replace('kind = "dmc"\nprediction_horizon = 50\ncontrol_horizon = 3\nmove_suppression = 1.01', 'kind = "pi"\nkc = [1.0]'),
     r"controller: kind 'pi' needs kc and ti_s"),
    # found by a fuzz of the model file (each was an internal error, or ran the machine out of memory)
    (BASE.replace("gain = 4.05", "gain = 0"), r"model\[0\].gain: expected one non-zero number"),
    (BASE.replace("gain = 4.05", "gain = []"), r"model\[0\].gain: expected one non-zero number"),
    (BASE.replace("dead_time_s = 27.0", "dead_time_s = 1e9"), r"model\[0\].dead_time_s: 1e\+09 s is 1e\+08 samples"),
    (BASE.replace('kind = "dmc"', "kind = []"), r"controller.kind: expected one of"),
    (BASE.replace("move_suppression = 1.01", "move_suppression = -1"), r"controller.move_suppression .*positive"),
    (BASE.replace("prediction_horizon = 50", "prediction_horizon = 1e9"), r"controller.prediction_horizon: expected a whole"),
    (BASE.replace('kind = "dmc"\nprediction_horizon = 50\ncontrol_horizon = 3\nmove_suppression = 1.01',
                  'kind = "imc"\nlambda_s = [6.0]'), r"controller.lambda_s: expected one number"),
    (BASE.replace('kind = "dmc"\nprediction_horizon = 50\ncontrol_horizon = 3\nmove_suppression = 1.01',
                  'kind = "imc"\nlambda_s = "x"'), r"controller.lambda_s .*expected a number"),
    (BASE.replace('kind = "dmc"\nprediction_horizon = 50\ncontrol_horizon = 3\nmove_suppression = 1.01',
                  'kind = "pi"\nkc = [1.0]\nti_s = [0.0]'), r"controller.ti_s .*positive"),
], ids=lambda x: x[:0] or None)
def test_malformed_files_are_errors_that_name_the_key(text, match):
    with pytest.raises(ConfigError, match=match):
        loads_model(text)


def test_imc_controller_on_a_mimo_model_is_refused():
    pm = loads_model(BASE.replace('kind = "dmc"\nprediction_horizon = 50\ncontrol_horizon = 3\nmove_suppression = 1.01',
                                  'kind = "imc"\nlambda_s = 3.0'))
    with pytest.raises(ConfigError, match="kind 'imc' needs a SISO model file with one"):
        pm.controller.build(pm)


def test_missing_file_is_file_not_found(tmp_path):
    with pytest.raises(FileNotFoundError, match="no such model file"):
        load_model(tmp_path / "absent.toml")


def test_example_model_files_parse():
    from pathlib import Path

    ex = Path(__file__).resolve().parents[1] / "examples"
    shell = load_model(ex / "shell_model.toml")
    assert shell.shape == (3, 3) and shell.tf_matrix().delay_samples()[0, 0] == 3   # 27 s at 10 s: k = 3
    for name in ("siso_imc_model.toml", "siso_imc_plant.toml", "mimo_dmc_model.toml"):
        assert load_model(ex / name).controller is not None
