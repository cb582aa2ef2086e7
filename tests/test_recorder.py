"""The historian recorder in its own process, real publishers in others, over loopback.

Also the loopback-safe Zenoh configuration every bus command shares.
"""
from __future__ import annotations

import json
import re
import signal
import threading
import time

import pytest
import zenoh
from helpers_zenoh import START_S, free_port, loopback_config, spawn, spawn_program, wait_until
from mcap.reader import make_reader
from programs.recorder_messages import TOPICS, payload

from cpa_stream.bus.zenoh_session import make_config
from cpa_stream.cli.options import add_zenoh_args, zenoh_config_from_args
from cpa_stream.cli.main import main
from cpa_stream.errors import ConfigError, InvalidParameterError
from recorders.historian import record
from recorders.publisher import declare_publishers, wait_matching
from replay.mcap_log import iter_raw

READY = "cpa-stream record: recording"
FLOOD_CAP = 2_000_000   # messages: seconds of flood at loopback rates, so the stop comes while it still flows


def expected(n: int, start: int = 0) -> list[tuple[str, bytes]]:
    return [(TOPICS[i % 2], payload(i)) for i in range(start, start + n)]


def publisher(port: int, start: int, n: int | None, *, malformed_at: int = -1, hold: bool = False,
              delete_first: bool = False):
    """``tests/programs/recorder_publisher.py``: messages start.. (n=None: until killed), then linger or hold."""
    args = ["--connect", port, "--start", start, *(["--forever"] if n is None else ["--n", n]),
            "--malformed-at", malformed_at, *(["--hold"] if hold else []), *(["--delete-first"] if delete_first else [])]
    return spawn_program("recorder_publisher", *args)


def recorder(tmp_path, port: int, *extra: str, out: str = "log.mcap"):
    # --duration is only a safety stop: every test ends the recorder by --max-messages or a signal
    proc = spawn(["cpa_stream.cli.main", "record", "--key", "plant/**", "--out", str(tmp_path / out),
                  "-l", f"tcp/127.0.0.1:{port}", "--json", "-", "--duration", "600", *extra])
    proc.wait_for(READY, timeout=START_S)   # a loaded machine took more than 15 s to import and subscribe
    return proc


def logged(path) -> int:
    """Messages in a log being written (flushed every second, no footer yet); 0 while it is unreadable."""
    try:
        return sum(1 for _ in iter_raw(path)) if path.exists() else 0
    except Exception:                     # caught mid-write: read again on the next poll
        return 0


def wait_logged(path, n: int, proc) -> None:
    wait_until(lambda: logged(path) >= n, 120, f"{path.name} to hold {n} messages", poll_s=0.1, detail=proc.stderr)


def read_log(path) -> list[tuple[str, bytes, int, int]]:
    with open(path, "rb") as f:  # mcap's own indexed reader: raises on a damaged file
        return [(c.topic, m.data, m.log_time, m.publish_time) for _, c, m in make_reader(f).iter_messages()]


def finish(proc) -> dict:
    rc, out, err = proc.finish(timeout=120)
    assert rc == 0, err
    return json.loads(out)


@pytest.mark.slow
def test_n_messages_sent_n_recorded_with_equal_bytes(tmp_path):
    port, n = free_port(), 60
    rec = recorder(tmp_path, port, "--max-messages", str(n))
    t_before = time.time_ns()
    pub = publisher(port, 0, n)
    stats = finish(rec)
    assert pub.finish(120)[0] == 0
    got = read_log(tmp_path / "log.mcap")
    assert [(t, d) for t, d, _, _ in got] == expected(n)
    assert stats["messages"] == n and stats["malformed"] == 0
    assert stats["payload_bytes"] == sum(len(d) for _, d in expected(n))
    assert stats["files"] == [str(tmp_path / "log.mcap")]
    log_times = [lt for *_, lt, _ in got]
    assert log_times == sorted(log_times) and t_before - 20e9 < log_times[0] <= time.time_ns()
    assert [pt for *_, pt in got][:3] == [0, 100_000_000, 200_000_000]  # first sample's t, in ns


@pytest.mark.slow
def test_sigint_mid_run_leaves_a_complete_readable_file(tmp_path):
    port = free_port()
    rec = recorder(tmp_path, port)
    pub = publisher(port, 0, None)
    pub.wait_for("publishing", timeout=START_S)
    wait_logged(tmp_path / "log.mcap", 11, rec)         # mid-run: the stream is going and reaching the file
    rec.popen.send_signal(signal.SIGINT)
    stats = finish(rec)
    pub.kill()
    got = read_log(tmp_path / "log.mcap")  # footer and index present, or this raises
    assert stats["messages"] == len(got) > 10
    assert [(t, d) for t, d, *_ in got] == expected(len(got))  # no gap: nothing dropped


@pytest.mark.slow
def test_hard_kill_loses_at_most_the_last_flush_interval(tmp_path):
    port, n = free_port(), 40
    rec = recorder(tmp_path, port)  # flushes the open chunk every second
    pub = publisher(port, 0, n, hold=True)
    pub.wait_for(f"sent {n}", timeout=START_S)
    wait_logged(tmp_path / "log.mcap", n, rec)          # a flush has put all n on disk
    rec.popen.kill()
    rec.popen.wait()
    pub.release()
    pub.finish(120)
    it = iter_raw(tmp_path / "log.mcap")
    assert [(m.topic, m.data) for m in it] == expected(n)
    assert it.report.stopped_early and "without a footer" in it.report.error


@pytest.mark.slow
def test_sigterm_also_finishes_the_file(tmp_path):
    port = free_port()
    rec = recorder(tmp_path, port)
    rec.popen.send_signal(signal.SIGTERM)
    stats = finish(rec)
    assert stats["messages"] == 0 and read_log(tmp_path / "log.mcap") == []


@pytest.mark.slow
def test_recording_continues_across_a_publisher_restart(tmp_path):
    port, n = free_port(), 20
    rec = recorder(tmp_path, port, "--max-messages", str(2 * n))
    first = publisher(port, 0, n, hold=True)
    first.wait_for(f"sent {n}", timeout=START_S)
    wait_logged(tmp_path / "log.mcap", n, rec)          # the recorder has them all: now the publisher may go
    first.release()
    assert first.finish(120)[0] == 0  # gone: its session is closed
    second = publisher(port, n, n)
    stats = finish(rec)
    assert second.finish(120)[0] == 0
    assert [(t, d) for t, d, *_ in read_log(tmp_path / "log.mcap")] == expected(2 * n)
    assert stats["messages"] == 2 * n


@pytest.mark.slow
def test_rotation_makes_several_valid_files_whose_union_is_everything(tmp_path):
    port, n = free_port(), 300
    rec = recorder(tmp_path, port, "--max-messages", str(n), "--rotate-mb", "0.004", "--chunk-kb", "1")
    pub = publisher(port, 0, n)
    stats = finish(rec)
    assert pub.finish(120)[0] == 0
    files = stats["files"]
    assert len(files) >= 3
    assert [f.rsplit("/", 1)[1] for f in files[:2]] == ["log-0001.mcap", "log-0002.mcap"]
    union = [(t, d) for f in files for t, d, *_ in read_log(f)]
    assert union == expected(n)
    assert not (tmp_path / "log.mcap").exists()


@pytest.mark.slow
def test_malformed_payload_is_recorded_raw_and_counted(tmp_path):
    port, n = free_port(), 6
    rec = recorder(tmp_path, port, "--max-messages", str(n))
    pub = publisher(port, 0, n, malformed_at=3, delete_first=True)
    stats = finish(rec)
    assert pub.finish(120)[0] == 0
    got = read_log(tmp_path / "log.mcap")
    assert got[3][1] == b"garbage, not JSON" and len(got) == n
    assert got[3][3] == got[3][2]  # publish_time falls back to receive time
    assert stats["malformed"] == 1 and "invalid JSON" in stats["reasons"][0]
    assert stats["deletes"] == 1
    assert "1 malformed, 1 deletes ignored" in rec.stderr()


@pytest.mark.slow
def test_stop_and_rotation_by_age_work_under_a_stream_that_never_pauses(tmp_path):
    """A flood keeps the subscriber queue non-empty: stop and time duties must not wait for a lull."""
    port = free_port()
    done, stop = threading.Event(), threading.Event()
    with zenoh.open(loopback_config(port)) as rx, zenoh.open(loopback_config(connect_ports=[port])) as tx:
        pubs = declare_publishers(tx, TOPICS[:1])
        sent = [0]

        def flood():
            assert wait_matching(pubs.values(), START_S)
            while not done.is_set() and sent[0] < FLOOD_CAP:  # until the recorder has returned
                pubs[TOPICS[0]].put(payload(sent[0]))
                sent[0] += 1

        stopped_at = []

        def stop_after_two_rotations():
            # rotate_s = 0.3: once two more files are open than when the flood was going, two rotations by
            # age happened under the flood
            wait_until(lambda: done.is_set() or sent[0] >= 1000, START_S, "the flood to start", poll_s=0.01)
            before = len(list(tmp_path.glob("f-*.mcap")))
            wait_until(lambda: done.is_set() or len(list(tmp_path.glob("f-*.mcap"))) >= before + 2, 120,
                       "the recorder to rotate twice by age under the flood", poll_s=0.01)
            stopped_at.append(time.monotonic())
            stop.set()

        thread = threading.Thread(target=flood)
        stopper = threading.Thread(target=stop_after_two_rotations, daemon=True)
        thread.start()
        stopper.start()
        try:
            result = record(rx, "plant/**", tmp_path / "f.mcap", rotate_s=0.3, stop_event=stop)
        finally:
            done.set()
            thread.join()
    assert stopped_at and time.monotonic() - stopped_at[0] < 8.0 and sent[0] < FLOOD_CAP  # stop did not wait for a lull
    assert len(result.files) >= 2 and result.messages > 0
    union = [d for f in result.files for _, d, *_ in read_log(f)]
    assert union == [payload(i) for i in range(len(union))]  # a gap-free prefix


@pytest.mark.parametrize(
    "argv, match",
    [
        (["--max-messages", "0"], r"--max-messages: expected a positive count, got 0"),
        (["--chunk-kb", "0"], r"--chunk-kb: expected a positive size, got 0"),
        (["--rotate-mb", "-1"], r"rotate_bytes: expected a positive number or None, got -1000000.0"),
    ],
)
def test_record_cli_rejects_bad_options_with_exit_2(tmp_path, capsys, argv, match):
    rc = main(["record", "--out", str(tmp_path / "x.mcap"), "-l", "tcp/127.0.0.1:0", *argv])
    assert rc == 2
    assert re.search(match, capsys.readouterr().err)


# -- the session configuration ------------------------------------------------------------

def _get(conf, key):
    return json.loads(conf.get_json(key))


@pytest.mark.parametrize(
    "mode, listen, connect",
    [
        ("peer", ["tcp/127.0.0.1:0"], ["tcp/127.0.0.1:7447"]),
        ("client", [], ["tcp/127.0.0.1:7447"]),
        ("router", ["tcp/127.0.0.1:7447"], []),
    ],
)
def test_defaults_are_loopback_only_without_multicast(mode, listen, connect):
    conf = make_config(mode)
    assert _get(conf, "mode") == mode and _get(conf, "scouting/multicast/enabled") is False
    assert _get(conf, "listen/endpoints") == listen and _get(conf, "connect/endpoints") == connect


def test_explicit_listen_dials_nobody_and_explicit_connect_is_kept():
    conf = make_config("peer", listen=["tcp/127.0.0.1:17000"])
    assert _get(conf, "connect/endpoints") == [] and _get(conf, "listen/endpoints") == ["tcp/127.0.0.1:17000"]
    conf = make_config("client", connect="tcp/127.0.0.1:17001")
    assert _get(conf, "connect/endpoints") == ["tcp/127.0.0.1:17001"]


def test_config_file_is_the_users_word_for_keys_it_sets(tmp_path):
    f = tmp_path / "z.json5"
    f.write_text('{ mode: "client", scouting: { multicast: { enabled: true } },\n'
                 '  connect: { endpoints: ["tcp/127.0.0.1:17002"] } }')
    conf = make_config(None, config_file=f)
    assert _get(conf, "mode") == "client" and _get(conf, "scouting/multicast/enabled") is True
    assert _get(conf, "connect/endpoints") == ["tcp/127.0.0.1:17002"] and _get(conf, "listen/endpoints") == []
    conf = make_config("peer", connect=["tcp/127.0.0.1:17003"], config_file=f)  # the command line wins
    assert _get(conf, "mode") == "peer" and _get(conf, "connect/endpoints") == ["tcp/127.0.0.1:17003"]


def test_config_file_silent_on_scouting_stays_safe(tmp_path):
    f = tmp_path / "z.json5"
    f.write_text('{ mode: "peer" }')
    conf = make_config(None, config_file=f)
    assert _get(conf, "scouting/multicast/enabled") is False
    assert _get(conf, "listen/endpoints") == ["tcp/127.0.0.1:0"]


def test_bad_session_parameters_are_named():
    with pytest.raises(InvalidParameterError, match=r"mode: expected one of \('peer', 'client', 'router'\), got 'server'"):
        make_config("server")
    with pytest.raises(InvalidParameterError, match=r"listen: expected Zenoh endpoints like 'tcp/127.0.0.1:7447', got '127.0.0.1:80'"):
        make_config(listen=["127.0.0.1:80"])
    with pytest.raises(ConfigError, match=r"config_file: expected a readable Zenoh JSON5 config, .*nope.json5 gave"):
        make_config(config_file="/nonexistent/nope.json5")


def test_add_zenoh_args_parses_like_zenohs_tools():
    import argparse

    p = add_zenoh_args(argparse.ArgumentParser())
    args = p.parse_args(["-m", "client", "-e", "tcp/127.0.0.1:17004", "--connect", "tcp/127.0.0.1:17005"])
    conf = zenoh_config_from_args(args)
    assert _get(conf, "connect/endpoints") == ["tcp/127.0.0.1:17004", "tcp/127.0.0.1:17005"]
    assert _get(conf, "mode") == "client" and args.zenoh_config is None


def test_a_router_session_routes_between_two_clients():
    port = free_port()
    with zenoh.open(make_config("router", listen=[f"tcp/127.0.0.1:{port}"])) as _router, \
         zenoh.open(make_config("client", connect=[f"tcp/127.0.0.1:{port}"])) as a, \
         zenoh.open(make_config("client", connect=[f"tcp/127.0.0.1:{port}"])) as b:
        sub = b.declare_subscriber("plant/**", zenoh.handlers.FifoChannel(16))
        pub = a.declare_publisher("plant/a/L1/y")
        wait_until(lambda: pub.matching_status.matching, 60, "the publisher of client a to match client b's subscriber")
        pub.put(payload(1))
        assert sub.recv().payload.to_bytes() == payload(1)


def test_the_historian_reports_its_live_count_and_rate(tmp_path):
    """``record`` shows progress: ``on_progress(messages, bytes, elapsed)`` every ``progress_s`` while recording."""
    import threading

    import zenoh
    from helpers_zenoh import free_port, loopback_config

    from cpa_stream.payload import encode_samples
    from recorders.historian import record

    seen, stop = [], threading.Event()

    def progress(messages, payload_bytes, elapsed_s):
        seen.append((messages, payload_bytes, elapsed_s))
        if len(seen) >= 2:
            stop.set()

    with zenoh.open(loopback_config(free_port())) as session:
        pub = session.declare_publisher("plant/a/L/y")

        def publish():
            k = 0
            while not stop.is_set():
                pub.put(encode_samples([float(k)], [0.5]))
                k += 1
                stop.wait(0.01)

        threading.Thread(target=publish, daemon=True).start()
        res = record(session, "plant/**", tmp_path / "p.mcap", stop_event=stop, duration_s=120, progress_s=0.3,
                     on_progress=progress)
    assert len(seen) >= 2 and seen[-1][0] >= seen[0][0] and seen[-1][2] > seen[0][2]
    assert res.messages >= seen[-1][0] > 0
