"""The shipped documentation holds together: no citation of unshipped notes, every anchor and link resolves.

* Nothing that ships (library, recorders, replay, benchmarks, examples, README,
  docs) cites the internal notes ``SPEC``, ``DESIGN`` or ``STACK-NOTES``; the
  definitions they held live in ``docs/methods.md`` and ``docs/formats.md``.
* Every ``docs/<file>.md#<anchor>`` written anywhere in the repository, and every
  ``[text](file.md#anchor)`` / ``[text](#anchor)`` link inside the Markdown files,
  names a heading of that file, by GitHub's anchor rule (:func:`github_slug`).
* Every relative Markdown link or image in the README and ``docs/`` points at a
  file that exists.
"""
from __future__ import annotations

import re
from functools import lru_cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SHIPPED = ("cpa_stream", "recorders", "replay", "benchmarks", "examples", "docs")
TEXT_SUFFIXES = {".py", ".md", ".toml", ".txt", ".cfg", ".ini", ".json5"}
#: a reference to one of the unshipped notes; ``metavar="SPEC"`` (a mismatch spec string) is not one
NOTE_REF = re.compile(r"\b(?:SPEC|DESIGN)\b|STACK-NOTES")
NOT_A_REF = re.compile(r"""metavar=["']SPEC["']""")
DOC_ANCHOR = re.compile(r"docs/([\w.-]+\.md)#([\w-]+)")
MD_LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")
HEADING = re.compile(r"^(#{1,6})\s+(.*?)\s*#*\s*$")


def github_slug(text: str) -> str:
    """GitHub's heading anchor: inline markup dropped, lower case, punctuation removed, spaces to hyphens.

    >>> github_slug("Harris horizon b"), github_slug("Bootstrap-t interval"), github_slug("Why no `BCa`?")
    ('harris-horizon-b', 'bootstrap-t-interval', 'why-no-bca')
    """
    text = re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", text)  # links keep their text
    text = text.replace("`", "").replace("*", "")
    text = re.sub(r"<[^>]+>", "", text).strip().lower()
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


@lru_cache(maxsize=None)
def anchors(path: Path) -> frozenset[str]:
    """Every heading anchor of a Markdown file, with GitHub's ``-1``, ``-2`` suffixes for repeats."""
    seen: dict[str, int] = {}
    out = set()
    fence = False
    for line in path.read_text(encoding="utf-8").splitlines():
        if line.lstrip().startswith(("```", "~~~")):
            fence = not fence
            continue
        m = None if fence else HEADING.match(line)
        if not m:
            continue
        slug = github_slug(m.group(2))
        n = seen.get(slug, 0)
        seen[slug] = n + 1
        out.add(slug if n == 0 else f"{slug}-{n}")
    return frozenset(out)


def _files(*tops: str, suffixes=TEXT_SUFFIXES) -> list[Path]:
    out = []
    for top in tops:
        p = ROOT / top
        if p.is_file():
            out.append(p)
        elif p.is_dir():
            out += [f for f in sorted(p.rglob("*")) if f.is_file() and f.suffix in suffixes
                    and "__pycache__" not in f.parts and ".venv" not in f.parts]
    return out


def _repo_text_files() -> list[Path]:
    tops = [p.name for p in ROOT.iterdir() if not p.name.startswith(".") and p.name not in (".venv", "build", "dist")]
    return _files(*tops)


def _md_files() -> list[Path]:
    return _files("README.md", "CHANGELOG.md", "docs", suffixes={".md"})


def _lines(path: Path):
    for no, line in enumerate(path.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
        yield no, line


def test_github_slug_rules():
    assert github_slug("Results on the bus") == "results-on-the-bus"
    assert github_slug("SISO mismatch") == "siso-mismatch"
    assert github_slug("Model class comparison (AIC)") == "model-class-comparison-aic"
    assert github_slug("τ_s and η") == "τ_s-and-η"


def test_shipped_files_cite_no_internal_notes():
    bad = []
    for path in _files(*SHIPPED, "README.md", "CHANGELOG.md"):
        for no, line in _lines(path):
            if NOTE_REF.search(NOT_A_REF.sub("", line)):
                bad.append(f"{path.relative_to(ROOT)}:{no}: {line.strip()[:100]}")
    assert not bad, "references to documents the repository does not ship:\n" + "\n".join(bad)


def test_every_cited_doc_anchor_resolves():
    bad, seen = [], 0
    for path in _repo_text_files():
        if path == Path(__file__).resolve():
            continue
        for no, line in _lines(path):
            for name, anchor in DOC_ANCHOR.findall(line):
                seen += 1
                target = ROOT / "docs" / name
                if not target.is_file():
                    bad.append(f"{path.relative_to(ROOT)}:{no}: docs/{name} does not exist")
                elif anchor not in anchors(target):
                    bad.append(f"{path.relative_to(ROOT)}:{no}: docs/{name}#{anchor} is no heading of docs/{name}")
    assert seen > 0, "no docs/*.md#anchor citation found: the pattern is broken"
    assert not bad, "\n".join(bad)


def _targets(path: Path):
    fence = False
    for no, line in _lines(path):
        if line.lstrip().startswith(("```", "~~~")):
            fence = not fence
            continue
        if fence:
            continue
        for target in MD_LINK.findall(re.sub(r"`[^`]*`", "", line)):
            if re.match(r"[a-z][a-z0-9+.-]*:", target):  # http:, https:, mailto: ...
                continue
            yield no, target


@pytest.mark.parametrize("path", _md_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_markdown_links_resolve(path):
    bad = []
    for no, target in _targets(path):
        file_part, _, anchor = target.partition("#")
        dest = path if not file_part else (path.parent / file_part).resolve()
        if not dest.exists():
            bad.append(f"{path.relative_to(ROOT)}:{no}: {target} -> no such file")
        elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
            bad.append(f"{path.relative_to(ROOT)}:{no}: {target} -> no heading '{anchor}' in {dest.name}")
    assert not bad, "\n".join(bad)


def test_methods_and_formats_state_their_own_anchors():
    """Each 'Anchor: `docs/x.md#slug`' line names the anchor of the heading right above it."""
    bad = []
    for name in ("methods.md", "formats.md"):
        path = ROOT / "docs" / name
        heading = None
        for no, line in _lines(path):
            m = HEADING.match(line)
            if m:
                heading = github_slug(m.group(2))
            elif line.startswith("Anchor:"):
                cited = DOC_ANCHOR.findall(line)
                if not cited or cited[0] != (name, heading):
                    bad.append(f"docs/{name}:{no}: {line!r} under heading #{heading}")
    assert not bad, "\n".join(bad)


#: a dotted name of the package written in prose or a docstring: ``cpa_stream.models.arma.fit_arma``
DOTTED = re.compile(r"\bcpa_stream(?:\.[A-Za-z_]\w*)+")


def _resolves(dotted: str) -> bool:
    """The longest importable module prefix of ``dotted``, then attributes (or dataclass fields) for the rest."""
    import dataclasses
    import importlib

    parts = dotted.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        for name in parts[i:]:
            if hasattr(obj, name):
                obj = getattr(obj, name)
            elif dataclasses.is_dataclass(obj) and name in {f.name for f in dataclasses.fields(obj)}:
                return True
            else:
                return False
        return True
    return False


def test_every_dotted_package_name_resolves():
    """A module or function the docs or docstrings name exists under that name (files moved in the house redesign)."""
    bad = []
    for path in _files(*SHIPPED, "README.md"):
        for no, line in _lines(path):
            for name in DOTTED.findall(line):
                if not _resolves(name.rstrip(".")):
                    bad.append(f"{path.relative_to(ROOT)}:{no}: {name}")
    assert not bad, "names of the package that do not resolve:\n" + "\n".join(bad)


def _defaults_table() -> dict[str, str]:
    text = (ROOT / "docs" / "formats.md").read_text(encoding="utf-8")
    section = text.split("### Defaults table", 1)[1].split("\n### ", 1)[0]
    rows = {}
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) >= 3 and cells[0].startswith("`") and cells[0] != "key":
            rows[cells[0].strip("`")] = cells[2]
    return rows


def test_defaults_table_matches_the_config():
    """docs/formats.md#defaults-table lists every key of ``[defaults]`` with the default the code uses."""
    import dataclasses
    import json

    from cpa_stream.config.loops import Defaults

    rows = _defaults_table()
    code = {f.name: f.default for f in dataclasses.fields(Defaults)}
    assert set(rows) == set(code), f"table keys differ from the config: {set(rows) ^ set(code)}"
    bad = []
    for key, value in code.items():
        shown = rows[key].strip("`")
        if value is None:
            ok = shown.lower() == "none"
        else:
            want = list(value) if isinstance(value, tuple) else value
            try:
                ok = json.loads(shown) == want
            except json.JSONDecodeError:
                ok = False
        if not ok:
            bad.append(f"{key}: table says {rows[key]}, the code {value!r}")
    assert not bad, "\n".join(bad)
