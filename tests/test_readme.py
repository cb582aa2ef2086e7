"""Every README example with its printed numbers is run, and the numbers are what the command gives today."""
from __future__ import annotations

import json
import re
import shlex
from pathlib import Path

import pytest

from cpa_stream.cli.main import COMMANDS, main

REPO = Path(__file__).resolve().parents[1]
README = (REPO / "README.md").read_text()
#: an indented command line followed by its '# ξ = X, 95 % METHOD [LO, HI]' comment
EXAMPLE = re.compile(r"^ {4}cpa-stream (?P<cmd>assess [^\n]+)\n {4}# ξ = (?P<xi>[\d.]+), 95 % (?P<method>\w+) "
                     r"\[(?P<lo>[\d.]+), (?P<hi>[\d.]+)\]", re.M)
EXAMPLES = list(EXAMPLE.finditer(README))


def _same(printed: str, value: float) -> bool:
    """``value`` rounds to ``printed`` at the printed number of significant digits."""
    digits = len(printed.replace(".", "").lstrip("0"))
    return f"{value:.{digits}g}" == f"{float(printed):.{digits}g}"


def test_the_readme_has_examples_and_its_table_names_only_real_commands():
    assert len(EXAMPLES) >= 2
    table = re.findall(r"^\| `cpa-stream (\w+)", README, re.M)
    assert table and set(table) <= set(COMMANDS), sorted(set(table) - set(COMMANDS))


@pytest.mark.parametrize("m", EXAMPLES, ids=lambda m: Path(shlex.split(m["cmd"])[1]).name)
def test_readme_example_numbers(m, tmp_path, monkeypatch):
    monkeypatch.chdir(REPO)
    out = tmp_path / "out.json"
    assert main([*shlex.split(m["cmd"]), "--json", str(out), "--quiet"]) == 0
    (loop,) = json.loads(out.read_text())["loops"]
    h = loop["windows"][0]["harris"]
    assert h["method"] == m["method"], "the README prints the interval the record recommends"
    lo, hi = h["ci"][m["method"]]
    got = {"xi": h["xi"], "lo": lo, "hi": hi}
    bad = {k: v for k, v in got.items() if not _same(m[k], v)}
    assert not bad, f"README says ξ = {m['xi']} [{m['lo']}, {m['hi']}]; the command gives {got}"
