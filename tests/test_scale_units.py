"""Sharding, the scheduler with several workers (threads, processes), resume bookkeeping and status states,
without a bus."""
from __future__ import annotations

import os
import signal
import threading
import time

import numpy as np
import pytest
from helpers_pool import slow_identity

from cpa_stream.bus.history import parse_time_range, time_range
from cpa_stream.bus.worker import (
    ResumeGuard,
    ResumeLog,
    TrimmingSink,
    resume_starts,
)
from cpa_stream.cli.main import main
from cpa_stream.cli.status import loop_states
from cpa_stream.config import load_config
from cpa_stream.errors import InvalidParameterError
from cpa_stream.payload import encode_samples
from cpa_stream.stream import Pipeline
from cpa_stream.stream.scheduler import WINDOWS_PER_PROCESS, AssessmentScheduler
from cpa_stream.stream.sharding import (
    ALL,
    Shard,
    parse_shard,
    select_config,
    shard_of,
)

# ---------------------------------------------------------------- sharding


def test_shard_of_is_pinned_so_every_worker_and_release_agrees():
    # values fixed when the scheme was chosen: a change here moves loops between running workers
    assert [shard_of(f"L{i}", 3) for i in range(9)] == [1, 2, 1, 2, 2, 2, 2, 0, 2]
    assert shard_of("FIC101", 7) == shard_of("FIC101", 7)
    assert shard_of("FIC101", 1) == 0


@pytest.mark.parametrize("count", [2, 3, 8])
def test_shards_partition_and_balance_10000_loops(count):
    names = [f"plant/area{i % 17}/TIC{i:05d}" for i in range(10_000)]
    parts = [Shard(k, count).select(names) for k in range(count)]
    assert sorted(sum(parts, [])) == sorted(names)                   # each loop in exactly one shard
    mean = len(names) / count
    sd = (mean * (1 - 1 / count)) ** 0.5                             # binomial spread of a fair hash
    assert all(abs(len(p) - mean) < 4 * sd for p in parts), [len(p) for p in parts]


def test_adding_a_loop_moves_no_other_loop():
    names = [f"L{i}" for i in range(500)]
    before = {n: shard_of(n, 4) for n in names}
    after = {n: shard_of(n, 4) for n in [*names, "NEW1", "NEW2"]}
    assert all(after[n] == s for n, s in before.items())


def test_parse_shard_and_str_round_trip():
    assert parse_shard(" 3 / 4 ") == Shard(2, 4) and str(Shard(2, 4)) == "3/4"
    assert parse_shard("1/1") == ALL and ALL.owns("anything")


@pytest.mark.parametrize("text, match", [
    ("0/3", r"--shard: expected 1 <= K <= N, got K=0, N=3"),
    ("4/3", r"--shard: expected 1 <= K <= N, got K=4, N=3"),
    ("2", r"--shard: expected K/N with integers 1 <= K <= N \(e\.g\. 2/3\), got '2'"),
    ("a/b", r"--shard: expected K/N .* got 'a/b'"),
])
def test_parse_shard_errors(text, match):
    with pytest.raises(InvalidParameterError, match=match):
        parse_shard(text)


def test_shard_and_shard_of_errors():
    with pytest.raises(InvalidParameterError, match=r"shard index: expected 0 <= index < 2, got 2"):
        Shard(2, 2)
    with pytest.raises(InvalidParameterError, match=r"shard count: expected an integer >= 1, got 0"):
        Shard(0, 0)
    with pytest.raises(InvalidParameterError, match=r"count: expected an integer number of shards >= 1, got 0"):
        shard_of("L1", 0)


CFG = load_config("[defaults]\nwindow = 60\nhop = 20\nreps = 49\nmax_order = 3\nstationarity = \"off\"\n"
                  "backlog = \"keep_all\"\nmethods = [\"percentile\"]\n"
                  + "".join(f'[[loop]]\nname = "L{i}"\nts_s = 1.0\nt0_s = 10.0\ndelay_samples = 2\n'
                            f'y = "plant/a/L{i}/y"\n' for i in range(6)))


def test_select_config_keeps_the_owned_loops_in_order():
    parts = [select_config(CFG, Shard(k, 3)) for k in range(3)]
    assert sorted(u.name for p in parts for u in p.loops) == [u.name for u in CFG.loops]
    for p in parts:
        assert [u.name for u in p.loops] == [u.name for u in CFG.loops if u.name in {v.name for v in p.loops}]


# ---------------------------------------------------------------- parallel scheduler


def test_pool_scheduler_keeps_per_loop_order_and_runs_in_parallel():
    active, peak, lock = [0], [0], threading.Lock()

    def slow(job):
        with lock:
            active[0] += 1
            peak[0] = max(peak[0], active[0])
        time.sleep(0.01)
        with lock:
            active[0] -= 1
        return job

    done = []
    sch = AssessmentScheduler(slow, done.append, workers=3, executor="thread", backlog="keep_all")
    for w in range(10):
        for loop in ("A", "B", "C"):
            sch.submit(loop, (loop, w))
    assert sch.flush(30)
    sch.close()
    assert sch.completed == 30 and peak[0] >= 2                        # really concurrent
    for loop in ("A", "B", "C"):
        assert [w for lp, w in done if lp == loop] == list(range(10))  # one window of a loop in flight at a time


def test_pool_scheduler_counts_failures_and_still_coalesces():
    events, done = [], []

    def run(job):
        if job == 3:
            raise ValueError("boom")
        time.sleep(0.02)
        return job

    sch = AssessmentScheduler(run, done.append, on_event=events.append, workers=2, executor="thread", max_backlog=2,
                              key=lambda j: j)
    for j in range(20):
        sch.submit("A", j)
    sch.close()
    assert sch.completed + sch.failed + sch.skipped == 20 and sch.skipped > 0
    assert {e["kind"] for e in events} <= {"coalesced", "assess_error"} and "coalesced" in {e["kind"] for e in events}


@pytest.mark.parametrize("kwargs, match", [
    (dict(workers=0), r"workers: expected an integer >= 1, got 0"),
    (dict(workers=1.5), r"workers: expected an integer >= 1, got 1.5"),
    (dict(executor="gpu"), r"executor: expected 'thread' or 'process', got 'gpu'"),
    (dict(mode="inline", workers=2), r"mode: 'inline' runs each job in submit\(\) on the calling thread, so it "
                                     r"needs workers=1 and executor='thread', got workers=2, executor='thread'"),
    (dict(mode="inline", executor="process"), r"mode: 'inline' .* got workers=1, executor='process'"),
])
def test_scheduler_worker_errors(kwargs, match):
    with pytest.raises(InvalidParameterError, match=match):
        AssessmentScheduler(lambda j: j, lambda r: None, **kwargs)


def test_pipeline_passes_its_worker_options_to_the_scheduler():
    with pytest.raises(InvalidParameterError, match=r"mode: 'inline' runs each job in submit\(\)"):
        Pipeline(CFG, mode="inline", workers=2)
    with Pipeline(CFG, workers=3) as p:
        assert p.stats()["workers"] == {"count": 3, "executor": "thread", "pool_restarts": 0}


def test_three_assessment_threads_give_the_inline_results_in_each_loops_window_order():
    def assess(y, *, seed, **_kw):
        time.sleep(0.002)                                      # let the threads interleave
        return float(np.var(y)), seed

    y = {i: np.random.default_rng(i).standard_normal(200) for i in range(6)}
    out = {}
    for name, kw in (("inline", dict(mode="inline")), ("threads", dict(workers=3))):
        got = []
        with Pipeline(CFG, assess=assess, on_result=got.append, **kw) as p:
            for s in range(0, 200, 50):
                for i in range(6):
                    p.feed(f"plant/a/L{i}/y", (10.0 + np.arange(s, s + 50.0), y[i][s:s + 50]))
        out[name] = got
    for i in range(6):
        per_loop = {name: [(r.window, r.assessment) for r in got if r.loop == f"L{i}"] for name, got in out.items()}
        assert per_loop["threads"] == per_loop["inline"] and [w for w, _ in per_loop["inline"]] == list(range(8))


@pytest.mark.slow
def test_process_pool_gives_the_same_windows_as_the_single_thread():
    y = {i: np.random.default_rng(i).standard_normal(200) for i in range(3)}
    out = {}
    for name, make in (("one", lambda cb: Pipeline(CFG, on_result=cb)),
                       ("pool", lambda cb: Pipeline(CFG, on_result=cb, workers=2, executor="process"))):
        got = []
        with make(got.append) as p:
            for i in range(3):
                p.feed(f"plant/a/L{i}/y", (10.0 + np.arange(200.0), y[i]))
        assert all(r.error is None for r in got), got[0].error
        out[name] = {(r.loop, r.window): r.assessment.to_dict() for r in got}
    assert len(out["one"]) == 3 * 8 and out["one"] == out["pool"]


@pytest.mark.slow
def test_a_killed_worker_process_is_replaced_once_and_later_windows_are_still_assessed():
    events, done = [], []
    sch = AssessmentScheduler(slow_identity, done.append, on_event=events.append, workers=2, executor="process",
                              backlog="keep_all", key=lambda job: job[1])
    first_pids = list(sch.worker_pids)
    assert sch.dispatchers == 2 * WINDOWS_PER_PROCESS      # each process has its next window queued beside it
    for w in range(12):
        for loop in ("A", "B"):
            sch.submit(loop, (loop, w))
    deadline = time.monotonic() + 60
    while len(done) < 4 and time.monotonic() < deadline:
        time.sleep(0.01)
    os.kill(first_pids[0], signal.SIGKILL)                 # mid-run: 20 windows still to go
    assert sch.flush(120)
    sch.close()
    kinds = [e["kind"] for e in events]
    assert sch.pool_restarts == 1 and kinds.count("pool_restarted") == 1    # one pool broke, replaced once
    assert 1 <= sch.failed <= 2 and kinds.count("assess_error") == sch.failed  # only the jobs in flight were lost
    assert all("BrokenProcessPool" in e["message"] for e in events if e["kind"] == "assess_error")
    assert sch.completed + sch.failed == 24 and first_pids[0] not in sch.worker_pids
    for loop in ("A", "B"):
        got = [w for lp, w in done if lp == loop]
        assert got == sorted(got) and got[-1] == 11 and len(got) >= 10, (loop, got)  # later windows assessed


# ---------------------------------------------------------------- resume bookkeeping


def test_resume_log_survives_a_torn_last_line(tmp_path):
    path = tmp_path / "w.state"
    with ResumeLog(path) as st:
        for w in range(5):
            st.record("L1", w)
        st.record("L2", 2)
    with open(path, "a") as fh:
        fh.write("L1\t7\nL2\t")      # a whole line, then one cut after the tab
    log = ResumeLog(path)
    assert log.load() == {"L1": 7, "L2": 2} and log.torn_lines == 1


def test_resume_starts_need_an_anchor():
    cfg = load_config('[defaults]\nwindow = 60\nhop = 20\n[[loop]]\nname = "A"\nts_s = 0.5\nt0_s = 100.0\n'
                      'delay_samples = 1\ny = "p/A/y"\n[[loop]]\nname = "B"\nts_s = 1.0\ndelay_samples = 1\n'
                      'y = "p/B/y"\n')
    starts, no_anchor = resume_starts(cfg, {"A": 4, "B": 7})
    assert starts == {"p/A/y": 100.0 + 5 * 20 * 0.5} and no_anchor == ["B"]


def test_trimming_sink_drops_only_what_history_delivered():
    got = []
    sink = TrimmingSink(lambda topic, data, ns: got.append((topic, data)), {"p/A/y": 5.0})
    sink("p/A/y", encode_samples([3.0, 4.0, 5.0], [1.0, 2.0, 3.0]), 0)      # all seen: dropped
    sink("p/A/y", encode_samples([5.0, 6.0], [3.0, 4.0]), 0)                # 5 seen, 6 new
    sink("p/A/y", encode_samples([7.0], [5.0]), 0)                          # past the cut: raw bytes
    sink("p/B/y", b"raw", 0)
    assert sink.trimmed == 4
    assert got[0][1].t.tolist() == [6.0] and got[1] == ("p/A/y", encode_samples([7.0], [5.0]))
    assert got[2] == ("p/B/y", b"raw") and "p/A/y" not in sink.cut


def test_resume_guard_never_republishes():
    class Bus:
        published = []

        def publish_record(self, rec):
            self.published.append(rec["window"])
            return [str(rec["window"])]

    g = ResumeGuard(Bus(), {"L1": 3})
    for w in range(2, 6):
        g.publish_record({"loop": "L1", "window": w})
    g.publish_record({"loop": "L2", "window": 0})
    assert g.bus.published == [4, 5, 0] and g.suppressed == 2 and g.published == [4, 5, 0]


def test_time_range_round_trips_and_rejects_garbage():
    assert parse_time_range(time_range(0.1 + 0.2, 7.0)) == (0.1 + 0.2, 7.0)
    assert parse_time_range("[..3]") == (float("-inf"), 3.0)
    with pytest.raises(InvalidParameterError, match=r"_time: expected \[start_s\.\.end_s\] in plant seconds, got 'x'"):
        parse_time_range("x")
    with pytest.raises(InvalidParameterError, match=r"_time: expected .* got '\[nan\.\.\]'"):
        parse_time_range("[nan..]")


# ---------------------------------------------------------------- status states


def test_status_states():
    def loop(w, pub, state="ok"):
        return {"window": w, "end_s": 1.0, "published_s": pub, "state": state, "hop_s": 10.0}

    docs = {"w1": {"worker": "w1", "shard": "1/2", "loops": {"OK": loop(3, 95.0), "OLD": loop(3, 50.0),
                                                             "NEW": loop(None, None), "ERR": loop(2, 99.0, "error"),
                                                             "TWICE": loop(1, 99.0)}},
            "w2": {"worker": "w2", "shard": "2/2", "loops": {"TWICE": loop(2, 99.0)}}}
    rows = {r["loop"]: r for r in loop_states(docs, ["OK", "NOBODY"], now_s=100.0, stale_hops=3)}
    assert {k: r["state"] for k, r in rows.items()} == {
        "OK": "ok", "OLD": "stale", "NEW": "waiting", "ERR": "error", "TWICE": "duplicated", "NOBODY": "unassessed"}
    assert rows["TWICE"]["worker"] == "w1,w2" and rows["TWICE"]["window"] == 2
    assert rows["OK"]["age_s"] == 5.0 and list(rows)[:2] == ["OK", "NOBODY"]


# ---------------------------------------------------------------- command-line errors (exit 2, reason on stderr)


@pytest.mark.parametrize("argv, match", [
    (["watch", "--key", "p/**", "--ts", "1", "--delay", "1", "--shard", "5/3"], "--shard: expected 1 <= K <= N"),
    (["watch", "--key", "p/**", "--ts", "1", "--delay", "1", "--workers", "0"],
     "--workers: expected an integer >= 1, got 0"),
    (["watch", "--key", "p/**", "--ts", "1", "--delay", "1", "--worker-id", "a/b"],
     "--worker-id: expected one key chunk"),
    (["status", "--timeout", "0"], r"--timeout: expected seconds > 0, got 0.0"),
    (["status", "--stale-hops", "-1"], r"--stale-hops: expected a number of hops > 0, got -1.0"),
])
def test_cli_errors(argv, match, capsys):
    assert main(argv) == 2
    assert match in capsys.readouterr().err
