"""Loop names are single Zenoh key chunks, checked when the configuration is loaded (cpa_stream/names.py)."""
from __future__ import annotations

import pytest

from cpa_stream.config import config_from_prefix, load_config
from cpa_stream.errors import ConfigError
from cpa_stream.config.names import name_problem

LOOP = '[[loop]]\nname = {name}\nts_s = 1.0\ndelay_samples = 2\ny = "plant/a/L/y"\n'


@pytest.mark.parametrize("name", ["FIC101", "a.b", "area1.TIC-7", "L_1:x", "x" * 128])
def test_names_of_the_documented_character_set_load(name):
    assert load_config(LOOP.format(name=f'"{name}"')).loops[0].name == name


@pytest.mark.parametrize(("name", "why"), [
    ("$*", r"character '\$' at position 0"),          # every get on cpa/$*/... answered nothing
    ("**", r"character '\*' at position 0"),          # published on a wildcard other loops' subscribers receive
    ("FIC\\t101", r"character U\+0009 \(control character\) at position 3"),  # split the --state line
    ("FIC 101", r"character U\+0020 \(space\) at position 3"),
    ("a/b", r"character '/' at position 1"),
    ("@workers", r"character '@' at position 0"),    # a verbatim chunk
    ("q?x", r"character '\?' at position 1"),
    ("h#", r"character '#' at position 1"),
    ("\\u0007bell", r"character U\+0007 \(control character\) at position 0"),
    ("caf\\u00e9", r"character 'é' at position 3"),
    ("", r"it is empty"),
    ("y" * 129, r"it has 129 characters, more than 128"),
])
def test_a_name_that_is_not_one_plain_key_chunk_is_refused_with_the_bad_character(name, why):
    with pytest.raises(ConfigError, match=rf"loop #1: 'name' .*{why}|loop '.*': 'name' .*{why}"):
        load_config(LOOP.format(name=f'"{name}"'))


def test_group_names_are_checked_too():
    text = ('[[group]]\nname = "G/1"\nts_s = 1.0\noutputs = ["p/a/y1"]\ninputs = ["p/a/u1"]\n'
            'dither = ["p/a/ud1"]\n')
    with pytest.raises(ConfigError, match=r"group 'G/1': 'name' 'G/1': character '/' at position 1"):
        load_config(text)


def test_discovered_tags_whose_loop_level_is_no_name_are_ignored_not_fatal():
    cfg, ignored = config_from_prefix(["plant/a/FIC 1/y", "plant/a/FIC2/y", "plant/a/FIC 1/u"], ts_s=1.0,
                                      delay_samples=2)
    assert [lp.name for lp in cfg.loops] == ["FIC2"]
    assert ignored == ("plant/a/FIC 1/u", "plant/a/FIC 1/y")


def test_name_problem_is_none_only_for_the_character_set():
    allowed = set("ABCXYZabcxyz0189_.:-")
    for code in range(0, 0x250):
        c = chr(code)
        assert (name_problem(c) is None) == (c.isascii() and (c.isalnum() or c in "_.:-")), repr(c)
    assert all(name_problem(c) is None for c in allowed)
