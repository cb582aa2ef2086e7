"""The scheduler never blocks submit on a slow assessment, coalesces with a report, and catches up."""
from __future__ import annotations

import threading

import pytest

from cpa_stream.errors import InvalidParameterError
from cpa_stream.stream.scheduler import AssessmentScheduler


class Gate:
    """A stand-in assessment that blocks until released (a 'slow' assess with no timing in the test)."""

    def __init__(self):
        self.started, self.release = threading.Event(), threading.Event()
        self.seen = []

    def __call__(self, job):
        self.seen.append(job)
        self.started.set()
        assert self.release.wait(10), "test gate never released"
        return job


def _run_with_timeout(fn, timeout=5.0):
    t = threading.Thread(target=fn)
    t.start()
    t.join(timeout)
    assert not t.is_alive(), "submit blocked on the worker"


def test_submit_never_waits_and_coalesces_to_newest_with_a_report():
    gate, results, events = Gate(), [], []
    sch = AssessmentScheduler(gate, results.append, on_event=events.append, max_backlog=3, key=lambda j: j)
    sch.submit("L1", 0)
    assert gate.started.wait(5)                              # worker is now stuck in job 0
    _run_with_timeout(lambda: [sch.submit("L1", j) for j in range(1, 11)])
    assert sch.skipped == 9 and sch.depth == 1
    assert [e["windows"] for e in events] == [[1, 2, 3], [4, 5, 6], [7, 8, 9]]
    assert all(e["kind"] == "coalesced" and e["loop"] == "L1" for e in events)
    gate.release.set()
    assert sch.flush(5)
    sch.close()
    assert results == [0, 10]                                # caught up on the newest window
    assert sch.submitted == 11 and sch.completed == 2 and sch.max_depth == 3


def test_keep_all_never_skips():
    gate, results = Gate(), []
    sch = AssessmentScheduler(gate, results.append, max_backlog=1, backlog="keep_all")
    sch.submit("L1", 0)
    assert gate.started.wait(5)
    _run_with_timeout(lambda: [sch.submit("L1", j) for j in range(1, 50)])
    gate.release.set()
    sch.close()
    assert results == list(range(50)) and sch.skipped == 0


def test_units_are_served_round_robin():
    gate, results = Gate(), []
    sch = AssessmentScheduler(gate, results.append, backlog="keep_all")
    sch.submit("A", "a0")
    assert gate.started.wait(5)
    for j in range(1, 4):
        sch.submit("A", f"a{j}")
    for j in range(3):
        sch.submit("B", f"b{j}")
    gate.release.set()
    sch.close()
    assert results == ["a0", "a1", "b0", "a2", "b1", "a3", "b2"]


def test_a_failing_job_is_reported_and_the_worker_goes_on():
    events, results = [], []

    def run(job):
        if job == 1:
            raise RuntimeError("boom")
        return job

    sch = AssessmentScheduler(run, results.append, on_event=events.append, key=lambda j: j)
    for j in range(3):
        sch.submit("L", j)
    sch.close()
    assert results == [0, 2] and sch.failed == 1
    assert events == [{"kind": "assess_error", "loop": "L", "window": 1, "message": "RuntimeError: boom"}]


def test_inline_mode_runs_in_submit():
    results = []
    sch = AssessmentScheduler(lambda j: threading.current_thread().name, results.append, mode="inline")
    sch.submit("L", 0)
    assert results == [threading.current_thread().name]


@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(backlog="drop"), r"backlog: expected 'coalesce' or 'keep_all', got 'drop'"),
        (dict(mode="process"), r"mode: expected 'thread' or 'inline', got 'process'"),
        (dict(max_backlog=0), r"max_backlog: expected an integer >= 1, got 0"),
    ],
)
def test_errors(kw, match):
    with pytest.raises(InvalidParameterError, match=match):
        AssessmentScheduler(lambda j: j, lambda r: None, **kw)


def test_submit_after_close_is_an_error():
    sch = AssessmentScheduler(lambda j: j, lambda r: None)
    sch.close()
    with pytest.raises(InvalidParameterError, match=r"submit: the scheduler is closed"):
        sch.submit("L", 1)
