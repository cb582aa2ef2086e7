"""Tabular data files for batch assessment: CSV, delimited or whitespace-separated text, Parquet.

docs/formats.md#tabular-inputs: one column per tag with a header row, or the long
format of one row per (tag, time, value). The time column is found by name (``t``
in seconds first, then ``Timestamp``, ``Time``, ``Date`` … :mod:`replay.tabular_time`)
and read as seconds; without one the caller supplies ``ts_s``. Whitespace files
without a header take column names from ``columns=`` or are addressed by 1-based
index (``col1``, ``col2``, …, which is what ``--column N`` selects). Delimiter,
decimal mark, historian bad-value text and mode words: :mod:`replay.tabular_cells`.

Bad cells never vanish silently: bad-value text becomes a missing sample counted
per column (:meth:`Table.losses`); a column of mostly text is not numbers, and
asking for it is an error naming a row and the cell. Empty cells and ``nan`` become
NaN and are reported by the caller's window marking. A UTF-8 byte-order mark
(spreadsheet exports) is not part of the first column's name. Repeated time stamps
(a historian export that writes a row twice) keep their first row and are counted
in :attr:`Table.duplicates`; time that goes backwards is an error naming the row.
"""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field, replace
from datetime import datetime, timedelta, timezone
from pathlib import Path
from typing import Literal

import numpy as np

from cpa_stream.errors import DataFileError
from replay.tabular_cells import Dialect, read_column, sniff_dialect, split_rows, to_numbers
from replay.tabular_time import (find_time_column, localise, looks_like_time, normalise_name, numbers_to_seconds,
                                 to_seconds)
from replay.tabular_time import time_zone as time_zone_of

__all__ = ["Table", "read_table", "detect_format", "TAG_NAMES", "VALUE_NAMES"]

Format = Literal["csv", "whitespace", "parquet"]
#: long-format headers (normalised as the time column's): the tag column and the value column
TAG_NAMES = ("tag", "tagname", "name", "point", "pointname", "item", "itemid", "tagid", "signal", "variable")
VALUE_NAMES = ("value", "val", "pointvalue", "tagvalue")


def _words(counts: Counter, n: int = 3) -> str:
    top = counts.most_common(n)
    more = len(counts) - len(top)
    return ", ".join(f"{w!r} {k}" for w, k in top) + (f", {more} other word(s)" if more > 0 else "")


@dataclass(frozen=True)
class Table:
    """Columns of one file, all the same length, and what reading them lost.

    ``bad_cells``: per column, the historian bad-value text read as missing and how often; ``text_cells``: other
    text in a column of numbers, read as missing too; ``unknown_modes``: per mode column,
    words that are no mode (read as missing); ``mode_columns``: columns read from mode words;
    ``text_columns``: columns that are not numbers, each with the sentence that says so; ``absent``: per tag
    of a long-format file, the time stamps with no row of it; ``time_column``, ``time_kind``: which column
    gave ``t`` and how its cells were read; ``dialect``: how the text was split.
    """

    columns: dict[str, np.ndarray]
    t: np.ndarray | None
    path: str
    format: str
    duplicates: int = 0
    first_duplicate_t: float | None = None
    time_column: str | None = None
    time_kind: str = ""
    dialect: str = ""
    bad_cells: dict[str, Counter] = field(default_factory=dict)
    text_cells: dict[str, Counter] = field(default_factory=dict)
    unknown_modes: dict[str, Counter] = field(default_factory=dict)
    mode_columns: tuple[str, ...] = ()
    text_columns: dict[str, str] = field(default_factory=dict)
    absent: dict[str, int] = field(default_factory=dict)
    long_format: bool = False
    header_rows_skipped: int = 0
    preamble_rows: int = 0
    summary_rows_skipped: int = 0

    def duplicates_message(self) -> str:
        """One sentence on the repeated time stamps (empty when there were none)."""
        if not self.duplicates:
            return ""
        return (f"{self.path}: {self.duplicates} duplicated time stamp(s) in {self.time_column or 't'!r} (first at "
                f"t = {self.first_duplicate_t:g} s); the first row of each was kept")

    def losses(self, names=None) -> list[str]:
        """Phrases for what reading lost in ``names`` (default: every column), duplicated stamps included."""
        names = list(self.columns) if names is None else [n for n in names if n in self.columns]
        out = [self.duplicates_message()] if self.duplicates else []
        for n in names:
            if self.bad_cells.get(n):
                out.append(f"{n}: {sum(self.bad_cells[n].values())} bad-value cell(s) read as missing "
                           f"({_words(self.bad_cells[n])})")
            if self.text_cells.get(n):
                out.append(f"{n}: {sum(self.text_cells[n].values())} text cell(s) that are no number read as "
                           f"missing ({_words(self.text_cells[n])})")
            if self.unknown_modes.get(n):
                out.append(f"{n}: {sum(self.unknown_modes[n].values())} cell(s) of an unknown mode read as missing "
                           f"({_words(self.unknown_modes[n])})")
            if self.absent.get(n):
                out.append(f"{n}: no row at {self.absent[n]} of the file's {len(self.t)} time stamps (missing; "
                           "a long export of sampled or interpolated values shares one grid)")
        return out

    def timing_message(self) -> str:
        """One sentence on irregular time stamps (empty when every step is within half a median step)."""
        if self.t is None or len(self.t) < 3:
            return ""
        step = np.diff(self.t)
        ts = float(np.median(step))
        off = np.abs(step - ts) > ts / 2
        if not off.any():
            return ""
        gaps = step > 1.5 * ts
        return (f"{self.path}: irregular time stamps in {self.time_column!r}: {int(off.sum())} of {step.size} steps "
                f"differ from the median step {ts:g} s by more than half of it ({int(gaps.sum())} longer, largest "
                f"{float(step.max()):g} s); samples are placed on the grid t0 + k·{ts:g} s, not resampled: "
                "empty slots are gaps and two samples in one slot keep the first")

    def notes(self) -> list[str]:
        """Sentences on how the file was read that lose nothing: rows of units skipped, irregular stamps."""
        out = []
        if self.preamble_rows:
            out.append(f"{self.path}: {self.preamble_rows} line(s) before the header (title, query, time range) "
                       "skipped")
        if self.header_rows_skipped:
            out.append(f"{self.path}: {self.header_rows_skipped} row(s) under the header without a time stamp or "
                       "a number (descriptions, units) skipped")
        if "day and month both fit" in self.time_kind:
            out.append(f"{self.path}: the time column {self.time_column!r} fits both day/month orders; read as "
                       f"{self.time_kind.split('read as ')[-1]}")
        if self.summary_rows_skipped:
            out.append(f"{self.path}: {self.summary_rows_skipped} row(s) after the data whose time cell is a word "
                       "(totals, averages) skipped")
        return out + [m for m in (self.timing_message(),) if m]

    @property
    def n_rows(self) -> int:
        return len(next(iter(self.columns.values()))) if self.columns else 0

    def column(self, name: str) -> np.ndarray:
        if name in self.text_columns:
            raise DataFileError(self.text_columns[name])
        try:
            return self.columns[name]
        except KeyError:
            raise DataFileError(
                f"{self.path}: no column {name!r}; available: {', '.join(self.columns)}"
            ) from None


def detect_format(path: str | Path) -> Format:
    suffix = Path(path).suffix.lower()
    if suffix == ".csv":
        return "csv"
    if suffix in (".parquet", ".pq"):
        return "parquet"
    return "whitespace"


def _is_header(row: list[str], decimal: str) -> bool:
    _, ok = to_numbers(row, decimal)
    return any(c.strip() and not k for c, k in zip(row, ok))


def _rectangular(body: list[list[str]], n: int, path: str, first: int) -> list[list[str]]:
    """Rows of ``n`` fields; empty fields after the last (a trailing delimiter) are dropped."""
    out = []
    for r, row in enumerate(body):
        if len(row) > n and not any(c.strip() for c in row[n:]):
            row = row[:n]
        if len(row) != n:
            raise DataFileError(f"{path}: row {first + r} has {len(row)} fields, expected {n}")
        out.append(row)
    return out


def _decode(data: bytes, path: str) -> tuple[str, str]:
    """UTF-8 (a byte-order mark is not part of column 1's name), UTF-16 with its byte-order mark (a spreadsheet's
    "Unicode text"), else Windows-1252 (a European spreadsheet's CSV); bytes with NUL in them are no text file."""
    if data[:2] in (b"\xff\xfe", b"\xfe\xff"):
        try:
            return data.decode("utf-16"), "UTF-16"
        except UnicodeDecodeError as exc:
            raise DataFileError(f"{path}: UTF-16 byte-order mark, but not UTF-16 text ({exc.reason})") from None
    try:
        return data.decode("utf-8-sig"), "UTF-8"
    except UnicodeDecodeError as exc:
        if b"\x00" in data:
            raise DataFileError(f"{path}: not a text file (NUL bytes; not UTF-8: {exc.reason} at byte "
                                f"{exc.start})") from None
        try:
            return data.decode("cp1252"), "Windows-1252"
        except UnicodeDecodeError:
            raise DataFileError(f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None


def _cells(path: str, fmt: Format, columns: list[str] | None) -> tuple[list[str], list[list[str]], int, Dialect, int]:
    """Header names, rectangular data rows, the file row of the first data row, the dialect, preamble lines."""
    text, encoding = _decode(Path(path).read_bytes(), path)
    dialect = replace(sniff_dialect(text, csv_suffix=fmt == "csv"), encoding=encoding)
    rows = split_rows(text, dialect, path)
    if not rows:
        raise DataFileError(f"{path}: the file holds no data rows")
    preamble = _preamble(rows) if dialect.delimiter is not None else 0
    rows = rows[preamble:]
    if _is_header(rows[0], dialect.decimal):
        names, body, first = [c.strip() for c in rows[0]], rows[1:], 2 + preamble
        while names and not names[-1] and len(names) > 1:        # a trailing delimiter on the header
            names.pop()
        names = [n or f"col{i + 1}" for i, n in enumerate(names)]  # an empty header cell (often the time's)
        if columns:
            raise DataFileError(f"{path}: the file has a header row; do not also pass column names")
    else:
        body, first = rows, 1 + preamble
        names = list(columns) if columns else [f"col{i + 1}" for i in range(len(rows[0]))]
        if len(names) != len(rows[0]):
            raise DataFileError(f"{path}: {len(names)} column names given, but rows have {len(rows[0])} fields")
    if len(set(names)) != len(names):
        raise DataFileError(f"{path}: duplicate column names in {names}")
    if not body:
        raise DataFileError(f"{path}: header but no data rows")
    return names, _rectangular(body, len(names), path, first), first, dialect, preamble


def _preamble(rows: list[list[str]], most: int = 20) -> int:
    """Leading lines (an export's title, query, time range) with fewer fields than the table's rows, less one."""
    counts = Counter(len(r) for r in rows[:60])
    fields = max(counts.items(), key=lambda kv: (kv[1], kv[0]))[0]
    k = 0
    while k < min(most, len(rows) - 1) and len(rows[k]) < fields - 1:
        k += 1
    return k


def _long_columns(names: list[str]) -> tuple[str, str] | None:
    norm = {normalise_name(n): n for n in names}
    tag = next((norm[k] for k in TAG_NAMES if k in norm), None)
    value = next((norm[k] for k in VALUE_NAMES if k in norm), None)
    return (tag, value) if tag and value else None


def _pivot(tags: list[str], t: np.ndarray, cells: list[str]):
    """Long rows to one column of cells per tag on the union of the time stamps; what each tag lacks."""
    grid = np.unique(t)
    slot = np.searchsorted(grid, t)
    wide: dict[str, list[str]] = {}
    seen: dict[str, set] = {}
    dups, first_dup = 0, None
    for tag, k, cell in zip(tags, slot.tolist(), cells):
        col = wide.setdefault(tag.strip(), [""] * grid.size)
        got = seen.setdefault(tag.strip(), set())
        if k in got:
            dups += 1
            first_dup = float(grid[k]) if first_dup is None else min(first_dup, float(grid[k]))
            continue
        got.add(k)
        col[k] = cell
    absent = {tag: grid.size - len(got) for tag, got in seen.items() if len(got) < grid.size}
    return grid, wide, absent, (dups, first_dup)


def _units_rows(raw: dict, tname: str, decimal: str, most: int = 5) -> int:
    """Rows under the header that hold descriptions or units (no time stamp, no number in any cell)."""
    cells = raw[tname]
    if not isinstance(cells, list):
        return 0
    k = 0
    while k < min(most, len(cells) - 1) and not looks_like_time(cells[k]) and not any(
            isinstance(c, list) and to_numbers([c[k]], decimal)[1][0] for c in raw.values()):
        k += 1
    return k


def _summary_rows(cells: list[str], most: int = 5) -> int:
    """Rows at the end whose time cell is a word without digits (a spreadsheet's "Average", "Total")."""
    k = 0
    while k < min(most, len(cells) - 1) and cells[-1 - k].strip() and not any(ch.isdigit() for ch in cells[-1 - k]):
        k += 1
    return k


def _parquet_columns(path: str, zone=None) -> dict[str, np.ndarray | list[str]]:
    try:
        import pyarrow.parquet as pq
    except ImportError:  # pragma: no cover - depends on the install
        raise DataFileError("reading Parquet needs pyarrow: pip install 'cpa-stream[parquet]'") from None
    try:
        table = pq.read_table(path)
    except Exception as exc:  # pyarrow raises several unrelated types
        raise DataFileError(f"{path}: not a readable Parquet file ({exc})") from None
    out: dict[str, np.ndarray | list[str]] = {}
    for name in table.column_names:
        arr = table.column(name).to_numpy(zero_copy_only=False)
        if np.issubdtype(arr.dtype, np.datetime64):
            us = arr.astype("datetime64[us]").astype(np.int64)
            if zone is not None and getattr(table.schema.field(name).type, "tz", None) is None:
                wall = [datetime(1970, 1, 1) + timedelta(microseconds=int(x)) for x in us]
                us = localise(wall, zone, path=path, name=name, first_row=2)
            out[name] = us / 1e6
        elif arr.dtype.kind in "biuf":
            out[name] = arr.astype(float)
        else:
            out[name] = ["" if x is None else str(x) for x in arr]
    return out


def _time_seconds(cells, name: str, path: str, first: int, decimal: str, zone) -> tuple[np.ndarray, str]:
    if isinstance(cells, np.ndarray):
        return numbers_to_seconds(cells, name)
    return to_seconds(cells, name, path=path, first_row=first, decimal=decimal, zone=zone)


def _assemble(path: str, fmt: str, raw: dict, first: int, dialect: Dialect | None, zone=None) -> Table:
    decimal = dialect.decimal if dialect else "."
    names = list(raw)
    tname, tod = find_time_column(names, [c[0] if isinstance(c, list) and c else "" for c in raw.values()])
    t, kind, absent, long_dups = None, "", {}, (0, None)
    skipped = _units_rows(raw, tname, decimal) if tname is not None else 0
    tail = _summary_rows(raw[tname]) if tname is not None and isinstance(raw[tname], list) else 0
    if skipped or tail:
        end = len(raw[tname]) - tail
        raw = {n: c[skipped:end] if isinstance(c, list) else c for n, c in raw.items()}
        first += skipped
    if tname is not None:
        cells = raw.pop(tname)
        if tod:
            cells = [f"{d.strip()} {x.strip()}" for d, x in zip(cells, raw.pop(tod))]
        t, kind = _time_seconds(cells, tname, path, first, decimal, zone)
        if tod:
            tname = f"{tname} + {tod}"
    long = _long_columns(list(raw)) if t is not None else None
    if long and all(isinstance(raw[c], list) for c in long):
        t, raw, absent, long_dups = _pivot(raw[long[0]], t, raw[long[1]])
    cols, bad, other, unknown, modes, text = {}, {}, {}, {}, [], {}
    for name, cells in raw.items():
        if isinstance(cells, np.ndarray):
            cols[name] = cells
            continue
        rd = read_column(cells, decimal)
        if rd.kind == "text":
            r, cell = rd.first_text
            text[name] = (f"{path}: row {first + r}, column {name!r}: {cell!r} is not a number ({rd.n_text} of "
                          f"{len(cells)} cells of the column are text, so it is not read as numbers)")
            continue
        cols[name] = rd.values
        if rd.bad:
            bad[name] = rd.bad
        if rd.text:
            other[name] = rd.text
        if rd.kind == "mode":
            modes.append(name)
            if rd.unknown_modes:
                unknown[name] = rd.unknown_modes
    dups, first_dup = long_dups
    if t is not None and not long:
        t, cols, dups, first_dup = _drop_repeated_times(t, cols, path, tname)
    return Table(columns=cols, t=t, path=path, format=fmt, duplicates=dups, first_duplicate_t=first_dup,
                 time_column=tname, time_kind=kind, dialect=dialect.describe() if dialect else "",
                 bad_cells=bad, text_cells=other, unknown_modes=unknown, mode_columns=tuple(modes), text_columns=text,
                 absent=absent, long_format=bool(long), header_rows_skipped=skipped, summary_rows_skipped=tail)


def read_table(path: str | Path, *, fmt: Format | None = None, columns: list[str] | None = None,
               time_zone: str | None = None) -> Table:
    """Read a tabular data file into named float columns.

    Parameters
    ----------
    path : str or Path
    fmt : {"csv", "whitespace", "parquet"}, optional
        Detected from the suffix when omitted (``.csv``, ``.parquet``; anything else
        is text whose first line says its delimiter, docs/formats.md#tabular-inputs).
    columns : list of str, optional
        Names for a header-less whitespace/CSV file.
    time_zone : str, optional
        IANA zone (``Europe/Berlin``) whose wall clock wrote the stamps that carry no
        offset; they are read as UTC when omitted (docs/formats.md#tabular-inputs).

    Examples
    --------
    >>> import tempfile, os
    >>> p = os.path.join(tempfile.mkdtemp(), "x.csv")
    >>> _ = open(p, "w").write("Timestamp;y\\n2024-03-01T00:00:00Z;1,5\\n2024-03-01T00:00:10Z;Bad Input\\n")
    >>> tab = read_table(p)
    >>> tab.t.tolist(), tab.column("y").tolist(), tab.losses()
    ([1709251200.0, 1709251210.0], [1.5, nan], ["y: 1 bad-value cell(s) read as missing ('Bad Input' 1)"])
    """
    path = str(path)
    if not Path(path).is_file():
        raise FileNotFoundError(f"no such data file: {path}")
    if Path(path).suffix.lower() in (".xlsx", ".xlsm", ".xls", ".ods"):
        raise DataFileError(f"{path}: a spreadsheet workbook is not read; save the sheet as CSV (or tab-separated "
                            "text) and assess that file")
    zone = time_zone_of(time_zone) if time_zone else None
    fmt = fmt or detect_format(path)
    if fmt not in ("csv", "whitespace", "parquet"):
        raise DataFileError(f"unknown format {fmt!r}; valid: csv, whitespace, parquet")
    if fmt == "parquet":
        return _assemble(path, fmt, _parquet_columns(path, zone), 2, None, zone)
    names, body, first, dialect, preamble = _cells(path, fmt, columns)
    raw = dict(zip(names, map(list, zip(*body))))
    return replace(_assemble(path, fmt, raw, first, dialect, zone), preamble_rows=preamble)


def _when(t: float) -> str:
    """Seconds as written, or a UTC date-time for seconds since the epoch (a stamp that was a date-time)."""
    if abs(t) < 1e8:
        return f"{t:g}"
    return datetime.fromtimestamp(t, timezone.utc).isoformat().replace("+00:00", "Z")


def _drop_repeated_times(t: np.ndarray, cols: dict[str, np.ndarray], path: str, name: str = "t"):
    """Keep the first row of each repeated time stamp; refuse time that goes back or is not finite."""
    if not np.isfinite(t).all():
        row = int(np.flatnonzero(~np.isfinite(t))[0])
        raise DataFileError(f"{path}: the time column {name!r} has a missing or non-finite value in data row {row + 1}")
    step = np.diff(t)
    if (step < 0).any():
        i = int(np.flatnonzero(step < 0)[0])
        hint = (" (a local clock without offset at a daylight-saving change? name its zone with --time-zone)"
                if abs(t[i + 1] - t[i] + 3600) <= max(float(np.median(np.abs(step))), 1.0) else "")
        raise DataFileError(f"{path}: the time column {name!r} goes back at data row {i + 2} ({_when(t[i])} -> "
                            f"{_when(t[i + 1])}); expected increasing time stamps{hint}")
    repeat = np.r_[False, step == 0]
    if not repeat.any():
        return t, cols, 0, None
    first = float(t[int(np.flatnonzero(repeat)[0])])
    return t[~repeat], {k: v[~repeat] for k, v in cols.items()}, int(repeat.sum()), first
