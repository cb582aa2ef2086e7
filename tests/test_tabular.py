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


# ---------------------------------------------------------------- historian exports (issue 16, formats.md#tabular-inputs)

@pytest.mark.parametrize(("header", "cells", "kind", "t"), [
    ("t", ["0", "10"], "seconds", [0, 10]),
    ("time_s", ["1709251200", "1709251210"], "seconds", [1709251200, 1709251210]),
    ("Timestamp", ["2024-03-01T00:00:00Z", "2024-03-01T00:00:10.5Z"], "ISO 8601 text", [1709251200, 1709251210.5]),
    ("DateTime", ["2024-03-01 01:00:00+01:00", "2024-03-01 01:00:10+01:00"], "ISO 8601 text",
     [1709251200, 1709251210]),
    ("TIME", ["1709251200000", "1709251210000"], "epoch milliseconds", [1709251200, 1709251210]),
    ("Date", ["1709251200", "1709251210"], "epoch seconds", [1709251200, 1709251210]),
    ("Date", ["45352", "45352.00011574074"], "spreadsheet day numbers", [1709251200, 1709251210]),
    ("Time", ["0", "10"], "seconds", [0, 10]),
    ("TS", ["01-MAR-24 00:00:00.0", "01-MAR-24 00:00:10.0"], "date-time text (%d-%b-%y %H:%M:%S)",
     [1709251200, 1709251210]),
    ("Time", ["3/13/2024 1:00:00 PM", "3/13/2024 1:00:10 PM"], "date-time text (%m/%d/%Y %I:%M:%S %p)",
     [1710334800, 1710334810]),
    ("Zeitstempel", ["13.03.2024 13:00:00", "13.03.2024 13:00:10"], "date-time text (%d.%m.%Y %H:%M:%S)",
     [1710334800, 1710334810]),
    ("Time", ["13/03/2024 13:00:00", "13/03/2024 13:00:10"], "date-time text (%d/%m/%Y %H:%M:%S)",
     [1710334800, 1710334810]),
], ids=["t", "time_s", "iso-z", "iso-offset", "epoch-ms", "epoch-s", "day-numbers", "relative", "ip21", "us-ampm",
        "german", "day-first"])
def test_time_columns_by_name_and_format(tmp_path, header, cells, kind, t):
    p = tmp_path / "x.csv"
    p.write_text(f"{header},y\n" + "".join(f"{c},{i}\n" for i, c in enumerate(cells)))
    tab = read_table(p)
    assert (tab.time_column, tab.time_kind) == (header, kind) and list(tab.columns) == ["y"]
    np.testing.assert_allclose(tab.t, t, rtol=0, atol=1e-6)


def test_day_and_month_that_both_fit_are_read_month_first_and_said(tmp_path):
    p = tmp_path / "x.csv"
    p.write_text("Time,y\n01/03/2024 00:00:00,1\n01/03/2024 00:00:10,2\n")
    tab = read_table(p)
    assert tab.t[0] == 1704240000.0                                      # 3 January
    assert "fits both day/month orders; read as %m/%d/%Y" in tab.notes()[0]


def test_semicolons_decimal_commas_thousands_and_windows_1252(tmp_path):
    p = tmp_path / "eu.csv"
    p.write_bytes("Zeit;Temperatur °C;Fluss\n00:00:00;1.234,5;-0,25\n00:00:10;12,0;\"3,5\"\n".encode("cp1252"))
    tab = read_table(p)
    assert tab.dialect == "';'-separated, decimal comma, Windows-1252" and tab.t.tolist() == [0.0, 10.0]
    assert tab.column("Temperatur °C").tolist() == [1234.5, 12.0] and tab.column("Fluss").tolist() == [-0.25, 3.5]
    p.write_text('Timestamp,y\n2024-03-01T00:00:00Z,"1,234.5"\n2024-03-01T00:00:10Z,2\n')
    assert read_table(p).column("y").tolist() == [1234.5, 2.0]


def test_tab_separated_text_keeps_spaces_inside_cells(tmp_path):
    p = tmp_path / "x.txt"
    p.write_text("Date\tTime\tPV\n03/01/2024\t00:00:00\t1\n03/01/2024\t00:00:10\tBad Input\n")
    tab = read_table(p)
    assert tab.time_column == "Date + Time" and tab.t.tolist() == [1709251200.0, 1709251210.0]
    assert tab.losses() == ["PV: 1 bad-value cell(s) read as missing ('Bad Input' 1)"]


def test_mode_words_become_mode_codes(tmp_path):
    words = ["AUTO", "Automatic", "a", "MAN", "manual", "M", "CAS", "cascade", "C", "RCAS", "IMAN", "LO", "OOS", "TRK"]
    p = tmp_path / "m.csv"
    p.write_text("t,mode\n" + "".join(f"{i},{w}\n" for i, w in enumerate(words)))
    tab = read_table(p)
    np.testing.assert_array_equal(tab.column("mode"), [1, 1, 1, 0, 0, 0, 2, 2, 2, 2, 0, 0, 0, np.nan])
    assert tab.mode_columns == ("mode",)
    assert tab.losses() == ["mode: 1 cell(s) of an unknown mode read as missing ('TRK' 1)"]


def test_bad_values_and_other_text_are_counted_and_an_unused_text_column_is_no_error(tmp_path):
    p = tmp_path / "pi.csv"
    p.write_text("Timestamp,PV,Descriptor\n" + "".join(
        f"2024-03-01T00:00:{i:02d}Z,{c},flow\n" for i, c in enumerate(
            ["1", "Bad Input", "[-11059] No Good Data For Calculation", "#N/A", "Bad Input", "2", "odd", "3"])))
    tab = read_table(p)
    assert tab.losses() == ["PV: 4 bad-value cell(s) read as missing ('Bad Input' 2, '[-11059] No Good Data For "
                            "Calculation' 1, '#N/A' 1)", "PV: 1 text cell(s) that are no number read as missing "
                                                          "('odd' 1)"]
    with pytest.raises(DataFileError, match=r"row 2, column 'Descriptor': 'flow' is not a number \(8 of 8 cells"):
        tab.column("Descriptor")


def test_long_format_is_pivoted_and_missing_rows_counted(tmp_path):
    p = tmp_path / "long.csv"
    p.write_text("Tag,Timestamp,Value,Status\nA,2024-03-01T00:00:00Z,1,Good\nA,2024-03-01T00:00:10Z,2,Good\n"
                 "B,2024-03-01T00:00:10Z,Comm Fail,Bad\nB,2024-03-01T00:00:00Z,3,Good\nB,2024-03-01T00:00:20Z,4,Good\n"
                 "B,2024-03-01T00:00:20Z,5,Good\n")
    tab = read_table(p)
    assert tab.long_format and tab.t.tolist() == [1709251200.0, 1709251210.0, 1709251220.0]
    np.testing.assert_array_equal(tab.column("A"), [1, 2, np.nan])
    np.testing.assert_array_equal(tab.column("B"), [3, np.nan, 4])
    assert tab.duplicates == 1
    assert tab.losses(["A", "B"])[1:] == ["A: no row at 1 of the file's 3 time stamps (missing; a long export of "
                                          "sampled or interpolated values shares one grid)",
                                          "B: 1 bad-value cell(s) read as missing ('Comm Fail' 1)"]


def test_parquet_timestamps_are_epoch_seconds(tmp_path):
    pa = pytest.importorskip("pyarrow")
    import pyarrow.parquet as pq

    p = tmp_path / "x.parquet"
    stamps = np.array(["2024-03-01T00:00:00", "2024-03-01T00:00:10"], dtype="datetime64[ms]")
    pq.write_table(pa.table({"Timestamp": stamps, "y": [1.0, 2.0], "mode": ["AUTO", "MAN"]}), p)
    tab = read_table(p)
    assert tab.t.tolist() == [1709251200.0, 1709251210.0] and tab.column("mode").tolist() == [1.0, 0.0]


def test_a_capital_T_is_not_time_and_t_wins_over_a_timestamp(tmp_path):
    p = tmp_path / "x.csv"
    p.write_text("Timestamp,T,t\n2024-03-01T00:00:00Z,80.5,0\n2024-03-01T00:00:10Z,80.1,1\n")
    tab = read_table(p)
    assert tab.time_column == "t" and tab.t.tolist() == [0, 1] and tab.column("T").tolist() == [80.5, 80.1]
    assert "Timestamp" in tab.text_columns                              # not a number column, and unused


@pytest.mark.parametrize("sep", [";", ","])
def test_an_excel_sep_line_names_the_delimiter(tmp_path, sep):
    p = tmp_path / "x.csv"
    p.write_text(f"sep={sep}\nTimestamp{sep}y\n2024-03-01 00:00:00{sep}1\n2024-03-01 00:00:10{sep}2\n")
    tab = read_table(p)
    assert tab.column("y").tolist() == [1.0, 2.0] and tab.dialect == f"'{sep}'-separated"


def test_an_empty_header_over_the_time_stamps_and_a_trailing_delimiter(tmp_path):
    p = tmp_path / "x.csv"
    p.write_text(",FIC101.PV,\n01-Mar-2024 00:00:00.000,1,\n01-Mar-2024 00:00:10.000,2,\n")
    tab = read_table(p)
    assert tab.time_column == "col1" and tab.t.tolist() == [1709251200.0, 1709251210.0]
    assert list(tab.columns) == ["FIC101.PV"]


def test_lines_before_the_header_are_skipped_and_said(tmp_path):
    p = tmp_path / "x.csv"
    p.write_text("Process History View export\nStart: 3/1/2024 00:00:00\n\nTimestamp,FIC101.PV,FIC101.OP\n"
                 "3/1/2024 00:00:00,1,2\n3/1/2024 00:00:10,3,4\n3/1/2024 00:00:20,5,6\n")
    tab = read_table(p)
    assert tab.preamble_rows == 2 and tab.column("FIC101.OP").tolist() == [2.0, 4.0, 6.0]
    assert "2 line(s) before the header (title, query, time range) skipped" in tab.notes()[0]


def test_header_less_semicolon_rows_with_decimal_commas(tmp_path):
    p = tmp_path / "x.txt"
    p.write_text("1,5;2,5;3,5\n4,5;5,5;6,5\n")
    tab = read_table(p)
    assert tab.dialect == "';'-separated, decimal comma" and tab.column("col3").tolist() == [3.5, 6.5]


def test_a_utc_suffix_and_summary_rows_after_the_data(tmp_path):
    p = tmp_path / "x.csv"
    p.write_text("Timestamp,y\n2024-03-01 00:00:00 UTC,1\n2024-03-01 00:00:10 UTC,3\nAverage,2\nMaximum,3\n")
    tab = read_table(p)
    assert tab.t.tolist() == [1709251200.0, 1709251210.0] and tab.column("y").tolist() == [1.0, 3.0]
    assert "2 row(s) after the data whose time cell is a word (totals, averages) skipped" in tab.notes()[0]
