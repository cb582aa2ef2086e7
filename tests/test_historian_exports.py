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
LOOPS = ("FIC101", "LIC204", "TIC300", "PIC400")
SIGNALS = {"PV": "y", "OP": "u", "SP": "r", "MODE": "mode"}
# bad cells in the second window only (rows 360-719), so the first window of every loop keeps its result
BAD = {("FIC101", "PV"): {400: "bad", 401: "timeout", 500: "nodata"}, ("TIC300", "OP"): {600: "bad", 650: "calc"}}
# mode code per row (0 manual, 1 auto, 2 cascade) and the word each historian writes for the non-default ones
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


def _long(stamps, words, delim=","):
    lines = [delim.join(["NAME", "TS", "VALUE", "STATUS"])]
    for c in COLUMNS:                                                     # grouped by tag, as a query returns
        key = (c.split(".")[0], c.split(".")[1])
        lines += [delim.join([c, s, _cell(key, i, words), "Good"]) for i, s in enumerate(stamps)]
    return "\n".join(lines) + "\n"


EXPORTS = {
    "pi-datalink-us": ("pi.csv", lambda: _wide(_stamps(lambda d: d.strftime("%-m/%-d/%Y %-I:%M:%S %p")), PI,
                                                  number=lambda x: f"{x:,.4f}", quote=True)),
    "pi-vision-iso-z": ("piv.csv", lambda: _wide(_stamps(lambda d: d.strftime("%Y-%m-%dT%H:%M:%SZ")), PI)),
    "ip21-long": ("ip21.txt", lambda: _long(_stamps(lambda d: d.strftime("%d-%b-%y %H:%M:%S.0").upper()), PI,
                                            "\t")),
    "phd-slashes": ("phd.csv", lambda: _wide(_stamps(lambda d: d.strftime("%Y/%m/%d %H:%M:%S")), PHD,
                                             time_header="TimeStamp")),
    "deltav-offset": ("dv.csv", lambda: _wide(_stamps(lambda d: d.astimezone(timezone(timedelta(hours=1)))
                                                      .isoformat(timespec="milliseconds")), DELTAV,
                                              time_header="DateTime")),
    "seeq-epoch-ms": ("seeq.csv", lambda: _wide(_stamps(lambda d: str(int(d.timestamp() * 1000))), DELTAV,
                                                time_header="Time")),
    "excel-eu-semicolon": ("eu.csv", lambda: _wide(_stamps(lambda d: d.strftime("%d.%m.%Y %H:%M:%S")), EXCEL,
                                                   delim=";", time_header="Zeitstempel", number=_eu)),
    "excel-day-numbers": ("days.csv", lambda: _wide(_stamps(lambda d: repr(d.timestamp() / 86400 + 25569)),
                                                    EXCEL, time_header="Date")),
    "excel-date-time-tab": ("split.txt", lambda: _wide(_stamps(lambda d: (d.strftime("%m/%d/%Y"),
                                                                          d.strftime("%H:%M:%S"))), PHD,
                                                       delim="\t", head=["Date", "Time"])),
    "time-s-relative": ("rel.csv", lambda: _wide([repr(EPOCH0 + TS * i) for i in range(N)], PHD,
                                                 time_header="time_s")),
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


@pytest.mark.parametrize("style", list(EXPORTS))
def test_every_export_gives_the_clean_files_assessment(tmp_path, capsys, clean, style):
    rc_clean, doc_clean, cfg = clean
    name, write = EXPORTS[style]
    path = tmp_path / name
    text = write()
    path.write_bytes(text.encode("cp1252" if style == "excel-eu-semicolon" else "utf-8"))
    rc, doc, err = _assess(tmp_path, capsys, path, cfg)
    assert rc == rc_clean, err
    assert doc["loops"] == doc_clean["loops"], style
    lines = [ln for ln in err.splitlines() if "partial result (exit 3)" in ln]
    assert len(lines) == 1, err
    for col in ("FIC101.PV", "TIC300.OP"):
        n = sum(_written(style, w) for w in BAD[tuple(col.split("."))].values())
        assert f"{col}: {n} bad-value cell(s) read as missing" in lines[0], (style, lines[0])


def _written(style: str, word: str) -> bool:
    """The bad cell is text in this export (an empty cell or "nan" is a plain missing number)."""
    words = {"pi-datalink-us": PI, "pi-vision-iso-z": PI, "ip21-long": PI, "phd-slashes": PHD,
             "deltav-offset": DELTAV, "seeq-epoch-ms": DELTAV, "excel-eu-semicolon": EXCEL,
             "excel-day-numbers": EXCEL, "excel-date-time-tab": PHD, "time-s-relative": PHD}[style]
    cell = words[word]
    return bool(cell) and cell.lower() != "nan"
