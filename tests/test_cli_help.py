"""Help and argument errors answer at once: they import no numerical stack (numpy, scipy, zenoh, rerun)."""
from __future__ import annotations

import subprocess
import sys

import pytest

from cpa_stream.cli.main import COMMANDS

HEAVY = ("numpy", "scipy", "statsmodels", "zenoh", "rerun", "numba", "mcap")

PROBE = """
import sys
from cpa_stream.cli.main import main
try:
    main({argv!r})
except SystemExit:
    pass
heavy = sorted(m for m in {heavy!r} if m in sys.modules)
print("HEAVY", ",".join(heavy))
"""


def _probe(argv: list[str]) -> tuple[list[str], str]:
    out = subprocess.run([sys.executable, "-c", PROBE.format(argv=argv, heavy=HEAVY)], capture_output=True, text=True,
                         timeout=120)
    line = next(ln for ln in out.stdout.splitlines() if ln.startswith("HEAVY"))
    return [m for m in line.split(" ", 1)[1].split(",") if m], out.stdout + out.stderr


@pytest.mark.parametrize("argv", [["--help"], [], ["no-such-command"], ["-v"]], ids=["help", "none", "unknown", "bare"])
def test_top_level_help_and_usage_errors_import_nothing_heavy(argv):
    heavy, text = _probe(argv)
    assert not heavy, f"cpa-stream {' '.join(argv)} imported {heavy}"
    if argv == ["--help"]:
        assert all(name in text for name in COMMANDS), text


def test_every_command_is_listed_with_a_summary():
    heavy, text = _probe(["--help"])
    for name, (_, summary) in COMMANDS.items():
        assert name in text and summary.split()[0] in text
