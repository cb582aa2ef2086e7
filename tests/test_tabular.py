"""Tabular readers for `assess`: CSV, whitespace (with/without header), Parquet."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from replay.tabular import read_table
from cpa_stream.errors import DataFileError

DATA = Path(__file__).parent / "data"


def test_csv_with_time_column(tmp_path):
    p = tmp_path / "loop.csv"
    p.write_text("t,y,u\n0,1.0,2\n1,1.5,\n2,nan,3\n")
    tab = read_table(p)
    np.testing.assert_array_equal(tab.t, [0, 1, 2])
    np.testing.assert_array_equal(tab.column("y")[:2], [1.0, 1.5])
    assert np.isnan(tab.column("y")[2]) and np.isnan(tab.column("u")[1])


def test_whitespace_without_header_gets_numbered_columns():
    tab = read_table(DATA / "tennessee-eastman" / "d00_te.dat")
    assert tab.n_rows == 960 and len(tab.columns) == 52
    assert tab.column("col9").mean() == pytest.approx(120.40, abs=0.01)


def test_whitespace_with_given_names(tmp_path):
    p = tmp_path / "w.txt"
    p.write_text("1 2\n3 4\n")
    assert read_table(p, columns=["y", "u"]).column("u").tolist() == [2.0, 4.0]


def test_parquet_round_trip(tmp_path):
    pa = pytest.importorskip("pyarrow")
    import pyarrow.parquet as pq

    p = tmp_path / "x.parquet"
    pq.write_table(pa.table({"t": [0.0, 1.0], "y": [3.0, 4.0]}), p)
    tab = read_table(p)
    assert tab.format == "parquet" and tab.column("y").tolist() == [3.0, 4.0]


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("y\n1\nabc\n", r"row 3, column 'y': 'abc' is not a number"),
        ("y,u\n1,2\n3\n", "row 3 has 1 fields, expected 2"),
        ("", "no data rows"),
        ("t,y\n1,1\n0,2\n", r"goes back at data row 2 \(1 -> 0\)"),
        ("y,y\n1,2\n", "duplicate column names"),
    ],
    ids=["not-a-number", "ragged", "empty", "time-backwards", "duplicate-names"],
)
def test_bad_files_name_what_is_wrong(tmp_path, text, match):
    p = tmp_path / "bad.csv"
    p.write_text(text)
    with pytest.raises(DataFileError, match=match):   # a text column is refused where it is used
        read_table(p).column("y")


def test_missing_column_lists_available(tmp_path):
    p = tmp_path / "a.csv"
    p.write_text("y,u\n1,2\n")
    with pytest.raises(DataFileError, match="no column 'x'; available: y, u"):
        read_table(p).column("x")


def test_missing_file():
    with pytest.raises(FileNotFoundError, match="no such data file"):
        read_table("/nonexistent/file.csv")


def test_a_byte_order_mark_does_not_rename_the_time_column(tmp_path):
    p = tmp_path / "bom.csv"
    p.write_text("t,y\n0,1.5\n2,2.5\n", encoding="utf-8-sig")
    table = read_table(p)
    assert table.t.tolist() == [0.0, 2.0] and list(table.columns) == ["y"]


def test_repeated_time_stamps_keep_the_first_row_and_are_counted(tmp_path):
    p = tmp_path / "dup.csv"
    p.write_text("t,y\n0,1\n1,2\n1,99\n2,3\n2,98\n2,97\n3,4\n")
    table = read_table(p)
    assert table.t.tolist() == [0, 1, 2, 3] and table.column("y").tolist() == [1, 2, 3, 4]
    assert table.duplicates == 3 and table.first_duplicate_t == 1.0
    assert "3 duplicated time stamp(s) in 't' (first at t = 1 s); the first row of each was kept" in \
        table.duplicates_message()
