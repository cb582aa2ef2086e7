"""Parallel window assessment: the scheduler's policy, ``workers`` assessments at a time.

:class:`PoolScheduler` is an :class:`~cpa_stream.pipeline.scheduler.AssessmentScheduler`
(same per-loop queues, round-robin, coalescing back-pressure, counters, events)
whose jobs run ``workers`` at a time, and :class:`ParallelPipeline` is a
:class:`~cpa_stream.pipeline.engine.Pipeline` that uses it.

Why worker *processes* by default (measured, see ``docs/scaling.md`` and
``benchmarks/plant_scale.py --executors``): an assessment at N = 1000, B = 500
with AIC order selection spends a large share of its time in Python-level
bookkeeping and small-array numpy calls that hold the GIL (order search, interval
methods, stationarity tests); two threads gained far less than the second core
could give, and every GIL-held millisecond of assessment is a millisecond the
ingest path (JSON decoding and alignment of ~10 000 samples/s, which is pure
GIL work) waits. Processes put ingest and assessments on separate interpreters.
Their cost is small and bounded: a window crosses as one pickle (~9 kB for
N = 1000: the arrays, the loop's frozen config, the incremental AR point
estimate), a result comes back as ~1.3 kB, a round trip costs tens of
microseconds against tens of milliseconds of work. The ``assess`` callable must
then be picklable (a module-level function; :func:`~cpa_stream.pipeline.jobs.default_assess` is).
``executor="thread"`` keeps everything in-process (tests with closures).

Order: at most one window of a loop is in flight at a time, so each loop's
results leave in window order even with several workers. ``watch`` relies on
that to resume after a restart from the last window published per loop.

Examples
--------
>>> done = []
>>> sch = PoolScheduler(lambda job: job * 2, on_result=done.append, workers=2, executor="thread")
>>> for j in range(4):
...     sch.submit("L%d" % (j % 2), j)
>>> sch.close()
>>> sorted(done)
[0, 2, 4, 6]
"""
from __future__ import annotations

import concurrent.futures as cf
import functools
import logging
import multiprocessing as mp
import os
import threading
from collections.abc import Callable
from typing import Any, Literal

from ..config import PipelineConfig
from ..errors import InvalidParameterError
from .engine import Pipeline
from .jobs import run_window
from .scheduler import AssessmentScheduler

__all__ = ["PoolScheduler", "ParallelPipeline", "Executor", "default_workers"]

log = logging.getLogger(__name__)
Executor = Literal["process", "thread"]


def default_workers() -> int:
    """Cores this process may use (``os.sched_getaffinity``), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover (not Linux)
        return max(1, os.cpu_count() or 1)


def _warm(_: int = 0) -> int:
    """Start-up work of a worker process: import the assessment code once, before the first window."""
    from .. import assessment  # noqa: F401

    return os.getpid()


class PoolScheduler(AssessmentScheduler):
    """An :class:`AssessmentScheduler` running up to ``workers`` jobs at once.

    Parameters
    ----------
    run, on_result, on_event, max_backlog, backlog, key, limits
        As for :class:`AssessmentScheduler`. With ``executor="process"``, ``run``
        and each job must be picklable; ``on_result`` runs in this process.
    workers : int
        Assessments in flight at a time (processes or threads), ``>= 1``.
    executor : {"process", "thread"}
        Where ``run`` executes (module docstring).
    """

    def __init__(self, run: Callable[[Any], Any], on_result: Callable[[Any], None], *, workers: int = 2,
                 executor: Executor = "process", **kwargs: Any):
        if not isinstance(workers, int) or workers < 1:
            raise InvalidParameterError(f"workers: expected an integer >= 1, got {workers!r}")
        if executor not in ("process", "thread"):
            raise InvalidParameterError(f"executor: expected 'process' or 'thread', got {executor!r}")
        if kwargs.get("mode", "thread") != "thread":
            raise InvalidParameterError(f"mode: PoolScheduler runs jobs on its workers, expected 'thread', "
                                        f"got {kwargs['mode']!r}")
        # set before the base class starts its dispatcher thread (which runs our _loop)
        self.workers, self.executor = workers, executor
        self._inflight: set[str] = set()
        self._running = 0
        self._count_lock = threading.Lock()
        self._pool: cf.ProcessPoolExecutor | None = None
        if executor == "process":
            # BLAS threads per worker: one (STACK-NOTES); read by numpy at import in the child
            os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
            self._pool = cf.ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"))
            self.worker_pids = sorted(set(self._pool.map(_warm, range(4 * workers))))
        super().__init__(run, on_result, **kwargs)
        self._dispatchers = [self._thread] + [
            threading.Thread(target=self._loop, name=f"cpa-assess-{i}", daemon=True) for i in range(1, workers)]
        for t in self._dispatchers[1:]:
            t.start()

    # ------------------------------------------------------------ dispatch
    def _next(self) -> tuple[str, Any] | None:
        """Round-robin over units with work that have no window in flight (keeps per-loop order)."""
        for _ in range(len(self._order)):
            unit = self._order.popleft()
            q = self._queues[unit]
            if not q:
                continue
            if unit in self._inflight:
                self._order.append(unit)
                continue
            job = q.popleft()
            if q:
                self._order.append(unit)
            return unit, job
        return None

    def _loop(self) -> None:
        while True:
            with self._cv:
                while (item := self._next()) is None:
                    if self._closed and not self.depth:
                        self._cv.notify_all()
                        return
                    self._cv.wait()
                self._inflight.add(item[0])
                self._running += 1
            try:
                self._execute(*item)
            finally:
                with self._cv:
                    self._inflight.discard(item[0])
                    self._running -= 1
                    self._cv.notify_all()

    def _execute(self, unit: str, job: Any) -> None:
        try:
            result = self._pool.submit(self._run, job).result() if self._pool is not None else self._run(job)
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

    @property
    def in_flight(self) -> int:
        """Jobs being assessed right now."""
        return self._running

    # ------------------------------------------------------------ lifecycle
    def flush(self, timeout: float | None = None) -> bool:
        with self._cv:
            return self._cv.wait_for(lambda: not self._running and not self.depth, timeout=timeout)

    def close(self, timeout: float | None = None) -> None:
        with self._cv:
            self._closed = True
            self._cv.notify_all()
        for t in self._dispatchers:
            t.join(timeout)
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)


class ParallelPipeline(Pipeline):
    """A :class:`Pipeline` whose assessments run on a :class:`PoolScheduler`.

    Parameters
    ----------
    config, assess, on_result, on_event
        As for :class:`Pipeline`.
    workers : int
        Assessments in parallel (default: the cores this process may use).
    executor : {"process", "thread"}

    Examples
    --------
    >>> import numpy as np
    >>> from cpa_stream.config import load_config
    >>> cfg = load_config('[defaults]\\nwindow = 200\\nhop = 100\\nstationarity = "off"\\n'
    ...                   '[[loop]]\\nname = "L1"\\nts_s = 1.0\\ndelay_samples = 2\\ny = "plant/a/L1/y"\\n')
    >>> seen = []
    >>> with ParallelPipeline(cfg, assess=lambda y, **kw: float(np.var(y)), on_result=seen.append,
    ...                       workers=2, executor="thread") as p:
    ...     p.feed("plant/a/L1/y", (np.arange(500.0), np.random.default_rng(0).standard_normal(500)))
    >>> [r.window for r in seen]
    [0, 1, 2, 3]
    """

    def __init__(self, config: PipelineConfig, *, workers: int | None = None, executor: Executor = "process",
                 **kwargs: Any):
        if kwargs.get("mode", "thread") != "thread":
            raise InvalidParameterError(f"mode: ParallelPipeline assesses on its workers, expected 'thread', "
                                        f"got {kwargs['mode']!r}")
        super().__init__(config, **kwargs)
        self._scheduler.close()          # the base class's single worker: replaced, it never ran a job
        d = config.defaults
        self._scheduler = PoolScheduler(
            functools.partial(run_window, assess=self._assess), self._on_result, on_event=self._scheduler_event,
            max_backlog=d.max_backlog, backlog=d.backlog, key=_window_of,
            limits={u.name: (u.max_backlog, u.backlog) for u in config.units},
            workers=default_workers() if workers is None else workers, executor=executor)

    def stats(self) -> dict[str, Any]:
        out = super().stats()
        out["in_flight"] = self._scheduler.in_flight
        out["workers"] = {"count": self._scheduler.workers, "executor": self._scheduler.executor}
        return out


def _window_of(job) -> int:
    return job.window
