"""Tabular data files for batch assessment: CSV, whitespace-separated text, Parquet.

docs/formats.md#tabular-inputs: one column per tag with a header row; the time column is ``t``
(seconds) or absent (then the caller supplies ``ts_s``). Whitespace files without a
header take column names from ``columns=`` or are addressed by 1-based index
(``col1``, ``col2``, …, which is what ``--column N`` selects).

Bad cells never vanish silently: a non-numeric cell is an error naming the row
and column; empty cells and ``nan`` become NaN and are reported by the caller's
window marking. A UTF-8 byte-order mark (spreadsheet exports) is not part of the
first column's name. Repeated time stamps (a historian export that writes a row
twice) keep their first row and are counted in :attr:`Table.duplicates`; time
that goes backwards is an error naming the row.
"""
from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from cpa_stream.errors import DataFileError

__all__ = ["Table", "read_table", "detect_format"]

Format = Literal["csv", "whitespace", "parquet"]


@dataclass(frozen=True)
class Table:
    """Columns of one file, all the same length."""

    columns: dict[str, np.ndarray]
    t: np.ndarray | None
    path: str
    format: str
    duplicates: int = 0
    first_duplicate_t: float | None = None

    def duplicates_message(self) -> str:
        """One sentence on the repeated time stamps (empty when there were none)."""
        if not self.duplicates:
            return ""
        return (f"{self.path}: {self.duplicates} duplicated time stamp(s) in 't' (first at t = "
                f"{self.first_duplicate_t:g} s); the first row of each was kept")

    @property
    def n_rows(self) -> int:
        return len(next(iter(self.columns.values()))) if self.columns else 0

    def column(self, name: str) -> np.ndarray:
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


def _to_float(cells: list[list[str]], names: list[str], path: str, first_row: int) -> dict[str, np.ndarray]:
    out = {n: np.empty(len(cells)) for n in names}
    for r, row in enumerate(cells):
        if len(row) != len(names):
            raise DataFileError(
                f"{path}: row {first_row + r} has {len(row)} fields, expected {len(names)}"
            )
        for name, cell in zip(names, row):
            cell = cell.strip()
            try:
                out[name][r] = float(cell) if cell else np.nan
            except ValueError:
                raise DataFileError(
                    f"{path}: row {first_row + r}, column {name!r}: {cell!r} is not a number"
                ) from None
    return out


def _is_header(row: list[str]) -> bool:
    try:
        [float(c) for c in row if c.strip()]
    except ValueError:
        return True
    return False


def _split_rows(text: str, fmt: Format) -> list[list[str]]:
    if fmt == "csv":
        return [row for row in csv.reader(io.StringIO(text)) if any(c.strip() for c in row)]
    return [line.split() for line in text.splitlines() if line.strip() and not line.lstrip().startswith("#")]


def _read_text(path: str, fmt: Format, columns: list[str] | None) -> dict[str, np.ndarray]:
    try:
        text = Path(path).read_text(encoding="utf-8-sig")   # a byte-order mark must not rename column 1
    except UnicodeDecodeError as exc:
        raise DataFileError(f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    rows = _split_rows(text, fmt)
    if not rows:
        raise DataFileError(f"{path}: the file holds no data rows")
    if _is_header(rows[0]):
        names, body, first = [c.strip() for c in rows[0]], rows[1:], 2
        if columns:
            raise DataFileError(f"{path}: the file has a header row; do not also pass column names")
    else:
        body, first = rows, 1
        names = list(columns) if columns else [f"col{i + 1}" for i in range(len(rows[0]))]
        if len(names) != len(rows[0]):
            raise DataFileError(f"{path}: {len(names)} column names given, but rows have {len(rows[0])} fields")
    if len(set(names)) != len(names):
        raise DataFileError(f"{path}: duplicate column names in {names}")
    if not body:
        raise DataFileError(f"{path}: header but no data rows")
    return _to_float(body, names, path, first)


def _read_parquet(path: str) -> dict[str, np.ndarray]:
    try:
        import pyarrow.parquet as pq
    except ImportError:  # pragma: no cover - depends on the install
        raise DataFileError("reading Parquet needs pyarrow: pip install 'cpa-stream[parquet]'") from None
    try:
        table = pq.read_table(path)
    except Exception as exc:  # pyarrow raises several unrelated types
        raise DataFileError(f"{path}: not a readable Parquet file ({exc})") from None
    out = {}
    for name in table.column_names:
        try:
            out[name] = table.column(name).to_numpy(zero_copy_only=False).astype(float)
        except (TypeError, ValueError):
            raise DataFileError(f"{path}: column {name!r} is not numeric") from None
    return out


def read_table(path: str | Path, *, fmt: Format | None = None, columns: list[str] | None = None) -> Table:
    """Read a tabular data file into named float columns.

    Parameters
    ----------
    path : str or Path
    fmt : {"csv", "whitespace", "parquet"}, optional
        Detected from the suffix when omitted (``.csv``, ``.parquet``; anything else
        is whitespace-separated text).
    columns : list of str, optional
        Names for a header-less whitespace/CSV file.

    Examples
    --------
    >>> import tempfile, os
    >>> p = os.path.join(tempfile.mkdtemp(), "x.csv")
    >>> _ = open(p, "w").write("t,y\\n0,1.5\\n1,2.5\\n")
    >>> read_table(p).column("y").tolist()
    [1.5, 2.5]
    """
    path = str(path)
    if not Path(path).is_file():
        raise FileNotFoundError(f"no such data file: {path}")
    fmt = fmt or detect_format(path)
    if fmt not in ("csv", "whitespace", "parquet"):
        raise DataFileError(f"unknown format {fmt!r}; valid: csv, whitespace, parquet")
    cols = _read_parquet(path) if fmt == "parquet" else _read_text(path, fmt, columns)
    t = cols.pop("t", None)
    dups, first = 0, None
    if t is not None:
        t, cols, dups, first = _drop_repeated_times(t, cols, path)
    return Table(columns=cols, t=t, path=path, format=fmt, duplicates=dups, first_duplicate_t=first)


def _drop_repeated_times(t: np.ndarray, cols: dict[str, np.ndarray], path: str):
    """Keep the first row of each repeated time stamp; refuse time that goes back or is not finite."""
    if not np.isfinite(t).all():
        row = int(np.flatnonzero(~np.isfinite(t))[0])
        raise DataFileError(f"{path}: the time column 't' has a missing or non-finite value in data row {row + 1}")
    step = np.diff(t)
    if (step < 0).any():
        i = int(np.flatnonzero(step < 0)[0])
        raise DataFileError(f"{path}: the time column 't' goes back at data row {i + 2} ({t[i]:g} -> {t[i + 1]:g}); "
                            "expected increasing time stamps")
    repeat = np.r_[False, step == 0]
    if not repeat.any():
        return t, cols, 0, None
    first = float(t[int(np.flatnonzero(repeat)[0])])
    return t[~repeat], {k: v[~repeat] for k, v in cols.items()}, int(repeat.sum()), first
