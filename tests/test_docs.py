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
