"""Fuzzing the loop configuration (docs/formats.md#loop-configuration): every document is a valid config or a ``ConfigError``.

Also: every unknown key, wherever it sits, is named; wrong types are named with the
key; files that are not UTF-8, nested too deeply or not files at all are
``ConfigError`` s too (so ``cpa-stream`` exits 2 with a reason, never a traceback).
"""
from __future__ import annotations

import os
import re

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

#: CPA_FUZZ_SCALE=20 multiplies every example count (the deep run docs/reliability.md reports)
SCALE = int(os.environ.get("CPA_FUZZ_SCALE", "1"))

from cpa_stream.config import INTERVAL_METHODS, PipelineConfig, config_from_dict, load_config
from cpa_stream.config.loops import _DEFAULT_KEYS as DEFAULT_KEYS
from cpa_stream.errors import ConfigError

FUZZ = settings(max_examples=200 * SCALE, deadline=None, suppress_health_check=[HealthCheck.too_slow])

values = (st.none() | st.booleans() | st.integers(-(10**20), 10**20) | st.floats() | st.text(max_size=5)
          | st.sampled_from(["aic", "ar", "arma", "auto", "off", "keep_all", "p/a/L/u"])
          | st.lists(st.sampled_from([*INTERVAL_METHODS, "nope", 1]), max_size=3)
          | st.dictionaries(st.text(max_size=3), st.integers(), max_size=2))
keys = st.sampled_from([*DEFAULT_KEYS, "name", "ts_s", "delay_samples", "y", "u", "r", "eps", "ud", "rd", "t0_s",
                        "outputs", "inputs", "dither", "windw", "Y"])
LOOP = {"name": "L", "ts_s": 1.0, "delay_samples": 2, "y": "plant/a/L/y"}
GROUP = {"name": "G", "ts_s": 1.0, "outputs": ["plant/a/G/y"], "inputs": ["plant/a/G/u"], "dither": ["plant/a/G/ud"]}


def check_valid(cfg: PipelineConfig) -> None:
    """What the pipeline relies on from an accepted configuration."""
    names = [u.name for u in cfg.units]
    assert names and len(set(names)) == len(names)
    for u in cfg.units:
        assert 1 <= u.hop <= u.window and u.window >= 2 * u.max_order + 2 and u.ts_s > 0
        assert u.order == "aic" or 1 <= u.order <= u.max_order
        assert 0 < u.level < 1 and set(u.methods) <= set(INTERVAL_METHODS)
        assert all(isinstance(t, str) and t and "*" not in t for t in u.signals.values())


def accept_or_config_error(doc) -> None:
    try:
        cfg = config_from_dict(doc)
    except ConfigError as exc:
        assert str(exc)
        return
    check_valid(cfg)


@FUZZ
@given(st.dictionaries(keys, values, max_size=5), st.dictionaries(keys, values, max_size=5),
       st.sampled_from(["loop", "group"]))
@pytest.mark.slow
def test_random_overrides_give_a_valid_config_or_a_config_error(defaults, override, kind):
    accept_or_config_error({"defaults": defaults, kind: [{**(LOOP if kind == "loop" else GROUP), **override}]})


@FUZZ
@given(st.dictionaries(st.text(max_size=4), values, max_size=4) | values)
def test_random_top_level_documents_are_config_errors(doc):
    with pytest.raises(ConfigError):
        config_from_dict(doc if isinstance(doc, dict) else {"loop": doc})


toml_values = st.sampled_from(['1', '-3', '0', '2.5', 'nan', 'inf', '"aic"', '"x"', 'true', '[]', '["normal"]',
                               '1979-05-27', '{a = 1}', '"plant/a/L/u"', '1e400', '0x10', '"\\u00e9"'])
toml_lines = st.tuples(keys, toml_values).map(lambda kv: f"{kv[0]} = {kv[1]}")


@FUZZ
@given(st.lists(toml_lines, max_size=4), st.lists(toml_lines, max_size=4),
       st.text(alphabet=st.characters(codec="utf-8"), max_size=12))
@pytest.mark.slow
def test_random_toml_text_is_a_valid_config_or_a_config_error(defaults, loop, junk):
    text = "\n".join(["[defaults]", *defaults, "[[loop]]", 'name = "L"', "ts_s = 1.0", "delay_samples = 2",
                      'y = "plant/a/L/y"', *loop, junk]) + "\n"
    try:
        cfg = load_config(text)
    except ConfigError as exc:
        assert str(exc)
        return
    check_valid(cfg)


@settings(max_examples=60 * SCALE, deadline=None)
@given(st.text(alphabet="abcdefghijklmnopqrstuvwxyz_", min_size=1, max_size=10).filter(
    lambda k: k not in {*DEFAULT_KEYS, *LOOP, *GROUP, "u", "r", "eps", "ud", "rd", "yhat", "mode", "t0_s"}),
    st.sampled_from(["config", "defaults", "loop", "group"]))
def test_an_unknown_key_anywhere_is_named(key, where):
    doc = {"loop": [dict(LOOP)], "group": [dict(GROUP)]}
    target = {"config": doc, "defaults": doc.setdefault("defaults", {}), "loop": doc["loop"][0],
              "group": doc["group"][0]}[where]
    target[key] = 1
    with pytest.raises(ConfigError, match=rf"unknown key {re.escape(repr(key))} \(valid: "):
        config_from_dict(doc)


@pytest.mark.parametrize("key", [k for k in DEFAULT_KEYS])
def test_a_wrong_type_for_every_defaults_key_is_named(key):
    with pytest.raises(ConfigError, match=rf"\[defaults\]: {re.escape(repr(key))} must be .*, got dict"):
        config_from_dict({"defaults": {key: {"a": 1}}, "loop": [LOOP]})


# ---------------------------------------------------------------- regressions found by fuzzing

@pytest.mark.parametrize("text, match", [
    ("a = " + "[" * 50_000 + "\n", r"config <text>: not valid TOML: arrays or inline tables nested too deeply"),
    ("a = " + "{b=" * 5_000 + "\n", r"config <text>: not valid TOML: arrays or inline tables nested too deeply"),
    ("[defaults]\nwindow = 1" + "0" * 5000 + "\n", r"config <text>: not valid TOML: Exceeds the limit \(4300 digits\)"),
])
def test_pathological_toml_is_a_config_error(text, match):
    with pytest.raises(ConfigError, match=match):
        load_config(text)


def test_unreadable_paths_are_config_errors_and_missing_files_stay_file_not_found(tmp_path):
    bad = tmp_path / "latin1.toml"
    bad.write_bytes(b'[[loop]]\nname = "caf\xe9"\n')
    with pytest.raises(ConfigError, match=r"latin1.toml: expected UTF-8 text, invalid byte at offset 20"):
        load_config(bad)
    with pytest.raises(ConfigError, match=r"cannot be read as a file: .*Is a directory"):
        load_config(tmp_path)
    with pytest.raises(ConfigError, match=r"cannot be read as a file: embedded null byte"):
        load_config("cfg\x00.toml")
    with pytest.raises(ConfigError, match=r"cannot be read as a file: .*File name too long"):
        load_config("a" * 5000)
    with pytest.raises(FileNotFoundError):
        load_config(tmp_path / "absent.toml")


def test_cli_reports_a_bad_config_with_exit_2(tmp_path, capsys):
    from cpa_stream.cli.main import main

    cfg = tmp_path / "c.toml"
    cfg.write_bytes(b"a = " + b"[" * 50_000 + b"\n")
    data = tmp_path / "d.csv"
    data.write_text("t,y\n0,1\n1,2\n")
    rc = main(["assess", str(data), "--config", str(cfg)])
    assert rc == 2 and "nested too deeply" in capsys.readouterr().err


# ---------------------------------------------------------------- the process model file (docs/formats.md#process-model-file)

MODEL_BASE = 'ts_s = 10.0\noutputs = ["y1", "y2"]\ninputs = ["u1"]\n[[model]]\noutput = "y1"\ninput = "u1"\n'
model_values = st.sampled_from(['1', '-3', '0', '2.5', 'nan', 'inf', '"x"', 'true', '[]', '[1.0, 2.0]', '[0.0]',
                                '[-1.0]', '{a = 1}', '"y1"', '"y2"', '"u1"', '1e400', '[[1]]', '1e-320', '1e300',
                                '"dmc"', '"imc"', '"pi"', '[1, 0.5]', '[50.0]'])
model_keys = st.sampled_from(["gain", "tau_s", "dead_time_s", "num", "den", "lead_s", "output", "input", "ts_s",
                              "outputs", "inputs", "zzz", "kind", "prediction_horizon", "control_horizon",
                              "move_suppression", "lambda_s", "kc", "ti_s"])
model_lines = st.tuples(model_keys, model_values).map(lambda kv: f"{kv[0]} = {kv[1]}")


@FUZZ
@given(st.lists(model_lines, max_size=4), st.lists(model_lines, max_size=4), st.lists(model_lines, max_size=3),
       st.booleans())
def test_random_model_files_parse_and_round_trip_or_raise_config_error(top, element, controller, with_ctrl):
    from cpa_stream.config.model_file import dumps_model, loads_model

    text = "\n".join([*top, MODEL_BASE, *element, *(["[controller]", *controller] if with_ctrl else [])]) + "\n"
    try:
        pm = loads_model(text)
    except ConfigError as exc:
        assert str(exc)
        return
    again = loads_model(dumps_model(pm))          # what we write, we read back the same
    assert again.ts_s == pm.ts_s and again.outputs == pm.outputs and again.inputs == pm.inputs
    assert set(again.elements) == set(pm.elements)


@pytest.mark.parametrize("text, match", [
    ("a = " + "[" * 50_000 + "\n", r"<string>: not valid TOML: arrays or inline tables nested too deeply"),
    ("ts_s = 1" + "0" * 5000 + "\n", r"<string>: not valid TOML: Exceeds the limit \(4300 digits\)"),
])
def test_pathological_model_files_are_config_errors(text, match):
    from cpa_stream.config.model_file import loads_model

    with pytest.raises(ConfigError, match=match):
        loads_model(text)


def test_a_model_file_that_is_not_utf8_is_a_config_error(tmp_path):
    from cpa_stream.config.model_file import load_model

    f = tmp_path / "m.toml"
    f.write_bytes(b"ts_s = 1.0\n# caf\xe9\n")
    with pytest.raises(ConfigError, match=r"m.toml: expected UTF-8 text, invalid byte at offset 16"):
        load_model(f)
