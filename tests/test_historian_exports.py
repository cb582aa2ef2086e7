"""Issue 16: every file of a historian export gives a result or a one-line reason (docs/formats.md#tabular-inputs).

One simulated plant of four loops at 10 s (a sticky valve with a set-point step, a dead PV tag, a loop with a
manual span, an OP wound up at its limit) is written the way each historian or spreadsheet writes it: time
stamps as text in its own format, epoch numbers or day numbers, its bad-value words, its mode words, its
delimiter and decimal mark, wide or long. ``cpa-stream assess FILE --config loops.toml`` (the CLI main
in-process, as tests/test_cli_assess.py runs it) must give, for every file, the same loop records as the clean
numeric file of the same data, the exit status of that file, and the bad cells counted in the one stderr line.
Files that cannot be read give exit 2 and one sentence naming the row, column or cell.
"""
from __future__ import annotations

import json
from datetime import datetime, timedelta, timezone

import numpy as np
import pytest

from cpa_stream.cli.main import main
from cpa_stream.sim.loop import run_signals
from cpa_stream.sim.stiction import ChoudhuryValve, pi_fopdt_loop

N, TS = 720, 10.0
T0 = datetime(2024, 3, 1, tzinfo=timezone.utc)
EPOCH0 = T0.timestamp()
CET = timezone(timedelta(hours=1))
LOOPS = ("FIC101", "LIC204", "TIC300", "PIC400")
SIGNALS = {"PV": "y", "OP": "u", "SP": "r", "MODE": "mode"}
# bad cells in the second window only (rows 360-719), so the first window of every loop keeps its result
BAD = {("FIC101", "PV"): {400: "bad", 401: "timeout", 500: "nodata"}, ("TIC300", "OP"): {600: "bad", 650: "calc"}}
# mode codes (0 manual, 1 automatic, 2 cascade): automatic but for these spans
MANUAL_SPAN = slice(100, 160)
CASCADE_SPAN = slice(500, 560)
LOOP_FILE = """
[defaults]
window = 360
reps = 40
max_order = 5
stationarity = "off"
"""


def _plant() -> dict[tuple[str, str], np.ndarray]:
    """The four loops' signals, rounded to 4 decimals so that every text form of a value reads back exactly."""
    rng = np.random.default_rng(16)
    loop = pi_fopdt_loop(ts_s=TS, tau_s=60.0, dead_time_s=20.0, ti_s=60.0)
    v = (np.cumsum(rng.standard_normal(N)) * 0.02 + rng.standard_normal(N) * 0.05)[None, None]
    r = np.where(np.arange(N) < 200, 1.0, 1.5)[None, None]                      # a set-point step
    sticky = run_signals(loop, v, r, np.zeros_like(v), valve=ChoudhuryValve(2.0, 0.5))
    good = run_signals(loop, rng.standard_normal((1, 1, N)) * 0.1, np.full((1, 1, N), 20.0), np.zeros((1, 1, N)))
    out = {("FIC101", "PV"): sticky["y"][0, 0], ("FIC101", "OP"): sticky["u"][0, 0], ("FIC101", "SP"): r[0, 0],
           ("LIC204", "PV"): np.full(N, 3.5e-4), ("LIC204", "OP"): 40 + rng.standard_normal(N),
           ("LIC204", "SP"): np.full(N, 2.5),
           ("TIC300", "PV"): 1200 + good["y"][0, 0], ("TIC300", "OP"): good["u"][0, 0],
           ("TIC300", "SP"): np.full(N, 1220.0),
           ("PIC400", "PV"): 0.05 * rng.standard_normal(N), ("PIC400", "OP"): np.full(N, 100.0),
           ("PIC400", "SP"): np.full(N, 2.5)}
    out = {k: np.round(x, 4) for k, x in out.items()}
    for name in LOOPS:
        mode = np.ones(N)
        if name == "TIC300":
            mode[MANUAL_SPAN] = 0
        if name == "FIC101":
            mode[CASCADE_SPAN] = 2
        out[(name, "MODE")] = mode
    for key, rows in BAD.items():
        out[key][list(rows)] = np.nan
    return out


PLANT = _plant()
COLUMNS = [f"{loop}.{sig}" for loop in LOOPS for sig in SIGNALS]


def _config(tmp_path):
    p = tmp_path / "loops.toml"
    p.write_text(LOOP_FILE + "".join(
        f'[[loop]]\nname = "{loop}"\nts_s = {TS}\ndelay_samples = 3\n'
        + "".join(f'{role} = "{loop}.{sig}"\n' for sig, role in SIGNALS.items()) for loop in LOOPS))
    return p


# ---------------------------------------------------------------- how each historian writes a file

def _stamps(fmt) -> list[str]:
    return [fmt(T0 + timedelta(seconds=TS * i)) for i in range(N)]


def _cell(key, i, words, number=repr):
    x = PLANT[key][i]
    if key[1] == "MODE":
        return words[int(x)]
    if i in BAD.get(key, {}):
        return words[BAD[key][i]]
    return number(float(x))


def _wide(stamps, words, *, delim=",", time_header="Timestamp", number=repr, quote=False, head=None):
    q = (lambda c: f'"{c}"') if quote else (lambda c: c)
    lines = [delim.join(q(c) for c in [*(head or [time_header]), *COLUMNS])]
    for i, stamp in enumerate(stamps):
        cells = [*(stamp if isinstance(stamp, tuple) else (stamp,)), *(
            _cell((c.split(".")[0], c.split(".")[1]), i, words, number) for c in COLUMNS)]
        lines.append(delim.join(q(c) for c in cells))
    return "\n".join(lines) + "\n"


NUMERIC = {0: "0", 1: "1", 2: "2", "bad": "nan", "timeout": "nan", "nodata": "", "calc": "nan"}
PI = {0: "MAN", 1: "AUTO", 2: "CAS", "bad": "Bad Input", "timeout": "I/O Timeout",
      "nodata": "[-11059] No Good Data For Calculation", "calc": "Calc Failed"}
DELTAV = {0: "IMAN", 1: "AUTO", 2: "RCAS", "bad": "Bad", "timeout": "Comm Fail", "nodata": "No Data",
          "calc": "Pt Created"}
PHD = {0: "manual", 1: "Auto", 2: "cascade", "bad": "Shutdown", "timeout": "Scan Off", "nodata": "-", "calc": ""}
EXCEL = {0: "M", 1: "A", 2: "C", "bad": "#N/A", "timeout": "NaN", "nodata": "null", "calc": "#VALUE!"}


def _eu(x: float) -> str:
    return f"{x:,.4f}".replace(",", " ").replace(".", ",").replace(" ", ".")


def _remark(text: str) -> str:
    """An unused column of text (with a byte that is not UTF-8 once written as Windows-1252)."""
    lines = text.rstrip("\n").split("\n")
    return "\n".join([lines[0] + ";Bemerkung"] + [ln + ";Messwert in °C" for ln in lines[1:]]) + "\n"


def _units_rows(text: str) -> str:
    """PI DataLink's descriptor and engineering-units rows under the header."""
    head, rest = text.split("\n", 1)
    n = head.count(",")
    return "\n".join([head, "Descriptor" + ",flow" * n, "Units" + ",m3/h" * n, rest])


ENCODING = {"excel-eu-semicolon": "cp1252", "excel-unicode-text": "utf-16"}


def _long(stamps, words, delim=","):
    lines = [delim.join(["NAME", "TS", "VALUE", "STATUS"])]
    for c in COLUMNS:                                                     # grouped by tag, as a query returns
        key = (c.split(".")[0], c.split(".")[1])
        lines += [delim.join([c, s, _cell(key, i, words), "Good"]) for i, s in enumerate(stamps)]
    return "\n".join(lines) + "\n"


#: style -> (file name, the historian's words, how it writes the plant)
EXPORTS = {
    "pi-datalink-us": ("pi.csv", PI,
        lambda w: _wide(_stamps(lambda d: d.strftime("%-m/%-d/%Y %-I:%M:%S %p")), w,
                        number=lambda x: f"{x:,.4f}", quote=True)),
    "pi-vision-iso-z": ("piv.csv", PI,
        lambda w: _wide(_stamps(lambda d: d.strftime("%Y-%m-%dT%H:%M:%SZ")), w)),
    "pi-units-rows": ("units.csv", PI,
        lambda w: _units_rows(_wide(_stamps(lambda d: d.strftime("%d-%b-%Y %H:%M:%S")), w))),
    "ip21-long": ("ip21.txt", PI,
        lambda w: _long(_stamps(lambda d: d.strftime("%d-%b-%y %H:%M:%S.0").upper()), w, "\t")),
    "phd-slashes": ("phd.csv", PHD,
        lambda w: _wide(_stamps(lambda d: d.strftime("%Y/%m/%d %H:%M:%S")), w, time_header="TimeStamp")),
    "deltav-offset-preamble": ("dv.csv", DELTAV,
        lambda w: "Process History View export\nStart: 2024-03-01 01:00 CET\n" + _wide(
            _stamps(lambda d: d.astimezone(CET).isoformat(timespec="milliseconds")), w, time_header="DateTime")),
    "seeq-epoch-ms": ("seeq.csv", DELTAV,
        lambda w: _wide(_stamps(lambda d: str(int(d.timestamp() * 1000))), w, time_header="Time")),
    "excel-eu-semicolon": ("eu.csv", EXCEL,
        lambda w: _remark(_wide(_stamps(lambda d: d.strftime("%d.%m.%Y %H:%M:%S")), w, delim=";",
                                time_header="Zeitstempel", number=_eu))),
    "excel-day-numbers": ("days.csv", EXCEL,
        lambda w: _wide(_stamps(lambda d: repr(d.timestamp() / 86400 + 25569)), w, time_header="Date")),
    "excel-date-time-tab": ("split.txt", PHD,
        lambda w: _wide(_stamps(lambda d: (d.strftime("%m/%d/%Y"), d.strftime("%H:%M:%S"))), w, delim="\t",
                        head=["Date", "Time"])),
    "excel-unicode-text": ("unicode.txt", PHD,
        lambda w: _wide(_stamps(lambda d: d.strftime("%Y-%m-%d %H:%M:%S")), w, delim="\t", time_header="Time")),
    "time-s-relative": ("rel.csv", PHD,
        lambda w: _wide([repr(EPOCH0 + TS * i) for i in range(N)], w, time_header="time_s")),
}


def _assess(tmp_path, capsys, path, cfg) -> tuple[int, dict | None, str]:
    out = tmp_path / (path.stem + ".json")
    rc = main(["assess", str(path), "--config", str(cfg), "--json", str(out), "--quiet"])
    err = capsys.readouterr().err
    return rc, (json.loads(out.read_text()) if out.exists() else None), err


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("clean")
    cfg = _config(tmp)
    path = tmp / "clean.csv"
    path.write_text(_wide([repr(EPOCH0 + TS * i) for i in range(N)], NUMERIC, time_header="t"))
    out = tmp / "clean.json"
    rc = main(["assess", str(path), "--config", str(cfg), "--json", str(out), "--quiet"])
    return rc, json.loads(out.read_text()), cfg


def test_the_clean_file_knows_its_loops(clean):
    rc, doc, _ = clean
    assert rc == 3                                              # dead tag, manual span, NaN windows: refused
    by = {rep["loop"]: rep["windows"] for rep in doc["loops"]}
    assert by["FIC101"][0]["start_s"] == EPOCH0                       # epoch seconds of the first stamp
    assert by["FIC101"][0]["harris"] is not None and by["FIC101"][1]["harris"] is None     # NaN cells in window 2
    assert all(w["harris"] is None for w in by["LIC204"])                                  # dead tag
    assert by["TIC300"][0]["harris"] is None and "automatic" in json.dumps(by["TIC300"][0])  # the manual span
    assert any("set-point moved" in f for f in by["FIC101"][0]["flags"])                   # the step at row 200
    assert all("not controlling: OP constant at 100" in json.dumps(w) for w in by["PIC400"])   # wound up at 100


@pytest.mark.parametrize("style", list(EXPORTS))
def test_every_export_gives_the_clean_files_assessment(tmp_path, capsys, clean, style):
    rc_clean, doc_clean, cfg = clean
    name, words, write = EXPORTS[style]
    path = tmp_path / name
    text = write(words)
    path.write_bytes(text.encode(ENCODING.get(style, "utf-8")))
    rc, doc, err = _assess(tmp_path, capsys, path, cfg)
    assert rc == rc_clean, err
    assert doc["loops"] == doc_clean["loops"], style
    lines = [ln for ln in err.splitlines() if "partial result (exit 3)" in ln]
    assert len(lines) == 1, err
    for col in ("FIC101.PV", "TIC300.OP"):
        n = sum(bool(words[w]) and words[w] != "NaN" for w in BAD[tuple(col.split("."))].values())  # text ones
        assert f"{col}: {n} bad-value cell(s) read as missing" in lines[0], (style, lines[0])


# ---------------------------------------------------------------- files that cannot be read: exit 2, one sentence

def _one_loop(stamps, pv_cells) -> str:
    return "Timestamp,FIC101.PV\n" + "".join(f"{s},{c}\n" for s, c in zip(stamps, pv_cells))


ISO = [f"2024-10-27 00:{i // 6:02d}:{i % 6 * 10:02d}" for i in range(N // 2)]
PV = [repr(float(x)) for x in PLANT[("FIC101", "PV")][: N // 2]]
REASONS = {
    "pv-is-text": (_one_loop(ISO, ["FIC101 flow"] * len(ISO)),
                   "row 2, column 'FIC101.PV': 'FIC101 flow' is not a number (360 of 360 cells"),
    "pv-mostly-text": (_one_loop(ISO, [p if i % 3 == 0 else "Over Ranged" for i, p in enumerate(PV)]),
                       "row 3, column 'FIC101.PV': 'Over Ranged' is not a number (240 of 360 cells"),
    "ragged-last-row": (_one_loop(ISO, PV) + ISO[-1] + "\n", "row 362 has 1 fields, expected 2"),
    "stamp-not-a-time": (_one_loop(ISO[:50] + ["yesterday"] + ISO[51:], PV),
                         "row 52, time column 'Timestamp': 'yesterday' is not a time stamp"),
    "local-clock-back-an-hour": (_one_loop(ISO[:200] + [s.replace("2024-10-27 00", "2024-10-26 23") for s in
                                                        ISO[200:]], PV),
                                 "goes back at data row 201 (2024-10-27T00:33:10Z -> 2024-10-26T23:33:20Z); expected "
                                 "increasing time stamps (a local clock without offset at a daylight-saving change? name its "
                                 "zone with --time-zone)"),
    "quote-not-closed": (_one_loop(ISO, PV[:9] + ['"' + PV[9]] + PV[10:]),
                         "line 11: not readable as ','-separated text (unexpected end of data: a quote mark not closed?)"),
    "workbook": (b"PK\x03\x04\x14\x00\x06\x00", "a spreadsheet workbook is not read; save the sheet as CSV"),
    "binary": (b"\x00\x01\xfa\xfb" * 64, "not a text file (NUL bytes"),
}


@pytest.mark.parametrize("case", list(REASONS))
def test_a_file_that_cannot_be_read_exits_2_with_one_sentence(tmp_path, capsys, case):
    content, reason = REASONS[case]
    path = tmp_path / ("book.xlsx" if case == "workbook" else "export.csv")
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    rc = main(["assess", str(path), "--column", "FIC101.PV", "--delay", "3", "--reps", "40", "--max-order", "5",
               "--stationarity", "off", "--quiet"])
    out = capsys.readouterr()
    assert rc == 2 and out.out == ""
    assert len(out.err.strip().splitlines()) == 1 and reason in out.err, out.err


def test_mixed_line_ends_read_as_the_same_rows(tmp_path):
    from replay.tabular import read_table
    text = _one_loop(ISO, PV)
    lines = text.split("\n")
    mixed = "\r\n".join(lines[:100]) + "\r\n" + "\r".join(lines[100:103]) + "\r" + "\n".join(lines[103:])
    (tmp_path / "lf.csv").write_text(text)
    (tmp_path / "mixed.csv").write_bytes(mixed.encode())
    a, b = read_table(tmp_path / "lf.csv"), read_table(tmp_path / "mixed.csv")
    assert np.array_equal(a.t, b.t) and np.array_equal(a.column("FIC101.PV"), b.column("FIC101.PV"))


def test_time_going_back_other_than_an_hour_gets_no_daylight_saving_hint(tmp_path, capsys):
    path = tmp_path / "back.csv"
    path.write_text(_one_loop(ISO[:200] + ISO[150:310], PV))          # rows pasted twice, 500 s back
    assert main(["assess", str(path), "--column", "FIC101.PV", "--delay", "3", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "goes back at data row 201 (2024-10-27T00:33:10Z -> 2024-10-27T00:25:00Z)" in err
    assert "daylight-saving" not in err


# ---------------------------------------------------------------- local wall clocks: --time-zone

def _berlin_wall(start_utc: datetime, n: int) -> list[str]:
    """What a Europe/Berlin clock without offset writes every 10 s from ``start_utc`` (no offset in the text)."""
    from zoneinfo import ZoneInfo
    zone = ZoneInfo("Europe/Berlin")
    return [(start_utc + timedelta(seconds=TS * i)).astimezone(zone).strftime("%d.%m.%Y %H:%M:%S") for i in range(n)]


def test_a_local_clock_over_the_autumn_change_reads_as_increasing_utc_with_its_zone(tmp_path, capsys):
    from replay.tabular import read_table
    start = datetime(2024, 10, 27, 0, 30, tzinfo=timezone.utc)    # 02:30 CEST; the hour 02:00-03:00 comes twice
    stamps = _berlin_wall(start, N)
    assert len(set(stamps)) < N                                    # the repeated hour: the same text twice
    path = tmp_path / "local.csv"
    path.write_text("Zeitstempel;TIC300.PV\n" + "".join(f"{s};{_eu(float(x))}\n" for s, x in
                                                           zip(stamps, PLANT[("TIC300", "PV")])))
    table = read_table(path, time_zone="Europe/Berlin")
    assert np.array_equal(table.t, start.timestamp() + TS * np.arange(N))
    assert "wall clock of Europe/Berlin" in table.time_kind
    rc = main(["assess", str(path), "--column", "TIC300.PV", "--delay", "3", "--reps", "40", "--max-order", "5",
               "--window", "360", "--stationarity", "off", "--time-zone", "Europe/Berlin", "--quiet"])
    err = capsys.readouterr().err
    assert rc == 0 and "goes back" not in err, err
    assert main(["assess", str(path), "--column", "TIC300.PV", "--delay", "3", "--quiet"]) == 2   # read as UTC
    assert "name its zone with --time-zone" in capsys.readouterr().err


@pytest.mark.parametrize("case, zone, reason", [
    ("spring-gap", "Europe/Berlin", "row 4, time column 'Timestamp': 2024-03-31 02:00:00 does not exist in "
                                    "Europe/Berlin (the clock skipped it at a daylight-saving change)"),
    ("unknown-zone", "Europe/Atlantis", "time zone 'Europe/Atlantis' is not an IANA zone name"),
])
def test_a_wall_clock_time_its_zone_skipped_or_an_unknown_zone_exits_2(tmp_path, capsys, case, zone, reason):
    stamps = [f"2024-03-31 01:59:{s:02d}" for s in (40, 50)] + [f"2024-03-31 02:00:{s:02d}" for s in range(0, 60, 10)]
    path = tmp_path / "spring.csv"
    path.write_text(_one_loop(stamps, PV[: len(stamps)]))
    rc = main(["info", str(path), "--time-zone", zone])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1 and reason in err, err


# ---------------------------------------------------------------- partly usable: exit 3, what was lost

def test_gaps_and_irregular_stamps_are_reported_not_resampled(tmp_path, capsys):
    keep = np.ones(N, bool)
    keep[300:330] = False                                          # five minutes without a row
    stamps = _stamps(lambda d: d.strftime("%Y-%m-%dT%H:%M:%S.%fZ"))
    pv = [repr(float(x)) for x in np.nan_to_num(PLANT[("FIC101", "PV")])]
    path = tmp_path / "gaps.csv"
    path.write_text(_one_loop([s for s, k in zip(stamps, keep) if k], [p for p, k in zip(pv, keep) if k]))
    out = tmp_path / "g.json"
    rc = main(["assess", str(path), "--column", "FIC101.PV", "--delay", "3", "--window", "300", "--reps", "40",
               "--max-order", "5", "--stationarity", "off", "--json", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 3, err
    assert "irregular time stamps in 'Timestamp': 1 of 689 steps differ from the median step 10 s" in err
    assert "FIC101.PV: 30 gap rows (y 30)" in err
    wins = json.loads(out.read_text())["loops"][0]["windows"]
    assert wins[0]["harris"] is not None and wins[0]["start_s"] == EPOCH0 and wins[0]["n"] == 300


def test_unknown_mode_words_are_counted_once_and_read_as_missing(tmp_path, capsys):
    modes = ["AUTO"] * 300 + ["TRK"] * 5 + ["Auto"] * 55
    path = tmp_path / "modes.txt"
    path.write_text("Time\tPV\tMODE\n" + "".join(f"{s}\t{p}\t{m}\n" for s, p, m in zip(ISO, PV, modes)))
    out = tmp_path / "m.json"
    rc = main(["assess", str(path), "--column", "PV", "--mode-column", "MODE", "--delay", "3", "--window", "300",
               "--reps", "40", "--max-order", "5", "--stationarity", "off", "--json", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 3, err
    line = next(ln for ln in err.splitlines() if "partial result (exit 3)" in ln)
    assert "MODE: 5 cell(s) of an unknown mode read as missing ('TRK' 5); PV: 5 non-finite rows (mode 5)" in line
    assert err.count("'TRK' 5") == 2                                # the warning and the exit-3 line
    assert json.loads(out.read_text())["loops"][0]["windows"][0]["harris"] is not None


def test_ts_that_contradicts_a_timestamp_column_names_it(tmp_path, capsys):
    path = tmp_path / "x.csv"
    path.write_text(_one_loop(ISO, PV))
    assert main(["assess", str(path), "--column", "FIC101.PV", "--delay", "3", "--ts", "1", "--quiet"]) == 2
    assert "--ts 1 s conflicts with the 'Timestamp' column" in capsys.readouterr().err


def test_a_loop_ts_s_that_is_not_the_files_spacing_is_refused_naming_both(tmp_path, capsys, clean):
    _, _, cfg = clean                                           # ts_s = 10 s for every loop
    path = tmp_path / "x.csv"
    path.write_text(_one_loop([f"2024-10-27T00:{i // 60:02d}:{i % 60:02d}Z" for i in range(N // 2)], PV))   # 1 s
    assert main(["assess", str(path), "--config", str(cfg), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "loop 'FIC101': ts_s = 10 s, but its PV 'FIC101.PV'" in err and "sampled every 1 s" in err, err


def test_a_file_without_time_takes_the_loops_ts_s_for_its_rows(tmp_path, capsys):
    cfg = tmp_path / "loops.toml"
    cfg.write_text(LOOP_FILE + f'[[loop]]\nname = "FIC101"\nts_s = {TS}\ndelay_samples = 3\ny = "FIC101.PV"\n')
    path = tmp_path / "rows.csv"
    path.write_text("FIC101.PV\n" + "".join(f"{p}\n" for p in PV))
    out = tmp_path / "o.json"
    assert main(["assess", str(path), "--config", str(cfg), "--json", str(out), "--quiet"]) in (0, 3)
    w = next(lp for lp in json.loads(out.read_text())["loops"] if lp["loop"] == "FIC101")["windows"][0]
    assert w["end_s"] - w["start_s"] == 360 * TS and w["harris"] is not None, w["flags"]   # rows 10 s apart, not 1 s


def test_info_on_an_export_lists_its_columns_and_what_was_lost(tmp_path, capsys):
    path = tmp_path / "pi.csv"
    _, words, write = EXPORTS["pi-vision-iso-z"]
    path.write_text(write(words))
    assert main(["info", str(path), "--json", str(tmp_path / "i.json")]) == 3
    doc = json.loads((tmp_path / "i.json").read_text())
    assert [s["name"] for s in doc["signals"]] == COLUMNS
    assert {s["ts_s"] for s in doc["signals"]} == {TS}
    assert any("FIC101.PV: 3 bad-value cell(s) read as missing" in d for d in doc["damage"])
    capsys.readouterr()


def test_init_on_an_export_groups_the_loops_and_keeps_the_epoch_start_exact(tmp_path, capsys):
    path = tmp_path / "ip21.txt"
    _, words, write = EXPORTS["ip21-long"]
    path.write_text(write(words))
    assert main(["init", str(path)]) == 0
    out = capsys.readouterr().out
    assert out.count("[[loop]]") == 4 and 'mode = "FIC101.MODE"' in out
    assert f"t0_s = {EPOCH0!r}" in out                     # was 1.70925e+09: 20 min and a grid offset away
