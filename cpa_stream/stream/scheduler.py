"""Run window assessments off the ingest path, with an explicit back-pressure policy.

One scheduler for every case: ``workers`` dispatcher threads take jobs from
per-unit queues and run them in-thread (``executor="thread"``) or on a pool of
``workers`` spawned processes (``executor="process"``). Which one to choose and
why is measured in :mod:`cpa_stream.stream.workers`; in short, one thread
(the default) keeps ingest and assessment in one process with no pickling, and
processes give assessments their own interpreters when more than one core is
to be used. :meth:`AssessmentScheduler.submit` only appends to a deque under a
lock that no dispatcher holds while assessing, so ingest never waits for an
assessment.

Back-pressure: each unit (loop / group) has its own queue of pending windows.
When a unit has more than ``max_backlog`` windows waiting and the policy is
``"coalesce"``, all but the newest are dropped, counted in ``skipped`` and
reported through ``on_event`` (kind ``"coalesced"``, with the skipped window
indices): the live output stays current and the workers catch up. ``"keep_all"``
never drops (replay, batch). Samples are never dropped either way — only
assessments of windows are skipped, and each skip is reported. Units are served
round-robin, so one busy loop cannot starve the others.

Order: at most one window of a unit is in flight at a time, so each unit's
results leave in window order whatever ``workers`` is. ``watch`` relies on that
to resume after a restart from the last window published per loop.

With ``executor="process"`` each worker process is handed
:data:`WINDOWS_PER_PROCESS` windows (of different units) at a time: one
assessed, the next already queued in the pool, so a process starts its next
window the moment it finishes one. With one window each, a process waited idle
while its result crossed back and the next window crossed out, and in a busy
ingest process each of those steps first waits for the GIL
(docs/scaling.md, run 18).

A worker process that dies (killed, out of memory) breaks a
:class:`~concurrent.futures.ProcessPoolExecutor` for good. The jobs in flight at
that moment fail (``"assess_error"`` events); the scheduler then replaces the
pool once, counts it in ``pool_restarts`` and reports a ``"pool_restarted"``
event, and later windows are assessed on the new pool.

``mode="inline"`` runs each job inside :meth:`~AssessmentScheduler.submit` (tests,
batch tools that want the results in order on one thread).

Examples
--------
>>> done = []
>>> sch = AssessmentScheduler(lambda job: job * 2, on_result=done.append)
>>> for j in range(3):
...     sch.submit("L1", j)
>>> sch.close()
>>> done
[0, 2, 4]

Two dispatcher threads, one window of a loop in flight at a time:

>>> done = []
>>> sch = AssessmentScheduler(lambda job: job * 2, on_result=done.append, workers=2)
>>> for j in range(4):
...     sch.submit("L%d" % (j % 2), j)
>>> sch.close()
>>> sorted(done)
[0, 2, 4, 6]
"""
from __future__ import annotations

import concurrent.futures as cf
import logging
import multiprocessing as mp
import os
import threading
from collections import deque
from collections.abc import Callable
from concurrent.futures.process import BrokenProcessPool
from typing import Any, Literal

from cpa_stream.errors import InvalidParameterError
from cpa_stream.stream.workers import Executor, follow_parent, warm_worker

__all__ = ["AssessmentScheduler", "WINDOWS_PER_PROCESS"]

log = logging.getLogger(__name__)
WINDOWS_PER_PROCESS = 2  #: windows handed to each worker process at a time (``executor="process"``)


class AssessmentScheduler:
    """Dispatcher threads serving per-unit queues of jobs.

    Parameters
    ----------
    run : callable
        ``run(job) -> result``; exceptions are caught, reported as an
        ``"assess_error"`` event and counted in ``failed``. With
        ``executor="process"``, ``run`` and each job must be picklable (a
        module-level function or a :func:`functools.partial` of one).
    on_result : callable
        Called with each result, from a dispatcher thread (in this process).
    on_event : callable or None
        Called with ``dict(kind=..., loop=..., message=..., **data)``.
    max_backlog : int
        Pending windows per unit before coalescing.
    backlog : {"coalesce", "keep_all"}
    mode : {"thread", "inline"}
    key : callable or None
        ``key(job) -> window index`` for the coalescing report.
    limits : dict or None
        Per-unit ``(max_backlog, backlog)`` overriding the two arguments above.
    workers : int
        Dispatcher threads, or processes with ``executor="process"`` (then
        ``workers`` × :data:`WINDOWS_PER_PROCESS` jobs are in flight at a time), ``>= 1``.
    executor : {"thread", "process"}
        Where ``run`` executes: in the dispatcher thread, or on a pool of
        ``workers`` spawned processes, warmed up before the first job.

    Attributes
    ----------
    submitted, completed, failed, skipped : int
    max_depth : int
        Most windows ever waiting at once.
    dispatchers : int
        Dispatcher threads, each with at most one job in flight: ``workers``, or
        ``workers`` × :data:`WINDOWS_PER_PROCESS` with ``executor="process"`` (0 inline).
    pool_restarts : int
        Broken process pools replaced.
    worker_pids : list of int
        Process ids of the current pool's workers that ran a warm-up task
        (empty without a pool).
    """

    def __init__(self, run: Callable[[Any], Any], on_result: Callable[[Any], None], *,
                 on_event: Callable[[dict], None] | None = None, max_backlog: int = 4,
                 backlog: Literal["coalesce", "keep_all"] = "coalesce",
                 mode: Literal["thread", "inline"] = "thread", key: Callable[[Any], Any] | None = None,
                 limits: dict[str, tuple[int, str]] | None = None, workers: int = 1, executor: Executor = "thread"):
        _check(backlog, mode, max_backlog, workers, executor)
        self._run, self._on_result, self._on_event = run, on_result, on_event
        self.max_backlog, self.backlog, self.mode = int(max_backlog), backlog, mode
        self.workers, self.executor = workers, executor
        self.dispatchers = 0 if mode == "inline" else workers * (WINDOWS_PER_PROCESS if executor == "process" else 1)
        self._key = key or (lambda job: None)
        self._limits = dict(limits or {})
        self._queues: dict[str, deque] = {}
        self._waiting = 0                          # jobs in all queues (depth without a sum over every unit)
        self._order: deque[str] = deque()          # round-robin of units with work
        self._listed: set[str] = set()             # the units in _order (a deque's `in` walks it)
        self._inflight: set[str] = set()           # units with a job being assessed (one each at most)
        self._cv = threading.Condition()
        self._count_lock = threading.Lock()       # counters change on several dispatchers at once
        self._pool_lock = threading.Lock()
        self._closed = False
        self._pool_shut = False                   # set once close() shuts the pool: never start another
        self.submitted = self.completed = self.failed = self.skipped = 0
        self.max_depth = self.pool_restarts = 0
        self.worker_pids: list[int] = []
        self._pool = self._new_pool() if executor == "process" else None
        self._threads: list[threading.Thread] = []
        if mode == "thread":
            self._threads = [threading.Thread(target=self._loop, name="cpa-assess" + (f"-{i}" if i else ""),
                                              daemon=True) for i in range(self.dispatchers)]
            for t in self._threads:
                t.start()

    # ------------------------------------------------------------ ingest side
    def submit(self, unit: str, job: Any) -> None:
        """Queue a job; never waits for an assessment (except in ``inline`` mode)."""
        if self._closed:
            raise InvalidParameterError("submit: the scheduler is closed")
        self.submitted += 1
        if self.mode == "inline":
            self._execute(unit, job)
            return
        skipped = []
        with self._cv:
            q = self._queues.setdefault(unit, deque())
            q.append(job)
            self._waiting += 1
            bound, policy = self._limits.get(unit, (self.max_backlog, self.backlog))
            if policy == "coalesce" and len(q) > bound:
                while len(q) > 1:
                    skipped.append(self._key(q.popleft()))
                self.skipped += len(skipped)
                self._waiting -= len(skipped)
            if unit not in self._listed:
                self._order.append(unit)
                self._listed.add(unit)
            self.max_depth = max(self.max_depth, self._waiting)
            self._cv.notify_all()             # flush() waits on the same condition
        if skipped:
            self._event({"kind": "coalesced", "loop": unit, "count": len(skipped), "windows": skipped,
                         "message": f"assessment behind: {len(skipped)} pending window(s) of {unit!r} "
                                    f"skipped, assessing the newest"})

    def set_limit(self, unit: str, limit: tuple[int, str]) -> None:
        """The backlog bound and policy of a unit added after start."""
        with self._cv:
            self._limits[unit] = limit

    def discard(self, unit: str) -> int:
        """Drop the windows of ``unit`` still waiting (a unit given away); returns how many. One in flight finishes."""
        with self._cv:
            q = self._queues.pop(unit, None)
            self._waiting -= len(q) if q else 0
            self._limits.pop(unit, None)
            if unit in self._listed:
                self._order.remove(unit)
                self._listed.discard(unit)
            return len(q) if q else 0

    @property
    def depth(self) -> int:
        """Windows waiting (not counting those being assessed)."""
        return self._waiting

    @property
    def in_flight(self) -> int:
        """Jobs being assessed right now, or handed to a worker process and queued there."""
        return len(self._inflight)

    # ------------------------------------------------------------ dispatch side
    def _next(self) -> tuple[str, Any] | None:
        """Round-robin over units with work that have no window in flight (keeps per-unit order)."""
        for _ in range(len(self._order)):
            unit = self._order.popleft()
            q = self._queues[unit]
            if not q:
                self._listed.discard(unit)
                continue
            if unit in self._inflight:
                self._order.append(unit)
                continue
            job = q.popleft()
            self._waiting -= 1
            if q:
                self._order.append(unit)
            else:
                self._listed.discard(unit)
            return unit, job
        return None

    def _loop(self) -> None:
        while True:
            with self._cv:
                while (item := self._next()) is None:
                    if self._closed and not self.depth:      # closed and drained
                        self._cv.notify_all()
                        return
                    self._cv.wait()
                self._inflight.add(item[0])
            try:
                self._execute(*item)
            finally:
                with self._cv:
                    self._inflight.discard(item[0])
                    self._cv.notify_all()

    def _execute(self, unit: str, job: Any) -> None:
        try:
            result = self._call(job)
        except Exception as exc:  # a bad window (or a dead worker process) must not stop the others
            with self._count_lock:
                self.failed += 1
            log.exception("assessment of %s failed", unit)
            self._event({"kind": "assess_error", "loop": unit, "window": self._key(job),
                         "message": f"{type(exc).__name__}: {exc}"})
            return
        with self._count_lock:
            self.completed += 1
        try:
            self._on_result(result)
        except Exception:
            log.exception("on_result callback raised")

    def _call(self, job: Any) -> Any:
        if self._pool is None:
            return self._run(job)
        with self._pool_lock:            # waits while a broken pool is being replaced
            pool = self._pool
        try:
            return pool.submit(self._run, job).result()
        except BrokenProcessPool:
            self._replace_pool(pool)
            raise

    # ------------------------------------------------------------ the process pool
    def _new_pool(self) -> cf.ProcessPoolExecutor:
        # BLAS threads per worker: one, or P workers' thread pools oversubscribe the cores; read by numpy at import
        os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
        pool = cf.ProcessPoolExecutor(self.workers, mp_context=mp.get_context("spawn"),
                                      initializer=follow_parent, initargs=(os.getpid(),))
        self.worker_pids = sorted(set(pool.map(warm_worker, range(4 * self.workers))))
        return pool

    def _replace_pool(self, broken: cf.ProcessPoolExecutor) -> None:
        """Replace ``broken`` once, however many dispatchers saw it break."""
        with self._pool_lock:
            if self._pool is not broken or self._pool_shut:   # replaced already, or shutting down
                return
            broken.shutdown(wait=False, cancel_futures=True)
            self._pool = self._new_pool()
            with self._count_lock:
                self.pool_restarts += 1
        self._event({"kind": "pool_restarted", "loop": None, "count": self.pool_restarts,
                     "worker_pids": list(self.worker_pids),
                     "message": f"a worker process died and broke the pool; started a new one "
                                f"(restart {self.pool_restarts}, workers {self.worker_pids})"})

    def _event(self, ev: dict) -> None:
        log.info("%s", ev["message"])
        if self._on_event is not None:
            try:
                self._on_event(ev)
            except Exception:
                log.exception("on_event callback raised")

    # ------------------------------------------------------------ lifecycle
    def flush(self, timeout: float | None = None) -> bool:
        """Wait until every queued job is done; False if ``timeout`` passed first."""
        with self._cv:
            return self._cv.wait_for(lambda: not self._inflight and not self.depth, timeout=timeout)

    def close(self, timeout: float | None = None) -> None:
        """Finish the queued jobs, then stop the dispatchers and the process pool."""
        with self._cv:
            self._closed = True
            self._cv.notify_all()
        for t in self._threads:
            t.join(timeout)
        with self._pool_lock:
            self._pool_shut = True
            if self._pool is not None:
                self._pool.shutdown(wait=True, cancel_futures=True)


def _check(backlog: str, mode: str, max_backlog: int, workers: int, executor: str) -> None:
    if backlog not in ("coalesce", "keep_all"):
        raise InvalidParameterError(f"backlog: expected 'coalesce' or 'keep_all', got {backlog!r}")
    if mode not in ("thread", "inline"):
        raise InvalidParameterError(f"mode: expected 'thread' or 'inline', got {mode!r}")
    if max_backlog < 1:
        raise InvalidParameterError(f"max_backlog: expected an integer >= 1, got {max_backlog!r}")
    if not isinstance(workers, int) or isinstance(workers, bool) or workers < 1:
        raise InvalidParameterError(f"workers: expected an integer >= 1, got {workers!r}")
    if executor not in ("thread", "process"):
        raise InvalidParameterError(f"executor: expected 'thread' or 'process', got {executor!r}")
    if mode == "inline" and (workers != 1 or executor != "thread"):
        raise InvalidParameterError(f"mode: 'inline' runs each job in submit() on the calling thread, so it needs "
                                    f"workers=1 and executor='thread', got workers={workers!r}, "
                                    f"executor={executor!r}")
