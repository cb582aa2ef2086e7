"""The time column of a tabular export: which column it is, and its cells as seconds.

docs/formats.md#tabular-inputs states the rules:

* **Which column** (:func:`find_time_column`): the first header in
  :data:`SECONDS_NAMES` (``t``, ``time_s`` …, case-insensitive), then the first, compared
  case-insensitively without spaces, ``_``, ``-``, ``/``, ``.`` and brackets, in
  :data:`TIME_NAMES`; otherwise the
  first column when its first cell is a date-time text. ``Date`` beside ``Time``
  (a time of day) are read as one stamp.
* **Its cells** (:func:`to_seconds`): date-time text is ISO 8601 (``datetime.fromisoformat``:
  ``2024-03-01T00:00:10Z``, ``2024-03-01 00:00:10.5``, ``…+01:00``), else one of
  :data:`TEXT_FORMATS` (``datetime.strptime``; month/day before day/month when
  both fit every cell). A trailing ``UTC``/``GMT`` is offset 0; stamps without an offset are read as UTC, or
  as the wall clock of ``time_zone`` (an IANA name such as ``Europe/Berlin``) when one is given
  (:func:`localise`: the repeated hour after a daylight-saving change is told apart by the order of
  the rows; a wall-clock time the change skipped is an error naming the row); the result is
  seconds since 1970-01-01 UTC. Numbers in a column of :data:`SECONDS_NAMES` are
  seconds as written; in other time columns their size says the unit: ≥ 1e17
  epoch nanoseconds, ≥ 1e14 microseconds, ≥ 1e11 milliseconds, ≥ 1e8 epoch
  seconds, 2e4 … 1e5 with a median step below 1 spreadsheet day numbers (days
  since 1899-12-30, rounded to the millisecond), anything else seconds as written.
"""
from __future__ import annotations

import re
from datetime import datetime, timezone
from zoneinfo import ZoneInfo, ZoneInfoNotFoundError

import numpy as np

from cpa_stream.errors import DataFileError
from replay.tabular_cells import to_numbers

__all__ = ["SECONDS_NAMES", "TIME_NAMES", "TEXT_FORMATS", "find_time_column", "looks_like_time", "to_seconds",
           "numbers_to_seconds", "normalise_name", "time_zone", "localise"]

#: time columns whose numbers are seconds as written (``t`` as written, the others in any case)
SECONDS_NAMES = ("t", "time_s", "t_s", "time_sec", "time [s]", "time (s)", "t [s]", "t (s)")
#: other time columns, in order of preference (normalised names: lower-case without spaces and ``_-/.()[]``)
TIME_NAMES = ("timestamp", "timestamputc", "timestamplocal", "datetime", "datetimeutc", "dateandtime", "time",
              "timeutc", "localtime", "ts", "date", "zeitstempel", "zeit", "datumzeit", "datum", "horodatage")
_DATES = ("%Y-%m-%d", "%Y/%m/%d", "%m/%d/%Y", "%d/%m/%Y", "%d.%m.%Y", "%d-%b-%Y", "%d-%b-%y", "%d %b %Y",
          "%m/%d/%y", "%d/%m/%y", "%d.%m.%y")
_TIMES = ("%H:%M:%S", "%H:%M", "%I:%M:%S %p", "%I:%M %p")
_SWAP = {"%m/%d/%Y": "%d/%m/%Y", "%d/%m/%Y": "%m/%d/%Y", "%m/%d/%y": "%d/%m/%y", "%d/%m/%y": "%m/%d/%y"}
#: ``strptime`` formats tried after ISO 8601, fractional seconds (``.`` or ``,``) taken off first
TEXT_FORMATS = tuple(f"{d} {t}" for d in _DATES for t in _TIMES)
_TIME_OF_DAY = re.compile(r"\d{1,2}:\d\d(:\d\d([.,]\d+)?)?( ?[AaPp][Mm])?")
_UTC_SUFFIX = re.compile(r"\s*(?:UTC|GMT)$", re.IGNORECASE)
_FRACTION = re.compile(r"(\d:\d\d)[.,](\d+)")
_EPOCH = datetime(1970, 1, 1, tzinfo=timezone.utc)
_US = datetime(1970, 1, 1, 0, 0, 0, 1, tzinfo=timezone.utc) - _EPOCH
_SPREADSHEET_EPOCH_DAYS = 25569.0          # 1970-01-01 as a day number of the 1899-12-30 system


def _is_seconds_name(name: str) -> bool:
    """``t`` exactly (``T`` may be a temperature), the others in any case."""
    name = " ".join(name.split())
    return name == "t" or (name != "T" and name.lower() in SECONDS_NAMES)


def normalise_name(name: str) -> str:
    return re.sub(r"[\s_\-/.()\[\]]", "", name.lower())


def _looks_like_datetime(cell: str) -> bool:
    return bool(re.search(r"\d", cell)) and (bool(re.search(r"\d:\d\d", cell)) or bool(re.fullmatch(
        r"\d{4}-\d\d-\d\d", cell.strip())))


def find_time_column(names: list[str], first_cells: list[str]) -> tuple[str | None, str | None]:
    """``(time column, time-of-day column joined to it)``, or ``(None, None)`` when the table has no time."""
    for n in names:
        if _is_seconds_name(n):
            return n, None
    norm = {normalise_name(n): n for n in reversed(names)}     # the first of equal names wins
    for date, tod in (("date", "time"), ("datum", "zeit")):
        if date in norm and tod in norm and _TIME_OF_DAY.fullmatch(first_cells[names.index(norm[tod])].strip()):
            return norm[date], norm[tod]
    for key in TIME_NAMES:
        if key in norm:
            return norm[key], None
    if names and first_cells and _looks_like_datetime(first_cells[0]):
        try:
            float(first_cells[0])
        except ValueError:
            return names[0], None
    return None, None


def time_zone(name: str) -> ZoneInfo:
    """The IANA zone ``name`` (``Europe/Berlin``, ``America/Chicago``, ``UTC``); a one-line error for an unknown one."""
    try:
        return ZoneInfo(name.strip())
    except (ZoneInfoNotFoundError, ValueError):
        raise DataFileError(f"time zone {name!r} is not an IANA zone name (e.g. Europe/Berlin, America/Chicago, "
                            "UTC)") from None


def _microseconds(dt: datetime) -> int:
    if dt.tzinfo is None:
        dt = dt.replace(tzinfo=timezone.utc)
    return (dt - _EPOCH) // _US


def localise(stamps: list[datetime], zone: ZoneInfo, *, path: str, name: str, first_row: int) -> np.ndarray:
    """Epoch microseconds of ``stamps``; those without an offset are wall-clock times of ``zone``.

    A wall-clock time that occurs twice (the hour after a daylight-saving change
    back) is the first occurrence until the rows go back in time, the second from
    then on, so a file written in order by a local clock reads as increasing time.
    A wall-clock time the change forward skipped cannot have been written by a
    clock of that zone: an error naming the row.

    >>> z = time_zone("Europe/Berlin")
    >>> wall = [datetime(2024, 10, 27, 2, 30), datetime(2024, 10, 27, 2, 50), datetime(2024, 10, 27, 2, 10)]
    >>> (np.diff(localise(wall, z, path="x.csv", name="Time", first_row=2)) // 60_000_000).tolist()
    [20, 20]
    """
    out = np.empty(len(stamps), dtype=np.int64)
    prev = None
    for i, dt in enumerate(stamps):
        if dt.tzinfo is not None:
            out[i] = prev = _microseconds(dt)
            continue
        first, second = dt.replace(tzinfo=zone), dt.replace(tzinfo=zone, fold=1)
        if first.astimezone(timezone.utc).astimezone(zone).replace(tzinfo=None) != dt:
            raise DataFileError(f"{path}: row {i + first_row}, time column {name!r}: {dt.isoformat(sep=' ')} does not "
                                f"exist in {zone.key} (the clock skipped it at a daylight-saving change)")
        us = _microseconds(first)
        if prev is not None and us < prev and first.utcoffset() != second.utcoffset():
            us = _microseconds(second)                   # the repeated hour, second time round
        out[i] = prev = us
    return out


def _to_us(stamps: list[datetime], zone: ZoneInfo | None, where: tuple[str, str, int]) -> np.ndarray:
    if zone is None:
        return np.array([_microseconds(d) for d in stamps], dtype=np.int64)
    path, name, first_row = where
    return localise(stamps, zone, path=path, name=name, first_row=first_row)


def _iso(cells: list[str], zone: ZoneInfo | None = None, where=("", "", 0)) -> np.ndarray | None:
    try:
        stamps = [datetime.fromisoformat(c) for c in cells]
    except ValueError:
        return None
    return _to_us(stamps, zone, where)


def _strptime(cells: list[str], zone: ZoneInfo | None = None, where=("", "", 0)) -> tuple[np.ndarray | None, str]:
    split = [_FRACTION.subn(r"\1", c) for c in cells]
    frac = np.array([float("0." + _FRACTION.search(c).group(2)) if n else 0.0
                     for c, (_, n) in zip(cells, split)])
    bare = [s for s, _ in split]
    fits, skipped = [], None
    for fmt in TEXT_FORMATS:
        try:
            datetime.strptime(bare[0], fmt)
        except ValueError:
            continue
        try:
            stamps = [datetime.strptime(c, fmt) for c in bare]
        except ValueError:
            continue
        try:
            us = _to_us(stamps, zone, where)
        except DataFileError as exc:                     # a skipped wall-clock time under this reading
            skipped = skipped or exc
            continue
        us = us + np.rint(frac * 1e6).astype(np.int64)
        fits.append((fmt, us))
        if (np.diff(us) >= 0).all():
            break
    if not fits:
        if skipped is not None:
            raise skipped
        return None, ""
    fmt, us = next(((f, u) for f, u in fits if (np.diff(u) >= 0).all()), fits[0])
    swapped = _SWAP.get(fmt.split(" ")[0])
    if swapped and _all_parse(bare, fmt.replace(fmt.split(" ")[0], swapped)):
        fmt += f"; day and month both fit, read as {fmt.split(' ')[0]}"
    return us, fmt


def _all_parse(cells: list[str], fmt: str) -> bool:
    try:
        for c in cells:
            datetime.strptime(c, fmt)
    except ValueError:
        return False
    return True


def numbers_to_seconds(v: np.ndarray, name: str) -> tuple[np.ndarray, str]:
    if _is_seconds_name(name):
        return v, "seconds"
    size = float(np.nanmedian(np.abs(v))) if v.size else 0.0
    step = float(np.median(np.diff(v))) if v.size > 1 else 0.0
    for limit, scale, what in ((1e17, 1e-9, "epoch nanoseconds"), (1e14, 1e-6, "epoch microseconds"),
                               (1e11, 1e-3, "epoch milliseconds"), (1e8, 1.0, "epoch seconds")):
        if size >= limit:
            return v * scale, what
    if 2e4 <= size < 1e5 and 0 < step < 1:
        return np.round((v - _SPREADSHEET_EPOCH_DAYS) * 86400.0, 3), "spreadsheet day numbers"
    return v, "seconds"


def to_seconds(cells: list[str], name: str, *, path: str, first_row: int, decimal: str = ".",
               zone: ZoneInfo | None = None) -> tuple[np.ndarray, str]:
    """The time column's cells as seconds, and how they were read (e.g. ``"ISO 8601 text"``).

    ``zone``: the wall clock of stamps without an offset (:func:`localise`); UTC when None.
    """
    cells = [c.strip() for c in cells]
    blank = [i for i, c in enumerate(cells) if not c]
    if blank:
        raise DataFileError(f"{path}: the time column {name!r} has a missing value in data row "
                            f"{blank[0] + first_row - 1}")
    values, is_num = to_numbers(cells, decimal)
    if is_num.all():
        return numbers_to_seconds(values, name)
    if all(_UTC_SUFFIX.search(c) for c in cells):        # "2024-03-01 00:00:10 UTC"
        cells = [_UTC_SUFFIX.sub("+00:00", c) for c in cells]
    if all(_TIME_OF_DAY.fullmatch(c) for c in cells):
        return _times_of_day(cells, name, path, first_row)
    where = (path, name, first_row)
    us = _iso(cells, zone, where)
    what = "ISO 8601 text"
    if us is None:
        us, fmt = _strptime(cells, zone, where)
        what = f"date-time text ({fmt})"
        if us is None:
            bad = next((i for i, c in enumerate(cells) if not _parses(c)), None)
            if bad is None:
                raise DataFileError(f"{path}: the time column {name!r} mixes date-time formats (row {first_row}: "
                                    f"{cells[0]!r}); expected one format in every row")
            raise DataFileError(
                f"{path}: row {bad + first_row}, time column {name!r}: {cells[bad]!r} is not a time stamp (expected "
                "ISO 8601 such as 2024-03-01T00:00:10Z, epoch seconds or milliseconds, or a spreadsheet day number)")
    if zone is not None:
        what += f", wall clock of {zone.key} where no offset is written"
    return us / 1e6, what


def _times_of_day(cells: list[str], name: str, path: str, first_row: int) -> tuple[np.ndarray, str]:
    """Seconds after midnight; a step back of more than 12 h is the next day."""
    secs = np.empty(len(cells))
    for i, c in enumerate(cells):
        bare = _FRACTION.sub(r"\1", c)
        for fmt in ("%H:%M:%S", "%H:%M", "%I:%M:%S %p", "%I:%M %p", "%I:%M:%S%p", "%I:%M%p"):
            try:
                d = datetime.strptime(bare, fmt)
                break
            except ValueError:
                continue
        else:
            raise DataFileError(f"{path}: row {i + first_row}, time column {name!r}: {c!r} is not a time of day")
        frac = _FRACTION.search(c)
        secs[i] = d.hour * 3600 + d.minute * 60 + d.second + (float("0." + frac.group(2)) if frac else 0.0)
    days = np.r_[0, np.cumsum(np.diff(secs) < -43200)]
    return secs + 86400.0 * days, "time of day (seconds after the first row's midnight)"


def looks_like_time(cell: str) -> bool:
    """The cell is a number or a date-time text (used to tell data rows from unit rows under a header)."""
    cell = cell.strip()
    try:
        float(cell)
        return True
    except ValueError:
        return bool(cell) and (bool(_TIME_OF_DAY.fullmatch(cell)) or _parses(_UTC_SUFFIX.sub("+00:00", cell)))


def _parses(cell: str) -> bool:
    try:
        datetime.fromisoformat(cell)
        return True
    except ValueError:
        pass
    bare = _FRACTION.sub(r"\1", cell)
    for fmt in TEXT_FORMATS:
        try:
            datetime.strptime(bare, fmt)
            return True
        except ValueError:
            pass
    return False
