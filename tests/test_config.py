"""Loop configuration (docs/formats.md#loop-configuration): defaults, overrides, groups, discovery, and every error message."""
from __future__ import annotations

import pytest

from cpa_stream.config import Defaults, config_from_prefix, load_config
from cpa_stream.errors import ConfigError

LOOP = '''
[[loop]]
name = "FIC101"
ts_s = 1.0
delay_samples = 4
y = "plant/area1/FIC101/y"
'''


def test_defaults_table_and_per_loop_override(tmp_path):
    path = tmp_path / "loops.toml"
    path.write_text('''
[defaults]
window = 800
reps = 200
order = 6
[[loop]]
name = "FIC101"
ts_s = 0.5
delay_samples = 3
y = "plant/area1/FIC101/y"
u = "plant/area1/FIC101/u"
hop = 100
[[loop]]
name = "TIC2"
ts_s = 2
delay_samples = 1
y = "plant/TIC2/y"
eps = "plant/TIC2/eps"
rd = "plant/TIC2/rd"
order = "aic"
''')
    cfg = load_config(path)
    assert cfg.defaults.window == 800 and cfg.defaults.hop == Defaults().hop
    a, b = cfg.loops
    assert (a.window, a.hop, a.reps, a.order, a.ts_s, a.delay_samples) == (800, 100, 200, 6, 0.5, 3)
    assert a.signals == {"y": "plant/area1/FIC101/y", "u": "plant/area1/FIC101/u"}
    assert (b.hop, b.order, b.ts_s) == (250, "aic", 2.0) and isinstance(b.ts_s, float)
    assert set(b.signals) == {"y", "eps", "rd"}
    assert cfg.units == [a, b] and a.kind == "loop"


def test_builtin_defaults_match_design():
    d = load_config(LOOP).loops[0]
    assert (d.window, d.hop, d.reps, d.order, d.max_order, d.level) == (1000, 250, 1000, "aic", 20, 0.95)


def test_group_roles_in_order():
    cfg = load_config('''
[[group]]
name = "FRAC"
ts_s = 10.0
outputs = ["p/f/y1", "p/f/y2"]
inputs = ["p/f/u1", "p/f/u2"]
dither = ["p/f/ud1", "p/f/ud2"]
eps = ["p/f/e1", "p/f/e2"]
''')
    g = cfg.groups[0]
    assert g.kind == "group" and cfg.loops == []
    assert list(g.signals) == ["y:0", "y:1", "u:0", "u:1", "ud:0", "ud:1", "eps:0", "eps:1"]
    assert g.signals["ud:1"] == "p/f/ud2"


@pytest.mark.parametrize(
    "text, match",
    [
        (LOOP.replace("delay_samples = 4", "dely_samples = 4"),
         r"loop 'FIC101': unknown key 'dely_samples' \(valid: name, ts_s, delay_samples"),
        ("[defaults]\nwindo = 5\n" + LOOP, r"\[defaults\]: unknown key 'windo' \(valid: window, hop"),
        ("[loops]\n" + LOOP, r"config: unknown key 'loops' \(valid: defaults, loop, group\)"),
        (LOOP.replace('ts_s = 1.0', 'ts_s = "1"'), r"loop 'FIC101': 'ts_s' must be a positive number of seconds, got str '1'"),
        (LOOP.replace('ts_s = 1.0', 'ts_s = -1.0'), r"'ts_s' must be a positive number"),
        (LOOP + "t0_s = 'x'\n", r"'t0_s' must be a finite number of seconds, got str 'x'"),
        (LOOP.replace("delay_samples = 4", "delay_samples = 0"),
         r"'delay_samples' must be an integer >= 1 \(b counts the ZOH sample\), got int 0"),
        (LOOP.replace('name = "FIC101"', ""), r"loop #1: missing required key 'name'"),
        (LOOP.replace('y = "plant/area1/FIC101/y"', ""), r"loop 'FIC101': missing required key 'y'"),
        (LOOP.replace('name = "FIC101"', 'name = "a/b"'), r"'name' 'a/b': character '/' at position 1 is not allowed \(loop names use A-Z a-z 0-9 _ \. : -\)"),
        (LOOP + 'u = "plant/*/u"\n', r"'u' must be a concrete key expression \(non-empty string, no wildcards\)"),
        (LOOP + 'eps = "plant/e"\n', r"loop 'FIC101': 'eps' needs a dither to correlate with: add 'ud' or 'rd'"),
        (LOOP + "window = 0\n", r"loop 'FIC101': 'window' must be an integer >= 1, got int 0"),
        (LOOP + "window = true\n", r"'window' must be an integer >= 1, got bool True"),
        (LOOP + "seed = -1\n", r"'seed' must be an integer >= 0, got int -1"),
        (LOOP + "order = 'bic'\n", r"'order' must be \"aic\" or an integer >= 1, got str 'bic'"),
        (LOOP + "level = 95\n", r"'level' must be a number in \(0, 1\), got int 95"),
        (LOOP + "threshold = 0\n", r"'threshold' must be a finite number > 0, got int 0"),
        (LOOP + "methods = ['percentil']\n", r"'methods' must be a non-empty list of 'normal', 'bc_normal'"),
        (LOOP + "model = 'arx'\n", r"'model' must be one of 'ar', 'arma', 'auto', got str 'arx'"),
        (LOOP + "difference = 1\n", r"'difference' must be one of 'never', 'auto', 'always', got int 1"),
        (LOOP + "hop = 2000\n", r"loop 'FIC101': 'hop' \(2000\) must be <= 'window' \(1000\)"),
        (LOOP + "window = 30\nhop = 10\n", r"'window' \(30\) must be >= 2\*max_order \+ 2 = 42 to fit the AR model"),
        (LOOP + "order = 25\n", r"'order' \(25\) must be <= 'max_order' \(20\)"),
        ("defaults = 3\n" + LOOP, r"config: 'defaults' must be a table, got int 3"),
        ("loop = 3\n", r"config: 'loop' must be an array of tables \(\[\[loop\]\]\), got int 3"),
        ("loop = [3]\n", r"loop #1: expected a table \(\[\[loop\]\]\), got int 3"),
        ("[defaults]\nwindow = 500\n", r"config: no \[\[loop\]\] or \[\[group\]\] table: nothing to assess"),
        (LOOP + LOOP, r"config: name 'FIC101' is used by more than one loop/group"),
        ("[[loop]\nname=1\n", r"config <text>: not valid TOML"),
    ],
    ids=lambda x: x[:30] if isinstance(x, str) and "\n" not in x[:30] else None,
)
def test_config_errors(text, match):
    with pytest.raises(ConfigError, match=match):
        load_config(text)


GROUP = '''
[[group]]
name = "G"
ts_s = 1.0
outputs = ["a/y1"]
inputs = ["a/u1", "a/u2"]
dither = ["a/d1", "a/d2"]
'''


@pytest.mark.parametrize(
    "text, match",
    [
        (GROUP + "gain = 2\n", r"group 'G': unknown key 'gain' \(valid: name, ts_s, outputs, inputs, dither, eps"),
        (GROUP.replace('dither = ["a/d1", "a/d2"]', 'dither = ["a/d1"]'),
         r"group 'G': 'dither' must list one topic per input \(2\), got 1"),
        (GROUP + 'eps = ["a/e1", "a/e2"]\n', r"group 'G': 'eps' must list one topic per output \(1\), got 2"),
        (GROUP.replace('outputs = ["a/y1"]', "outputs = []"), r"group 'G': 'outputs' must be a non-empty list of topics"),
        (GROUP.replace('outputs = ["a/y1"]', 'outputs = ["a/y*"]'), r"'outputs\[0\]' must be a concrete key expression"),
        ("group = [1]\n", r"group #1: expected a table \(\[\[group\]\]\), got int 1"),
    ],
)
def test_group_errors(text, match):
    with pytest.raises(ConfigError, match=match):
        load_config(text)


def test_missing_file_is_file_not_found(tmp_path):
    with pytest.raises(FileNotFoundError):
        load_config(tmp_path / "nope.toml")


def test_config_from_prefix_groups_by_loop_and_reports_ignored():
    topics = ["plant/a1/FIC1/y", "plant/a1/FIC1/u", "plant/a1/FIC1/eps", "plant/a2/FIC1/y",
              "plant/a1/TIC2/u", "other/x/L/y", "plant/a1/FIC1/weird", "plant/a1/FIC1/y"]
    cfg, ignored = config_from_prefix(topics, ts_s=2.0, delay_samples=3, defaults=Defaults(window=400))
    names = {lp.name: lp for lp in cfg.loops}
    assert set(names) == {"a1.FIC1", "a2.FIC1"}            # same loop name in two areas
    assert names["a1.FIC1"].signals == {"y": "plant/a1/FIC1/y", "u": "plant/a1/FIC1/u"}
    assert names["a1.FIC1"].window == 400 and names["a2.FIC1"].ts_s == 2.0
    # eps without a dither cannot be correlated: ignored, not an error for discovery
    assert ignored == ("other/x/L/y", "plant/a1/FIC1/eps", "plant/a1/FIC1/weird", "plant/a1/TIC2/u")


def test_config_from_prefix_without_y_is_an_error():
    with pytest.raises(ConfigError, match=r"topics: no 'plant/<area...>/<loop>/y' among 2 topic\(s\)"):
        config_from_prefix(["plant/a/L/u", "plant/a/L/r"], ts_s=1.0, delay_samples=1)


@pytest.mark.parametrize(("extra", "match"), [
    ("window = 100\nhop = 50\nmax_order = 5\ndelay_samples = 100\n",
     r"loop 'L1': 'delay_samples' \(100\) must be < 'window' \(100\): with b >= N"),
    ("window = 20000000\nhop = 100\n", r"'window' \(20000000\) must be <= 10_000_000 samples"),
    ("reps = 5000000\n", r"'reps' x 'window' = 5000000 x 1000 float64 = 37.3 GiB .* the limit is 4 GiB"),
    ("reps = 50\nlevel = 0.99\n", r"'reps' \(50\) is too small for 'level' 0.99: .* needs reps >= 199"),
], ids=["delay>=window", "window-too-long", "bootstrap-block", "reps-for-level"])
def test_bounds_are_checked_at_load_with_the_limit_and_the_reason(extra, match):
    text = '[[loop]]\nname = "L1"\nts_s = 1.0\ny = "plant/a/L1/y"\n' + extra
    if "delay_samples" not in extra:
        text += "delay_samples = 2\n"
    with pytest.raises(ConfigError, match=match):
        load_config(text)
