"""Issue 13's input contract through the real command line: every damaged, partial or unusable input
exits 0 / 2 / 3 as the README says, and says what happened (docs/reliability.md#input-contract).

Each test runs the command line's ``main`` on real files (CSV, MCAP logs written by the project's
own writer, then damaged byte by byte), in this process with stdout, stderr and the log captured;
one case of each exit status (0, 2, 3) and the help also go through ``python -m cpa_stream.cli.main``
in a subprocess, so the statuses are those of the real process. (Every test in a subprocess cost
about a minute of the suite, nearly all of it interpreter and library start-up.)
"""
from __future__ import annotations

import io
import json
import logging
import os
import subprocess
import sys
import time
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from cpa_stream.cli.contract import EPILOG
from cpa_stream.cli.main import COMMANDS, main
from recorders.mcap_log import McapLogWriter, write_signals

pytestmark = pytest.mark.slow   # the real CLI on real logs, a few in a subprocess

ROOT = Path(__file__).resolve().parents[1]
Y, U = "plant/a/L1/y", "plant/a/L1/u"
FAST = ["--reps", "40", "--stationarity", "off", "--max-order", "5"]
LOOPS = """
[defaults]
window = 1000
hop = 500
reps = 40
max_order = 5
stationarity = "off"
[[loop]]
name = "L1"
ts_s = 1.0
delay_samples = 2
y = "{y}"
u = "{u}"
"""


def cli_process(*argv, timeout=300) -> subprocess.CompletedProcess:
    """The command as a user runs it: its own interpreter, its own exit status."""
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OPENBLAS_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, "-m", "cpa_stream.cli.main", *map(str, argv)], capture_output=True,
                          text=True, env=env, timeout=timeout)


def cli(*argv) -> SimpleNamespace:
    """``main(argv)`` in this process: its return value is the exit status; stdout, stderr and every log
    record (which a real process writes to stderr) captured as a subprocess's would be."""
    out, err = io.StringIO(), io.StringIO()
    handler = logging.StreamHandler(err)
    handler.setFormatter(logging.Formatter("%(levelname)s %(name)s: %(message)s"))
    root = logging.getLogger()
    root.addHandler(handler)
    try:
        with redirect_stdout(out), redirect_stderr(err):
            try:
                rc = main([str(a) for a in argv])
            except SystemExit as exc:                     # argparse: --help and usage errors
                rc = exc.code if isinstance(exc.code, int) else 2
    finally:
        root.removeHandler(handler)
    return SimpleNamespace(returncode=rc, stdout=out.getvalue(), stderr=err.getvalue())


def _ar(n: int, seed: int = 0) -> np.ndarray:
    e = np.random.default_rng(seed).standard_normal(n + 100)
    y = np.zeros_like(e)
    for k in range(1, e.size):
        y[k] = 0.6 * y[k - 1] + e[k]
    return y[100:]


def _csv(path: Path, y, t=None, bom=False) -> Path:
    t = np.arange(len(y), dtype=float) if t is None else t
    path.write_text("t,y\n" + "\n".join(f"{a!r},{b!r}" for a, b in zip(t.tolist(), np.asarray(y).tolist())),
                    encoding="utf-8-sig" if bom else "utf-8")
    return path


@pytest.fixture(scope="module")
def log_bytes() -> bytes:
    """12 000 s of y and u in 60-sample messages, zstd chunks of ~16 kB (many chunks)."""
    t = np.arange(12_000, dtype=float)
    buf = io.BytesIO()
    write_signals(buf, {Y: (t, _ar(12_000, 1)), U: (t, _ar(12_000, 2))}, batch_size=60, chunk_size=16_000)
    return buf.getvalue()


@pytest.fixture
def loops(tmp_path) -> Path:
    p = tmp_path / "loops.toml"
    p.write_text(LOOPS.format(y=Y, u=U))
    return p


def _chunk_starts(data: bytes) -> list[int]:
    from replay.mcap_scan import RecordScan

    scan = RecordScan(data)
    list(scan.records())
    return sorted(c.chunk_start_offset for c in scan.summary["chunks"])


# ---------------------------------------------------------------- the contract is stated everywhere

def test_every_verb_help_ends_with_the_one_exit_status_epilog():
    from cpa_stream.cli.main import build_parser

    sub = next(a for a in build_parser()._actions if a.dest == "command")
    assert set(sub.choices) == set(COMMANDS)
    for verb, parser in sub.choices.items():                 # every verb, from the one parser
        assert " ".join(parser.format_help().split()).endswith(EPILOG), verb
    for verb in ("assess", "record"):                       # and through the real command line
        r = cli_process(verb, "--help")
        assert r.returncode == 0 and " ".join(r.stdout.split()).endswith(EPILOG), verb
    readme = " ".join((ROOT / "README.md").read_text().split())
    for words in ("| 0 | done; the input was whole |", "| 1 | internal error", "partial result (exit 3)"):
        assert words in readme


# ---------------------------------------------------------------- the real process: one case of each status

def test_the_real_process_exits_0_2_and_3_as_main_returns(tmp_path, log_bytes, loops):
    """The same statuses and messages from ``python -m cpa_stream.cli.main`` as from ``main`` in-process."""
    good = _csv(tmp_path / "y.csv", _ar(300))
    short = _csv(tmp_path / "short.csv", _ar(3))
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(log_bytes[: len(log_bytes) // 2])
    cases = [(0, ["assess", good, "--column", "y", "--delay", 2, *FAST], "window 0: diagnosis"),
             (2, ["assess", short, "--column", "y", "--delay", 2, *FAST], "one window needs at least 12"),
             (3, ["assess", cut, "--config", loops, "--quiet"], "log read stopped early at byte")]
    for status, argv, words in cases:
        real, here = cli_process(*argv), cli(*argv)
        assert (real.returncode, here.returncode) == (status, status), (argv, real.stderr)
        assert words in real.stdout + real.stderr and words in here.stdout + here.stderr, real.stderr
        assert "Traceback" not in real.stderr and real.stdout == here.stdout


# ---------------------------------------------------------------- exit 0: whole input

def test_a_12000_s_two_signal_log_with_a_config_gives_each_window_once(tmp_path, log_bytes, loops):
    log = tmp_path / "plant.mcap"
    log.write_bytes(log_bytes)
    r = cli("assess", log, "--config", loops, "--json", tmp_path / "a.json", "--quiet")
    assert r.returncode == 0, r.stderr
    wins = json.loads((tmp_path / "a.json").read_text())["loops"][0]["windows"]
    assert [w["window"] for w in wins] == list(range(23))          # was 34 records: windows 0-9 twice
    assert "resync" not in r.stderr and "late" not in r.stderr


def test_a_byte_order_mark_keeps_the_t_column(tmp_path):
    p = _csv(tmp_path / "bom.csv", _ar(300), t=2.0 * np.arange(300), bom=True)
    r = cli("assess", p, "--column", "y", "--delay", 2, *FAST, "--json", tmp_path / "b.json", "--quiet")
    assert r.returncode == 0, r.stderr
    (w,) = json.loads((tmp_path / "b.json").read_text())["loops"][0]["windows"]
    assert (w["start_s"], w["end_s"]) == (0.0, 600.0)


def test_a_missing_output_directory_is_created_up_front(tmp_path):
    p = _csv(tmp_path / "y.csv", _ar(300))
    out = tmp_path / "new" / "deeper" / "r.json"
    r = cli("assess", p, "--column", "y", "--delay", 2, *FAST, "--json", out, "--quiet")
    assert r.returncode == 0, r.stderr and out.is_file()


# ---------------------------------------------------------------- exit 2: nothing assessed, say why

@pytest.mark.parametrize(("rows", "argv", "match"), [
    (3, [], "3 sample(s) of 'y'; one window needs at least 12"),
    (300, ["--window", 400], "--window 400 is longer than the data (300 samples of 'y'): no window fits"),
    (300, ["--ts", 0.5], "--ts 0.5 s conflicts with the 't' column"),
    (300, ["--window", 100, "--delay", 100], "'delay_samples' (100) must be < 'window' (100)"),
    (300, ["--reps", 10**8], "GiB per window's bootstrap block; the limit is 4 GiB"),
    (300, ["--reps", 20, "--level", 0.95], r"'reps' (20) is too small for 'level' 0.95"),
], ids=["3-rows", "window-longer-than-data", "ts-conflicts-with-t", "delay>=window", "huge-reps", "reps<level"])
def test_unusable_tabular_input_exits_2_with_the_reason(tmp_path, rows, argv, match):
    p = _csv(tmp_path / "y.csv", _ar(rows))
    args = ["--delay", 2, *FAST, *argv]
    r = cli("assess", p, "--column", "y", *args)
    assert r.returncode == 2, r.stderr
    assert match in r.stderr and r.stdout == ""


def test_config_topics_absent_from_the_log_exit_2_listing_the_topics_found(tmp_path, log_bytes):
    log = tmp_path / "plant.mcap"
    log.write_bytes(log_bytes)
    cfg = tmp_path / "other.toml"
    cfg.write_text(LOOPS.format(y="plant/b/L9/y", u="plant/b/L9/u"))
    for verb in ("assess", "replay"):
        extra = ["--save", tmp_path / "r.rrd"] if verb == "replay" else ["--quiet"]
        r = cli(verb, log, "--config", cfg, *extra)
        assert r.returncode == 2, (verb, r.stderr)
        assert f"found 2 topic(s)/column(s): {U}, {Y}" in r.stderr, r.stderr


@pytest.mark.parametrize("content", [b"", b"\x89MCAP0\r\n", b"not an mcap"], ids=["empty", "magic-only", "text"])
def test_a_log_with_no_readable_message_is_an_error_for_assess_and_replay(tmp_path, loops, content):
    log = tmp_path / "bad.mcap"
    log.write_bytes(content)
    assert cli("assess", log, "--delay", 2).returncode == 2
    r = cli("replay", log, "--config", loops, "--save", tmp_path / "r.rrd")
    assert r.returncode == 2 and "no readable message" in r.stderr


def test_an_output_path_that_is_a_directory_is_refused_before_any_work(tmp_path, log_bytes, loops):
    log = tmp_path / "plant.mcap"
    log.write_bytes(log_bytes)
    start = time.monotonic()
    r = cli("assess", log, "--config", loops, "--json", tmp_path)
    assert r.returncode == 2 and "--json: " in r.stderr and "is a directory" in r.stderr
    assert r.stdout == "" and "window" not in r.stderr
    rec = cli("record", "--key", "plant/**", "-o", tmp_path)
    assert rec.returncode == 2 and "--out: " in rec.stderr and "is a directory" in rec.stderr
    assert time.monotonic() - start < 60


# ---------------------------------------------------------------- exit 3: results written, what was lost on stderr

def _partial_line(stderr: str) -> str:
    lines = [ln for ln in stderr.splitlines() if "partial result (exit 3)" in ln]
    assert len(lines) == 1, stderr
    return lines[0]


def test_a_constant_pv_is_refused_as_a_dead_tag_not_a_statsmodels_traceback(tmp_path):
    p = _csv(tmp_path / "dead.csv", np.full(600, 4.2))
    r = cli("assess", p, "--column", "y", "--delay", 2, "--reps", 40, "--json", tmp_path / "d.json", "--quiet")
    assert r.returncode == 3, r.stderr
    assert "constant signal (dead tag?)" in _partial_line(r.stderr)
    assert "Traceback" not in r.stderr and "x is constant" not in r.stderr
    (w,) = json.loads((tmp_path / "d.json").read_text())["loops"][0]["windows"]
    assert w["harris"] is None and any("dead tag" in f for f in w["flags"])


def test_duplicated_time_stamps_keep_the_first_and_are_counted(tmp_path):
    y = _ar(400)
    t = np.repeat(np.arange(200.0), 2)                 # every row written twice by the historian export
    p = _csv(tmp_path / "dup.csv", y, t=t)
    r = cli("assess", p, "--column", "y", "--delay", 2, *FAST, "--json", tmp_path / "d.json", "--quiet")
    assert r.returncode == 3, r.stderr
    assert "200 duplicated time stamp(s) in 't' (first at t = 0 s); the first row of each was kept" in \
        _partial_line(r.stderr)
    (w,) = json.loads((tmp_path / "d.json").read_text())["loops"][0]["windows"]
    assert w["n"] == 200 and w["harris"] is not None


@pytest.mark.parametrize("verb", ["assess", "replay"])
def test_a_flipped_byte_in_chunk_3_skips_that_chunk_and_exits_3(tmp_path, log_bytes, loops, verb):
    data = bytearray(log_bytes)
    starts = _chunk_starts(log_bytes)
    assert len(starts) >= 15
    data[(starts[2] + starts[3]) // 2] ^= 0xFF
    log = tmp_path / "flip.mcap"
    log.write_bytes(bytes(data))
    out = tmp_path / "r.json"
    extra = ["--save", tmp_path / "r.rrd"] if verb == "replay" else ["--quiet"]
    r = cli(verb, log, "--config", loops, "--json", out, *extra)
    assert r.returncode == 3, r.stderr
    line = _partial_line(r.stderr)
    assert "1 damaged chunk(s) skipped (" in line and "bytes" in line and "log time" in line
    doc = json.loads(out.read_text())
    wins = doc["loops"][0]["windows"] if "loops" in doc else None
    if verb == "assess":
        assert len([w for w in wins if w["harris"]]) >= 18            # was: 88 % of the data lost
    else:
        assert doc["replay"]["read"]["skipped"][0]["bytes"] > 0


@pytest.mark.parametrize("verb", ["assess", "replay"])
def test_a_truncated_log_exits_3_with_the_cut_in_one_line(tmp_path, log_bytes, loops, verb):
    log = tmp_path / "cut.mcap"
    log.write_bytes(log_bytes[: len(log_bytes) // 2])
    extra = ["--save", tmp_path / "r.rrd"] if verb == "replay" else ["--quiet"]
    r = cli(verb, log, "--config", loops, *extra)
    assert r.returncode == 3, r.stderr
    assert "log read stopped early at byte" in _partial_line(r.stderr)


def test_trailing_bytes_after_the_footer_are_reported(tmp_path, log_bytes, loops):
    log = tmp_path / "tail.mcap"
    log.write_bytes(log_bytes + b"\x00" * 100)
    r = cli("assess", log, "--config", loops, "--quiet")
    assert r.returncode == 3 and "100 byte(s) after the footer ignored" in _partial_line(r.stderr)


def test_a_loop_without_data_beside_one_with_data_exits_3(tmp_path, log_bytes):
    log = tmp_path / "plant.mcap"
    log.write_bytes(log_bytes)
    cfg = tmp_path / "two.toml"
    cfg.write_text(LOOPS.format(y=Y, u=U) + '[[loop]]\nname = "L2"\nts_s = 1.0\ndelay_samples = 2\n'
                   'y = "plant/a/L2/y"\n')
    r = cli("assess", log, "--config", cfg, "--quiet")
    assert r.returncode == 3
    assert "L2: no data (not in the input: y 'plant/a/L2/y')" in _partial_line(r.stderr)


def test_replay_skips_the_encodings_assess_skips(tmp_path, loops):
    from mcap.writer import Writer

    from cpa_stream.payload import encode_samples

    log = tmp_path / "enc.mcap"
    with open(log, "wb") as f:                    # a JSON payload on a channel that declares another encoding
        w = Writer(f)
        w.start()
        sid = w.register_schema("cpa.Samples", "jsonschema", b"{}")
        cid = w.register_channel(Y, "cbor", sid)
        for i in range(0, 1200, 60):
            w.add_message(cid, log_time=i + 1, publish_time=i + 1,
                          data=encode_samples(np.arange(i, i + 60, dtype=float), _ar(60, i)))
        w.finish()
    a = cli("assess", log, "--config", loops, "--quiet")
    b = cli("replay", log, "--config", loops, "--save", tmp_path / "r.rrd")
    assert a.returncode == 2 and "no readable samples" in a.stderr and "'cbor'" in a.stderr
    assert b.returncode == 3 and "20 message(s) in an encoding other than cpa-samples, json skipped" in _partial_line(b.stderr)
    assert "no window" in _partial_line(b.stderr)


# ---------------------------------------------------------------- η within [0, 1]

def test_eta_intervals_stay_in_0_1_on_a_poor_loop(tmp_path):
    te = ROOT / "tests" / "data" / "tennessee-eastman" / "d14_te.dat"
    r = cli("assess", te, "--column", 9, "--ts", 180, "--delay", 2, "--window", 200, "--hop", 100, "--reps", 100,
            "--methods", "normal,percentile", "--json", tmp_path / "te.json", "--quiet")
    assert r.returncode in (0, 3), r.stderr
    cis = [w["harris"]["eta_estimate"]["ci"][m] for w in json.loads((tmp_path / "te.json").read_text())["loops"][0]["windows"]
           if w["harris"] for m in ("normal", "percentile")]
    assert cis and all(0.0 <= lo <= hi <= 1.0 for lo, hi in cis if lo is not None)
