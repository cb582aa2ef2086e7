"""Faults: the router and the publisher die mid-stream; ``record`` and ``watch`` carry on by themselves.

One scenario, all in separate processes over loopback: a Python session in router
mode; ``cpa-stream record`` and ``cpa-stream watch`` as clients of it; a
publisher client sending one sample per message (``t = i``, ``ts = 1 s``).
The router is SIGKILLed and restarted on the same port, later the publisher is
SIGKILLed and a new one starts. Then:

* the recorder's log holds contiguous runs only: nothing delivered while
  connected is missing, nothing is duplicated, every message of the new
  publisher is there;
* replaying the log through the pipeline shows each outage as a gap event whose
  count is exactly the missing samples;
* ``watch`` reconnected (windows after both outages), counted the same kind of
  gaps, and its ``.rrd`` is valid.

Also: assessment falling behind never loses samples (pipeline level).
"""
from __future__ import annotations

import json
import signal
import threading
import time

import numpy as np
import pytest
from helpers_zenoh import START_S, free_port, spawn, spawn_program, wait_until

from cpa_stream.config import load_config
from cpa_stream.payload import decode_samples
from cpa_stream.stream import Pipeline
from replay.mcap_log import iter_raw, load_signals

TOPIC = "plant/a/L/y"
LOOPS = """
[defaults]
window = 200
hop = 100
reps = 40
order = 2
max_order = 2
stationarity = "off"
methods = ["percentile"]
backlog = "keep_all"
[[loop]]
name = "L"
ts_s = 1.0
t0_s = 0.0
delay_samples = 2
y = "plant/a/L/y"
"""


def router(port: int):
    proc = spawn_program("zenoh_router", "--listen", port)
    proc.wait_for("router up", START_S)
    return proc


def publisher(port: int, start: int, n: int):
    """Client: waits for a subscriber, puts t = start..start+n-1 at ~300 msg/s, barrier, ``done``."""
    return spawn_program("paced_publisher", "--mode", "client", "--connect", port, "--topic", TOPIC,
                         "--start", start, "--n", n)


def wait_new_line(proc, pattern: str, *, after: int, timeout: float) -> str:
    """The first stderr line matching ``pattern`` among those after line ``after``."""
    import re

    def hit():
        return next((ln for ln in proc.stderr().splitlines()[after:] if re.search(pattern, ln)), None)

    return wait_until(hit, timeout, f"a new stderr line matching {pattern!r}", poll_s=0.05,
                      detail=lambda: proc.stderr()[-2000:])


def logged_times(path) -> np.ndarray:
    """Plant times in the recorder's log so far (it flushes its open chunk every second; no footer yet)."""
    if not path.exists():
        return np.zeros(0)
    try:
        return np.array([t for msg in iter_raw(path) for t in decode_samples(msg.data).t])
    except Exception:                                  # the writer is mid-chunk: read again on the next poll
        return np.zeros(0)


def runs(t: np.ndarray) -> list[tuple[int, int]]:
    """Contiguous runs ``(first, last)`` of integer times."""
    t = t.astype(int)
    cut = np.flatnonzero(np.diff(t) != 1)
    starts = np.r_[0, cut + 1]
    ends = np.r_[cut, len(t) - 1]
    return [(int(t[a]), int(t[b])) for a, b in zip(starts, ends)]


@pytest.fixture(scope="module")
def outage_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("faults")
    (tmp / "loops.toml").write_text(LOOPS)
    port = free_port()
    first_router = router(port)
    client = ["-m", "client", "-e", f"tcp/127.0.0.1:{port}"]
    rec = spawn(["cpa_stream.cli.main", "record", "--out", str(tmp / "log.mcap"), *client, "--json", "-",
                 "--duration", "600"])
    watch = spawn(["cpa_stream.cli.main", "watch", "--config", str(tmp / "loops.toml"), *client, "--no-results",
                   "--save", str(tmp / "w.rrd"), "--json", str(tmp / "w.json"), "--duration", "600"])
    procs = [first_router, rec, watch]
    try:
        rec.wait_for("cpa-stream record: recording", START_S)
        watch.wait_for("cpa-stream watch: watching", START_S)
        first = publisher(port, 0, 100_000)
        procs.append(first)
        first.wait_for("sent 400 ", START_S)
        seen = len(first.stderr().splitlines())
        first_router.kill()                             # fault 1: the router dies
        # the outage is real once the publisher has lost its subscribers (matching status False)
        wait_new_line(first, r"^sent \d+ False", after=seen, timeout=60)
        procs.append(router(port))
        back = wait_new_line(first, r"^sent \d+ True", after=len(first.stderr().splitlines()), timeout=120)
        first.wait_for(f"sent {int(back.split()[1]) + 600} ", 120)   # flowing again for a while
        first.kill()                                    # fault 2: the publisher dies (kill() waits for it)
        second = publisher(port, 100_000, 600)
        procs.append(second)
        second.wait_for("done", START_S)
        assert second.finish(60)[0] == 0
        # every put of the new publisher reached the router (its barrier); wait until the recorder has
        # written the last one, so SIGINT cuts nothing the router had already forwarded
        wait_until(lambda: 100_599 in logged_times(tmp / "log.mcap"), 120,
                   "the recorder's log to hold the second publisher's last sample (t = 100599)", poll_s=0.2,
                   detail=rec.stderr)
        for p in (rec, watch):
            p.popen.send_signal(signal.SIGINT)
        rec_out = rec.finish(120)
        watch_out = watch.finish(180)
    finally:
        for p in procs:
            p.kill()
    return tmp, rec_out, watch_out


@pytest.mark.slow
def test_the_recorder_reconnects_and_loses_nothing_delivered_while_connected(outage_run):
    tmp, (rc, out, err), _ = outage_run
    assert rc == 0, err
    stats = json.loads(out)
    signals, report = load_signals(tmp / "log.mcap")
    assert not report.stopped_early and report.malformed == 0
    t = signals[TOPIC].t
    assert stats["messages"] == len(t) and np.all(np.diff(t) > 0)          # no duplicates, in order
    segs = runs(t)
    # Everything before the router died.  "sent 400" is printed right after put(400); the
    # messages still in the router's socket buffers when it is SIGKILLed are lost with it
    # (CI once saw 399), so only those put well before the kill (>= 150 ms) must be there.
    assert segs[0][0] == 0 and segs[0][1] >= 350, segs
    assert segs[-1] == (100_000, 100_599)                                   # every message of the new publisher
    assert 2 <= len(segs) <= 3, segs                                        # one hole per outage, none inside a run
    assert segs[-2][1] - segs[-2][0] >= 500                                 # the first publisher came back through the new router


@pytest.mark.slow
def test_replaying_the_log_shows_each_outage_as_a_gap_event_of_exactly_the_missing_samples(outage_run):
    tmp, _, _ = outage_run
    t = load_signals(tmp / "log.mcap")[0][TOPIC].t
    segs = runs(t)
    events = []
    cfg = load_config(LOOPS.replace("[[loop]]", "max_skew_samples = 200000\n[[loop]]"))
    with Pipeline(cfg, assess=lambda y, **kw: None, on_result=lambda r: None, on_event=events.append,
                  mode="inline") as p:
        for msg in iter_raw(tmp / "log.mcap"):
            p.feed(msg.topic, msg.data)
        stats = p.stats()["loops"]["L"]
    holes = [b[0] - a[1] - 1 for a, b in zip(segs, segs[1:])]
    gap_counts = [e.data["counts"]["y"] for e in events if e.kind == "gap"]
    assert len(gap_counts) >= len(holes) >= 2 and sum(gap_counts) == sum(holes) == stats["gaps"]["y"]
    assert stats["samples_in"]["y"] == len(t) and stats["late"] == {} and stats["duplicates"] == {}


@pytest.mark.slow
def test_watch_reconnects_counts_the_outages_and_closes_a_valid_recording(outage_run):
    tmp, _, (rc, out, err) = outage_run
    assert rc == 0, err
    doc = json.loads((tmp / "w.json").read_text())
    loops = doc["stats"]["loops"]["L"]
    windows = doc["loops"][0]["windows"]
    assert windows and max(w["start_s"] for w in windows) >= 100_000        # assessing after both outages
    late = [w for w in windows if w.get("complete", True) and w["start_s"] >= 100_000]
    assert late and all((w.get("harris") or {}).get("xi") for w in late), late[:1]   # and they were assessed
    assert loops["gaps"]["y"] > 0 and doc["events"].get("gap", 0) + doc["events"].get("resync", 0) >= 1
    assert loops["late"] == {} and loops["duplicates"] == {}
    from test_files_damaged import rrd_verify

    v = rrd_verify(tmp / "w.rrd")
    assert v.returncode == 0, v.stdout + v.stderr


def test_assessment_falling_behind_never_loses_samples():
    """A slow assessment backs windows up; ingest never waits and never drops a sample."""
    cfg = load_config(LOOPS.replace('backlog = "keep_all"', 'backlog = "coalesce"\nmax_backlog = 2'))
    gate = threading.Event()
    done = []

    def slow(y, **kw):
        gate.wait(10)
        return float(np.var(y))

    n = 5000
    with Pipeline(cfg, assess=slow, on_result=done.append, on_event=lambda e: None) as p:
        t0 = time.monotonic()
        for i in range(0, n, 50):
            p.feed(TOPIC, (np.arange(i, i + 50, dtype=float), np.random.default_rng(i).standard_normal(50)))
        feed_s = time.monotonic() - t0
        mid = p.stats()
        gate.set()
    s = p.stats()
    assert feed_s < 5 and mid["max_queue_depth"] <= 3                       # ingest did not wait for assessments
    assert s["samples_in"] == n and s["loops"]["L"]["rows"] == n and s["loops"]["L"]["gaps"] == {}
    w = s["windows"]
    assert w["submitted"] == (n - 200) // 100 + 1 and w["assessed"] + w["skipped"] == w["submitted"]
    assert w["skipped"] > 0 and len(done) == w["assessed"]                  # coalesced windows are counted, not lost
