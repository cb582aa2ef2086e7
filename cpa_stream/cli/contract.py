"""The exit-status contract every ``cpa-stream`` verb keeps, and the output-path check.

========  ==============================================================================
status    meaning
========  ==============================================================================
0         done; the input was whole
2         usage error or unusable input; nothing assessed (reason on stderr)
3         results written, but the input was damaged or partly unusable (truncated log,
          skipped chunk, loops without data, windows refused); one line on stderr says
          what was lost
1         internal error (a bug; the traceback is on stderr)
========  ==============================================================================

:data:`EPILOG` is the one text that states it: ``cpa-stream VERB --help`` of every
verb ends with it, and the README quotes it.
"""
from __future__ import annotations

import os
import sys
from collections.abc import Iterable
from pathlib import Path

from cpa_stream.errors import InvalidParameterError

__all__ = ["EXIT_OK", "EXIT_INTERNAL", "EXIT_BAD_INPUT", "EXIT_PARTIAL", "EPILOG", "OUTPUT_OPTIONS",
           "finish", "check_output_paths", "check_output_path"]

EXIT_OK, EXIT_INTERNAL, EXIT_BAD_INPUT, EXIT_PARTIAL = 0, 1, 2, 3

EPILOG = ("exit status: 0 = done, the input was whole; 2 = usage error or unusable input, nothing assessed; "
          "3 = results written, but the input was damaged or partly unusable (truncated log, skipped chunk, "
          "loops without data, windows refused), with a one-line summary of what was lost on stderr; "
          "1 = internal error (a bug).")

#: argparse destinations that name files a verb writes (checked before any work starts)
OUTPUT_OPTIONS: dict[str, str] = {"json": "--json", "save": "--save", "report": "--report", "out": "--out",
                                  "out_model": "--out-model"}


def finish(verb: str, losses: Iterable[str], *, file=None) -> int:
    """:data:`EXIT_PARTIAL` with one stderr line naming what was lost, or :data:`EXIT_OK` when nothing was."""
    lost = [x for x in losses if x]
    if not lost:
        return EXIT_OK
    print(f"cpa-stream {verb}: partial result (exit {EXIT_PARTIAL}): " + "; ".join(lost), file=file or sys.stderr)
    return EXIT_PARTIAL


def check_output_path(path: str, option: str) -> Path:
    """Refuse an output path that cannot be written, before any work; create a missing parent directory."""
    p = Path(path)
    if p.is_dir():
        raise InvalidParameterError(f"{option}: {path!r} is a directory; expected a file to write")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.exists():
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise InvalidParameterError(f"{option}: cannot create the directory {str(parent)!r} for {path!r} "
                                        f"({exc.strerror or exc})") from None
    elif not parent.is_dir():
        raise InvalidParameterError(f"{option}: {str(parent)!r} is not a directory, so {path!r} cannot be written")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise InvalidParameterError(f"{option}: the directory {str(parent)!r} is not writable")
    if p.exists() and not os.access(p, os.W_OK):
        raise InvalidParameterError(f"{option}: {path!r} exists and is not writable")
    return p


def check_output_paths(args) -> None:
    """:func:`check_output_path` for every output option a verb was given (``-`` is stdout)."""
    for dest, option in OUTPUT_OPTIONS.items():
        value = getattr(args, dest, None)
        if isinstance(value, str) and value and value != "-":
            check_output_path(value, option)
