"""Cells of a tabular export: delimiter and decimal mark, numbers, historian bad-value text, mode words.

docs/formats.md#tabular-inputs states the rules these functions implement:

* **Delimiter** (:func:`sniff_dialect`): the one a first line ``sep=;`` names (Excel), else
  of tab, ``;`` and ``,`` the one by which most of the first 60 lines split (quotes
  respected) into one number of fields, at least 2; ties in that order; none
  (one field) means whitespace-separated text, or one column for a ``.csv`` file.
* **Decimal mark**: with a tab or ``;`` delimiter, a comma between digits in a data
  cell makes the comma the decimal mark (European spreadsheets); ``.`` then groups
  thousands (``1.234,5``). With ``,`` or whitespace the mark is ``.``; a quoted
  ``"1,234.5"`` has its thousands commas removed.
* **Bad values** (:data:`BAD_VALUE_WORDS`, a ``[-11059] …`` PI error code, a ``#…``
  spreadsheet error): missing samples, counted per column by their text. Any other
  text in a column of numbers is missing too, counted and named the same way; a
  column whose cells are mostly text is not numbers at all (:func:`read_column`).
* **Mode words** (:data:`MODE_WORDS`): a column that is mostly mode words holds the
  codes of ``cpa_stream.config`` (0 manual, 1 automatic, 2 cascade); a mode word the
  table does not know is a missing sample, counted.
"""
from __future__ import annotations

import csv
import io
import itertools
import re
from collections import Counter
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from cpa_stream.config import MODE_AUTO, MODE_CASCADE, MODE_MANUAL
from cpa_stream.errors import DataFileError

__all__ = ["Dialect", "ColumnRead", "BAD_VALUE_WORDS", "MODE_WORDS", "sniff_dialect", "split_rows", "read_column",
           "to_numbers"]

#: historian status text that stands for "no good value here" (compared lower-case, spaces collapsed):
#: OSIsoft PI system digital states, IP.21 / PHD / DeltaV status words, spreadsheet and database blanks
BAD_VALUE_WORDS = frozenset({
    "bad", "bad input", "bad data", "bad quality", "bad value", "i/o timeout", "no data", "no good data",
    "shutdown", "comm fail", "calc failed", "calc timeout", "pt created", "scan off", "scan timeout", "over range",
    "under range", "out of serv", "out of service", "intf shut", "invalid data", "invalid", "error", "failed",
    "doubtful", "uncertain", "configure", "not connect", "no sample", "no result", "unit down", "equip fail",
    "access denied", "arc off-line", "set to bad", "wrong type", "inp outrange", "n/a", "na", "null", "none",
    "-", "--", "?", "missing", "no value",
})
#: mode text → mode code. Modes in which the PID does not act on its own error (initialisation manual, local
#: override, remote output, out of service) are not controlling, so they read as manual.
MODE_WORDS: dict[str, int] = {
    **dict.fromkeys(("auto", "automatic", "a", "aut"), MODE_AUTO),
    **dict.fromkeys(("cas", "cascade", "c", "rcas", "remote cascade"), MODE_CASCADE),
    **dict.fromkeys(("man", "manual", "m", "iman", "lo", "oos", "rout", "out of service"), MODE_MANUAL),
}
_PI_ERROR = re.compile(r"^\[-?\d+\]")                      # "[-11059] No Good Data For Calculation"
_COMMA_DECIMAL = re.compile(r"^[-+]?[\d. \u00a0']*\d,\d*(?:[eE][-+]?\d+)?$")
_THOUSANDS_POINT = re.compile(r"^[-+]?\d{1,3}(?:,\d{3})+(?:\.\d*)?$")
_THOUSANDS_DOTS = re.compile(r"^[-+]?\d{1,3}(?:\.\d{3})+(?:,\d*)?$")
_CANDIDATES = ("\t", ";", ",")
_SEP_LINE = re.compile(r"^\s*sep=([,;\t|])\s*$")


@dataclass(frozen=True)
class Dialect:
    """How a text file is split: ``delimiter`` None is whitespace; ``decimal`` is ``"."`` or ``","``."""

    delimiter: str | None
    decimal: str = "."
    encoding: str = "UTF-8"

    def describe(self) -> str:
        name = {None: "whitespace", "\t": "tab", ";": "';'", ",": "','", "|": "'|'"}[self.delimiter]
        return (f"{name}-separated" + (", decimal comma" if self.decimal == "," else "")
                + ("" if self.encoding == "UTF-8" else f", {self.encoding}"))


def _support(lines: list[str], delimiter: str) -> int:
    """How many lines split into the most common number of fields, when that number is at least 2."""
    counts = Counter(len(r) for r in csv.reader(lines, delimiter=delimiter))
    fields, n = max(counts.items(), key=lambda kv: (kv[1], kv[0]))
    return n if fields >= 2 else 0


def sniff_dialect(text: str, *, csv_suffix: bool) -> Dialect:
    """The delimiter of the first 60 lines and the decimal mark of the first 200."""
    lines = list(itertools.islice((ln for ln in io.StringIO(text, newline=None)
                                   if ln.strip() and not ln.lstrip().startswith("#")), 202))
    if not lines:
        return Dialect("," if csv_suffix else None)
    hint = _SEP_LINE.match(lines[0])
    if hint:                                              # Excel's "sep=;" first line
        lines = lines[1:]
    support = {d: _support(lines[:60], d) for d in _CANDIDATES} if lines else {}
    best = hint.group(1) if hint else max(_CANDIDATES, key=lambda d: (support.get(d, 0), -_CANDIDATES.index(d)))
    if not hint and not support.get(best):
        return Dialect("," if csv_suffix else None)
    decimal = "."
    if best != ",":
        sample = [c.strip() for row in csv.reader(lines[1:201], delimiter=best) for c in row]
        if any(_COMMA_DECIMAL.match(c) for c in sample):
            decimal = ","
    return Dialect(best, decimal)


def split_rows(text: str, dialect: Dialect, path: str = "") -> list[list[str]]:
    """Rows of cells, blank lines dropped (and ``#`` comment lines of whitespace files).

    LF, CR LF and a lone CR all end a line (files pasted together from different systems).
    """
    if dialect.delimiter is None:
        return [ln.split() for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    stripped, skipped = text.lstrip("\r\n"), 0
    head, _, rest = stripped.partition("\n")
    if _SEP_LINE.match(head):                             # Excel's "sep=;" line: lines are counted from the file's top
        text, skipped = rest, text[: len(text) - len(stripped)].count("\n") + 1
    reader = csv.reader(io.StringIO(text, newline=None), delimiter=dialect.delimiter, strict=True)
    rows, line = [], 1
    try:
        for row in reader:                               # a quoted cell may hold line breaks (a remark column)
            if any(c.strip() for c in row):
                rows.append(row)
            line = reader.line_num + 1
    except csv.Error as exc:                             # a quote never closed, or text after a closing quote
        raise DataFileError(f"{path}: line {line + skipped}: not readable as {dialect.describe()} text ({exc}: "
                            "a quote mark not closed?)") from None
    return rows


def _normalise_number(cell: str, decimal: str) -> str:
    if decimal == ",":
        c = cell.replace(" ", "").replace("\u00a0", "").replace("'", "")
        if _THOUSANDS_DOTS.match(c) or "," in c:
            c = c.replace(".", "")
        return c.replace(",", ".")
    return cell.replace(",", "") if _THOUSANDS_POINT.match(cell) else cell


def to_numbers(cells: list[str], decimal: str = ".") -> tuple[np.ndarray, np.ndarray]:
    """``(values, is_number)``: floats of the cells that are numbers (NaN elsewhere, and for empty cells)."""
    if decimal == ".":
        try:   # the common case: every cell a number (float() takes surrounding spaces)
            return np.array(cells, dtype=float), np.ones(len(cells), bool)
        except ValueError:
            pass
    stripped = [c.strip() for c in cells]
    vals, ok = np.full(len(cells), np.nan), np.zeros(len(cells), bool)
    for i, c in enumerate(stripped):
        if not c:
            continue
        try:
            vals[i], ok[i] = float(_normalise_number(c, decimal)), True
        except ValueError:
            pass
    return vals, ok


def _is_bad_word(word: str) -> bool:
    return word in BAD_VALUE_WORDS or word.startswith("#") or bool(_PI_ERROR.match(word))


@dataclass(frozen=True)
class ColumnRead:
    """One column's cells read: ``values`` (NaN where missing), what the column is, and what became missing.

    ``bad``: historian bad-value text read as missing, by its text; ``text``: other text in a column of numbers,
    read as missing too;
    ``unknown_modes``: words of a mode column that are no mode, read as missing; ``first_text``:
    ``(row index, cell)`` of the first cell that is not a number.
    """

    values: np.ndarray
    kind: Literal["number", "mode", "text"]
    bad: Counter = field(default_factory=Counter)
    text: Counter = field(default_factory=Counter)
    unknown_modes: Counter = field(default_factory=Counter)
    first_text: tuple[int, str] | None = None
    n_text: int = 0


def read_column(cells: list[str], decimal: str = ".") -> ColumnRead:
    """Numbers, mode codes or text: the kind most of the column's non-missing cells have."""
    values, is_num = to_numbers(cells, decimal)
    if is_num.all() or not any(c.strip() for c, ok in zip(cells, is_num) if not ok):
        return ColumnRead(values, "number")
    bad, modes, other, first = Counter(), Counter(), Counter(), None
    codes = values.copy()
    for i in np.flatnonzero(~is_num):
        cell = cells[i].strip()
        if not cell:
            continue
        word = " ".join(cell.lower().split())
        first = first or (int(i), cell)
        if _is_bad_word(word):
            bad[cell] += 1
        elif word in MODE_WORDS:
            modes[cell] += 1
            codes[i] = MODE_WORDS[word]
        else:
            other[cell] += 1
    n_num, n_mode, n_other = int(is_num.sum()), sum(modes.values()), sum(other.values())
    valid = n_num + n_mode + n_other
    if n_mode and 2 * n_mode > valid:
        return ColumnRead(codes, "mode", bad=bad, unknown_modes=other, first_text=first)
    if 2 * n_num > valid or valid == 0:
        return ColumnRead(values, "number", bad=bad, text=modes + other, first_text=first)
    return ColumnRead(values, "text", first_text=first, n_text=len(cells) - n_num)
