"""Damaged files: truncated, bad CRC, bad magic and empty MCAP logs; .rrd outputs on SIGINT/SIGTERM.

Readers must never raise on damage, never yield a message that was not in the
file, and say what they read and where they stopped; commands report the same
on stderr (exit 0 with what was readable, 2 when nothing was).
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


def read_prefix(data: bytes):
    """Read damaged bytes; assert what came out is an intact prefix of the original messages."""
    it = iter_raw(io.BytesIO(data))
    got = [m.data for m in it]                      # must not raise, whatever the damage
    assert got == PAYLOADS[: len(got)], "a damaged file yielded a message that was not written"
    return got, it.report


@settings(max_examples=120 * SCALE, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(["zstd", "none"]), st.floats(0, 1), st.integers(0, 255), st.booleans())
def test_any_single_byte_flip_or_cut_yields_an_intact_prefix_and_a_report(kind, where, value, cut):
    data = GOOD_ZSTD if kind == "zstd" else GOOD_RAW
    pos = min(int(where * len(data)), len(data) - 1)
    damaged = data[:pos] if cut else data[:pos] + bytes([value]) + data[pos + 1:]
    got, report = read_prefix(damaged)
    if cut or damaged != data:
        if len(got) < N_MSG:
            assert report.stopped_early and report.error and 0 <= report.offset <= len(damaged)
    assert report.messages == len(got)


@pytest.mark.parametrize("kind", ["zstd", "none"])
def test_bad_crc_inside_a_chunk_stops_there_with_the_reason(kind):
    data = bytearray(GOOD_ZSTD if kind == "zstd" else GOOD_RAW)
    target = PAYLOADS[N_MSG // 2]
    if kind == "none":                      # flip one digit inside a stored payload: only the CRC can tell
        at = bytes(data).index(target) + 10
        data[at] = ord("7") if data[at] != ord("7") else ord("8")
    else:
        at = len(data) // 2
        data[at] ^= 0x55
    got, report = read_prefix(bytes(data))
    assert len(got) < N_MSG and report.stopped_early
    assert report.offset < at
    if kind == "none":
        assert "crc" in report.error.lower()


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
    rc = main(["assess", str(cut_log), "--delay", "2", "--window", "200", "--reps", "20", "--order", "2",
               "--max-order", "2", "--stationarity", "off", "--json", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 0, err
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
    sink.log_window("L", {{"end_s": float(i), "order": 3, "stationary": True,
                          "harris": {{"xi": 1.5, "eta": 0.6, "ci": {{"bc_percentile": [1.2, 1.8]}}}}}}, i)
    i += 1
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
    proc.wait_for("writing", timeout=30)
    time.sleep(1.0)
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
    assert rc == 0, err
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
