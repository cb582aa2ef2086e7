"""Damaged files: truncated, bad CRC, bad magic and empty MCAP logs; .rrd outputs on SIGINT/SIGTERM.

Readers must never raise on damage, never yield a message that was not in the
file, and say what they read and where they stopped; commands report the same
on stderr (exit 3 with what was readable and a one-line summary of what was lost,
2 when nothing was).
"""
from __future__ import annotations

import io
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

#: CPA_FUZZ_SCALE=20 multiplies every example count (the deep run docs/reliability.md reports)
SCALE = int(os.environ.get("CPA_FUZZ_SCALE", "1"))

from cpa_stream.cli.main import main
from cpa_stream.payload import encode_samples
from recorders.mcap_log import McapLogWriter
from replay.mcap_log import iter_raw, load_signals

Y = "plant/a/L1/y"
N_MSG, PER_MSG = 40, 25


def _log(compression: str = "zstd") -> tuple[bytes, list[bytes]]:
    rng = np.random.default_rng(3)
    payloads = [encode_samples(np.arange(i * PER_MSG, (i + 1) * PER_MSG, dtype=float), rng.standard_normal(PER_MSG))
                for i in range(N_MSG)]
    buf = io.BytesIO()
    with McapLogWriter(buf, chunk_size=4096, compression=compression) as w:
        for i, p in enumerate(payloads):
            w.write(Y, p, log_time_ns=i + 1, publish_time_ns=i * PER_MSG * 10**9)
    return buf.getvalue(), payloads


GOOD_ZSTD, PAYLOADS = _log("zstd")
GOOD_RAW, _ = _log("none")


def read_intact(data: bytes):
    """Read damaged bytes; assert what came out is the original messages, in order, each unaltered, some skipped."""
    it = iter_raw(io.BytesIO(data))
    got = [m.data for m in it]                      # must not raise, whatever the damage
    pos = 0
    for m in got:                                   # an in-order subsequence of what was written
        while pos < N_MSG and PAYLOADS[pos] != m:
            pos += 1
        assert pos < N_MSG, "a damaged file yielded a message that was not written"
        pos += 1
    return got, it.report


read_prefix = read_intact


@settings(max_examples=120 * SCALE, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(["zstd", "none"]), st.floats(0, 1), st.integers(0, 255), st.booleans())
def test_any_single_byte_flip_or_cut_yields_intact_messages_and_reports_what_is_missing(kind, where, value, cut):
    data = GOOD_ZSTD if kind == "zstd" else GOOD_RAW
    pos = min(int(where * len(data)), len(data) - 1)
    damaged = data[:pos] if cut else data[:pos] + bytes([value]) + data[pos + 1:]
    got, report = read_intact(damaged)
    if len(got) < N_MSG:
        assert report.damaged and (report.skipped or report.stopped_early)
        assert report.stopped_early or report.error is None
        assert 0 <= report.offset <= len(damaged)
    if cut and pos < len(data) - 8:
        assert report.stopped_early and report.error
    assert report.messages == len(got)
    words = " ".join([report.error or "", *(x.reason for x in report.skipped)])
    assert "unpack requires" not in words and "buffer of" not in words      # sentences, not struct's words


def _chunk_offsets(data: bytes) -> list[int]:
    from replay.mcap_scan import RecordScan

    scan = RecordScan(data)
    list(scan.records())
    return sorted(c.chunk_start_offset for c in scan.summary["chunks"])


@pytest.mark.parametrize("kind", ["zstd", "none"])
def test_a_bad_chunk_is_skipped_counted_and_reading_goes_on(kind):
    data = bytearray(GOOD_ZSTD if kind == "zstd" else GOOD_RAW)
    target = PAYLOADS[N_MSG // 2]
    if kind == "none":                      # flip one digit inside a stored payload: only the CRC can tell
        at = bytes(data).index(target) + 10
        data[at] = ord("7") if data[at] != ord("7") else ord("8")
    else:
        starts = _chunk_offsets(bytes(data))
        at = (starts[len(starts) // 2] + starts[len(starts) // 2 + 1]) // 2     # inside a middle chunk's data
        data[at] ^= 0x55
    got, report = read_intact(bytes(data))
    assert len(got) < N_MSG and not report.stopped_early and report.damaged
    assert got[-1] == PAYLOADS[-1]                           # the chunks after the damage were read
    (skip,) = report.skipped
    assert skip.offset < at < skip.offset + skip.bytes
    assert report.lost_messages == N_MSG - len(got)
    assert skip.start_ns is not None and skip.start_ns <= skip.end_ns
    if kind == "none":
        assert "crc" in skip.reason.lower()
    assert "damaged chunk(s) skipped" in report.summary()


def test_one_flipped_byte_in_chunk_3_of_19_loses_one_chunk_not_the_rest():
    rng = np.random.default_rng(5)
    payloads = [encode_samples(np.arange(i * 60, (i + 1) * 60, dtype=float), rng.standard_normal(60))
                for i in range(190)]
    buf = io.BytesIO()
    with McapLogWriter(buf, chunk_size=16_000, compression="zstd") as w:
        for i, p in enumerate(payloads):
            w.write(Y, p, log_time_ns=(i + 1) * 10**9)
    data = bytearray(buf.getvalue())
    starts = _chunk_offsets(bytes(data))
    assert len(starts) >= 10
    data[(starts[2] + starts[3]) // 2] ^= 0xFF
    it = iter_raw(io.BytesIO(bytes(data)))
    got = [m.data for m in it]
    rep = it.report
    per_chunk = len(payloads) / len(starts)
    assert len(payloads) - len(got) <= 2 * per_chunk                # was: 88 % lost
    assert len(rep.skipped) == 1 and rep.lost_messages == len(payloads) - len(got)


def test_a_damaged_chunk_length_resynchronises_on_the_next_chunk():
    data = bytearray(GOOD_ZSTD)
    starts = _chunk_offsets(bytes(data))
    data[starts[3] + 8] ^= 0x40                  # the top byte of chunk 3's record length: framing lost
    got, report = read_intact(bytes(data))
    assert got[-1] == PAYLOADS[-1] and report.skipped
    assert "resynchronised" in report.skipped[0].reason


def test_trailing_bytes_after_the_footer_are_reported():
    got, report = read_intact(GOOD_ZSTD + b"garbage after the end")
    assert len(got) == N_MSG and report.trailing_bytes == 21 and report.damaged
    assert "trailing byte(s) after the footer" in report.summary()


@pytest.mark.parametrize("data, match", [
    (b"", r"ends between records without a footer|InvalidMagic|EndOfFile|without a footer"),
    (b"\x89MCAP0\r\n", r"without a footer"),
    (b"\x89MCAP9\r\n" + GOOD_ZSTD[8:], r"InvalidMagic"),
    (b"PAR1" + GOOD_ZSTD[4:], r"InvalidMagic"),
])
def test_empty_magic_only_and_bad_magic_files_report_offset_zero_and_why(data, match):
    signals, report = load_signals(io.BytesIO(data))
    assert signals == {} and report.messages == 0 and report.stopped_early
    assert report.offset <= 8 and report.error
    assert re.search(match, report.error), report.error


def test_bad_magic_at_the_end_still_yields_everything_and_says_so():
    got, report = read_prefix(GOOD_ZSTD[:-8] + b"\x89MCAPX\r\n")
    assert len(got) == N_MSG and report.stopped_early


# ---------------------------------------------------------------- the commands on damaged logs

@pytest.fixture
def cut_log(tmp_path):
    path = tmp_path / "cut.mcap"
    path.write_bytes(GOOD_ZSTD[: len(GOOD_ZSTD) * 2 // 3])
    return path


def test_assess_on_a_truncated_log_assesses_what_it_read_and_says_where_it_stopped(cut_log, tmp_path, capsys):
    out = tmp_path / "r.json"
    rc = main(["assess", str(cut_log), "--delay", "2", "--window", "200", "--reps", "40", "--order", "2",
               "--max-order", "2", "--stationarity", "off", "--json", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 3, err                                  # results written, input damaged
    got, report = read_prefix(cut_log.read_bytes())
    assert f"stopped early at byte {report.offset}" in err and f"{len(got)} messages" in err
    windows = json.loads(out.read_text())["loops"][0]["windows"]
    assert len(windows) == len(got) * PER_MSG // 200 >= 1      # every complete window of what was read


@pytest.mark.parametrize("content", [b"", b"\x89MCAP0\r\n", b"not an mcap at all"])
def test_assess_on_a_log_with_nothing_readable_exits_2_with_the_reason(tmp_path, capsys, content):
    path = tmp_path / "bad.mcap"
    path.write_bytes(content)
    rc = main(["assess", str(path), "--delay", "2"])
    err = capsys.readouterr().err
    assert rc == 2 and "no readable samples" in err and "stopped early at byte" in err


# ---------------------------------------------------------------- .rrd closed validly on signals

LIVE_SINK = r"""
import sys, time
sys.path.insert(0, {repo!r})
import argparse
from recorders.rerun_sink import RerunSink, make_blueprint, RecordingTarget, open_recording
rec = open_recording(RecordingTarget(save={out!r}), "cpa-stream-test", blueprint=make_blueprint(["L"]))
sink = RerunSink(rec)
print("writing", file=sys.stderr, flush=True)
i = 0
while True:                             # live ticks, as watch logs them, until a signal arrives
    sink.log_window("L", {{"start_s": float(i) - 1, "end_s": float(i), "n": 100, "order": 3, "stationary": True,
                          "harris": {{"xi": 1.5, "eta": 0.6, "bias": 0.0, "se": 0.1,
                                      "ci": {{"bc_percentile": [1.2, 1.8]}}}},
                          "settling_time": {{"value": 5, "bias": 0, "se": 1, "ci": {{}}}}}}, i)
    i += 1
    if i == 20:
        print("20 windows", file=sys.stderr, flush=True)
    time.sleep(0.002)
"""


def rrd_verify(path) -> subprocess.CompletedProcess:
    import shutil

    exe = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
    return subprocess.run([exe, "rrd", "verify", str(path)], capture_output=True, text=True, timeout=60)


def _interrupt_live_sink(tmp_path, sig) -> tuple[Path, int]:
    from helpers_zenoh import REPO, spawn

    out = tmp_path / "live.rrd"
    proc = spawn(LIVE_SINK.format(repo=str(REPO), out=str(out)))
    proc.wait_for("20 windows", timeout=120)           # windows logged live, then the signal
    proc.popen.send_signal(sig)
    rc, _, _ = proc.finish(timeout=30)
    return out, rc


def test_a_live_recording_interrupted_by_sigint_is_closed_validly(tmp_path):
    out, rc = _interrupt_live_sink(tmp_path, signal.SIGINT)
    v = rrd_verify(out)
    assert v.returncode == 0, v.stdout + v.stderr
    from replay.rrd import read_recording

    assert len(read_recording(out)["L"]) > 10


def test_a_live_recording_terminated_by_sigterm_is_closed_validly(tmp_path):
    out, rc = _interrupt_live_sink(tmp_path, signal.SIGTERM)
    v = rrd_verify(out)
    assert v.returncode == 0, v.stdout + v.stderr


LOOPS = """
[defaults]
window = 200
hop = 200
reps = 40
order = 2
max_order = 2
stationarity = "off"
methods = ["percentile"]
[[loop]]
name = "L1"
ts_s = 1.0
t0_s = 0.0
delay_samples = 2
y = "plant/a/L1/y"
"""


def test_replay_of_a_truncated_log_assesses_the_readable_part_and_reports_the_cut(cut_log, tmp_path, capsys):
    (tmp_path / "loops.toml").write_text(LOOPS)
    rc = main(["replay", str(cut_log), "--config", str(tmp_path / "loops.toml"), "--json", str(tmp_path / "r.json"),
               "--save", str(tmp_path / "r.rrd")])
    err = capsys.readouterr().err
    assert rc == 3, err                                  # results written, input damaged
    got, report = read_prefix(cut_log.read_bytes())
    doc = json.loads((tmp_path / "r.json").read_text())
    read = doc["replay"]["read"]
    assert read["stopped_early"] and read["offset"] == report.offset and read["messages"] == len(got)
    assert f"stopped early at byte {report.offset}" in err
    windows = doc["loops"][0]["windows"]
    assert len(windows) == len(got) * PER_MSG // 200 and all(w["harris"]["xi"] for w in windows)
    assert rrd_verify(tmp_path / "r.rrd").returncode == 0


def test_watch_writing_a_recording_closes_it_validly_on_sigterm(tmp_path):
    """SIGTERM (what a service manager sends); SIGINT is covered by tests/test_faults.py's watch."""
    sig = signal.SIGTERM
    from helpers_zenoh import free_port, peer_code, spawn

    (tmp_path / "loops.toml").write_text(LOOPS)
    port = free_port()
    out = tmp_path / "w.rrd"
    watch = spawn(["cpa_stream.cli.main", "watch", "--config", str(tmp_path / "loops.toml"), "-l",
                   f"tcp/127.0.0.1:{port}", "--no-results", "--save", str(out), "--duration", "60"])
    pub = None
    try:
        watch.wait_for("cpa-stream watch: watching", 30)
        pub = spawn(peer_code(connect_ports=[port]) + """
import numpy as np
from recorders.publisher import declare_publishers, wait_matching
from cpa_stream.payload import encode_samples
p = declare_publishers(session, ["plant/a/L1/y"])["plant/a/L1/y"]
assert wait_matching([p], 20)
y = np.random.default_rng(1).standard_normal(1000)
for i in range(0, 1000, 50):
    p.put(encode_samples(np.arange(i, i + 50, dtype=float), y[i:i + 50]))
print("sent", file=sys.stderr, flush=True)
time.sleep(60)
""")
        pub.wait_for("sent", 30)
        time.sleep(2.0)                                   # windows assessed and logged live
        watch.popen.send_signal(sig)
        rc, _, err = watch.finish(60)
    finally:
        watch.kill()
        if pub is not None:
            pub.kill()
    assert rc == 0, err
    v = rrd_verify(out)
    assert v.returncode == 0, v.stdout + v.stderr
    from replay.rrd import read_recording

    assert len(read_recording(out)["L1"]) == 5
