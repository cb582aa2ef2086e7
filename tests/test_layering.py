"""The numerical core must stay pure: no zenoh / mcap / rerun imports outside the adapters."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "cpa_stream"
IO_LIBRARIES = {"zenoh", "mcap", "rerun", "rerun_bindings"}
ADAPTER_DIRS = {"adapters", "cli"}


def _core_modules() -> list[Path]:
    return sorted(
        p for p in PACKAGE.rglob("*.py") if not (set(p.relative_to(PACKAGE).parts[:-1]) & ADAPTER_DIRS)
    )


def _imported_roots(path: Path) -> set[str]:
    roots: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            roots.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            roots.add(node.module.split(".")[0])
    return roots


def test_core_modules_exist():
    assert len(_core_modules()) >= 3


@pytest.mark.parametrize("path", _core_modules(), ids=lambda p: str(p.relative_to(PACKAGE)))
def test_core_module_imports_no_io_library(path):
    bad = _imported_roots(path) & IO_LIBRARIES
    assert not bad, f"{path.relative_to(PACKAGE)} imports {sorted(bad)}; move that code to cpa_stream/adapters/"
