"""Loop and group names: each is one key chunk of ``cpa/<name>/<index>`` and one field of the resume log.

A name travels as a single chunk of a Zenoh key expression (the results bus
publishes on ``cpa/<name>/harris``; ``get("cpa/*/window")`` must find it) and as
the first field of the ``--state`` file's ``name<TAB>window`` lines. So a name is
checked once, when the configuration is loaded, against a small documented
character set, :data:`NAME_CHARS`: ASCII letters, digits and ``_ . : -``, at most
:data:`MAX_NAME_LENGTH` characters. That excludes everything with a meaning to
Zenoh (``*`` and ``**`` wildcards, ``$*`` sub-chunk wildcards, ``/`` chunk
separators, a leading ``@`` verbatim chunk, ``?`` and ``#`` selector delimiters),
whitespace (a tab would split a resume-log line) and control characters.

Examples
--------
>>> name_problem("FIC-101.a:b_2") is None
True
>>> name_problem("a$*")
"character '$' at position 1 is not allowed (loop names use A-Z a-z 0-9 _ . : -)"
"""
from __future__ import annotations

import re
import unicodedata

__all__ = ["NAME_CHARS", "MAX_NAME_LENGTH", "name_problem"]

#: The characters a loop or group name may contain (one Zenoh key chunk, no wildcard, no whitespace).
NAME_CHARS = "A-Z a-z 0-9 _ . : -"
MAX_NAME_LENGTH = 128
_ALLOWED = re.compile(r"[A-Za-z0-9_.:\-]")


def _describe(c: str) -> str:
    if c.isprintable() and not c.isspace():
        return repr(c)
    return f"U+{ord(c):04X} ({unicodedata.name(c, 'control character').lower()})"


def name_problem(name: str) -> str | None:
    """Why ``name`` cannot be a loop name (the first bad character and its position), or None."""
    if not name:
        return "it is empty"
    if len(name) > MAX_NAME_LENGTH:
        return f"it has {len(name)} characters, more than {MAX_NAME_LENGTH}"
    for i, c in enumerate(name):
        if not _ALLOWED.fullmatch(c):
            return f"character {_describe(c)} at position {i} is not allowed (loop names use {NAME_CHARS})"
    return None
