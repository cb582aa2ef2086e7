"""The plan of the house: imports go one way, core → stream → bus / recorders / replay → cli.

Every import of the tree is read from the source (module level *and* inside
functions, so a cycle cannot hide behind a lazy import) and checked against the
allowed dependencies of each area:

* the numerical core (``models``, ``assess``, ``sim``, ``config``, ``mismatch``,
  ``validation``, plus the foundations ``errors``, ``checks``, ``payload`` and ``tasks``) imports no
  zenoh / mcap / rerun and nothing above it;
* ``stream`` (alignment, windows, scheduling, the window record) sits on the core;
* ``bus`` (live Zenoh), ``recorders`` (everything that writes a record) and
  ``replay`` (everything that reads one back) sit on the stream;
* ``cli`` sits on everything, argparse lives there and nowhere else, and nothing imports it;
* no module-level import cycle anywhere.
"""
from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
ROOTS = ("cpa_stream", "recorders", "replay")
IO_LIBRARIES = {"zenoh", "mcap", "rerun", "rerun_bindings"}

FOUNDATION = {"errors", "checks", "payload", "tasks"}
CORE = FOUNDATION | {"models", "assess", "sim", "config", "mismatch", "validation", "diagnostics"}
#: area → the areas it may import (besides itself); a new folder must be given its place here
ALLOWED: dict[str, set[str]] = {
    "cpa_stream": set(),
    "errors": set(),
    "checks": {"errors"},
    "payload": {"errors", "checks"},
    "tasks": {"errors"},   # batch work as keyed tasks (cpa_stream/tasks.py): studies and replays hand theirs to a map
    "models": FOUNDATION,
    "assess": FOUNDATION | {"models"},
    "sim": FOUNDATION,
    "config": FOUNDATION | {"sim", "models", "assess"},   # the interval methods a config may name
    "diagnostics": FOUNDATION | {"models", "assess", "sim"},
    "mismatch": FOUNDATION | {"models", "assess", "sim", "config", "diagnostics"},
    "validation": FOUNDATION | {"models", "assess", "sim", "config", "diagnostics", "mismatch"},
    "stream": CORE,
    "bus": CORE | {"cpa_stream", "stream"},
    "recorders": CORE | {"cpa_stream", "stream", "bus"},   # the historian and the publishers ride on Zenoh
    "replay": CORE | {"cpa_stream", "stream", "bus", "recorders"},
    "cli": CORE | {"cpa_stream", "stream", "bus", "recorders", "replay"},
}
#: areas that may import each I/O library
IO_ALLOWED = {"bus": {"zenoh"}, "recorders": {"zenoh", "mcap", "rerun"}, "replay": {"zenoh", "mcap", "rerun"},
              "cli": IO_LIBRARIES}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _area(module: str) -> str:
    parts = module.split(".")
    if parts[0] != "cpa_stream":
        return parts[0]
    return parts[1] if len(parts) > 1 else "cpa_stream"


def _sources() -> list[Path]:
    return sorted(p for root in ROOTS for p in (REPO / root).rglob("*.py") if "__pycache__" not in p.parts)


def _imports(path: Path) -> set[str]:
    """Absolute names of every module imported anywhere in ``path`` (relative imports resolved)."""
    me = _module_name(path)
    package = me if path.name == "__init__.py" else me.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            out.add(module)
            # ``from pkg import sub`` imports the submodule when there is one
            for alias in node.names:
                candidate = f"{module}.{alias.name}"
                if _is_module(candidate):
                    out.add(candidate)
    return out


def _is_module(name: str) -> bool:
    p = REPO.joinpath(*name.split("."))
    return p.with_suffix(".py").exists() or (p / "__init__.py").exists()


GRAPH: dict[str, set[str]] = {
    _module_name(p): {m for m in _imports(p) if m.split(".")[0] in ROOTS and _is_module(m)} for p in _sources()
}


def test_every_area_is_known():
    unknown = sorted({_area(m) for m in GRAPH} - set(ALLOWED))
    assert not unknown, f"areas without a rule in ALLOWED: {unknown}; give each new folder its place in the layers"


@pytest.mark.parametrize("module", sorted(GRAPH), ids=str)
def test_imports_go_one_way(module):
    area = _area(module)
    bad = sorted(d for d in GRAPH[module] if _area(d) != area and _area(d) not in ALLOWED.get(area, set()))
    assert not bad, f"{module} ({area}) imports {bad}: {area} may import only {sorted(ALLOWED.get(area, set()))}"


@pytest.mark.parametrize("path", _sources(), ids=lambda p: str(p.relative_to(REPO)))
def test_io_libraries_and_argparse_stay_in_their_rooms(path):
    module = _module_name(path)
    area = _area(module)
    roots = {m.split(".")[0] for m in _imports(path)}
    bad_io = sorted((roots & IO_LIBRARIES) - IO_ALLOWED.get(area, set()))
    assert not bad_io, f"{module} imports {bad_io}: the {area} layer may not (move that code to bus/, recorders/ or replay/)"
    assert area == "cli" or "argparse" not in roots, f"{module} imports argparse: option parsing lives in cpa_stream/cli/"


def test_nothing_imports_the_cli():
    bad = sorted(f"{m} -> {d}" for m, deps in GRAPH.items() if _area(m) != "cli" for d in deps if _area(d) == "cli")
    assert not bad, bad


def test_no_import_cycle():
    """Tarjan's strongly connected components over every import, lazy ones included."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in GRAPH.get(v, ()):
            # a package's __init__ importing its own submodules is not a cycle with them
            if w.startswith(v + "."):
                continue
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for v in sorted(GRAPH):
        if v not in index:
            visit(v)
    assert not cycles, f"import cycles: {cycles}"


def test_area_graph_is_a_dag():
    edges = defaultdict(set)
    for m, deps in GRAPH.items():
        for d in deps:
            if _area(d) != _area(m):
                edges[_area(m)].add(_area(d))
    seen: dict[str, int] = {}

    def walk(a: str, path: tuple[str, ...]) -> None:
        assert a not in path, f"areas import each other in a circle: {' -> '.join(path + (a,))}"
        if seen.get(a):
            return
        for b in sorted(edges[a]):
            walk(b, path + (a,))
        seen[a] = 1

    for a in sorted(edges):
        walk(a, ())
