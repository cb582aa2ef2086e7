"""Where assessments run: the ``executor`` choice of :class:`~cpa_stream.stream.scheduler.AssessmentScheduler`.

``Pipeline(config, workers=P, executor="process")`` (``watch --workers P``)
assesses ``P`` windows at a time on spawned worker processes; the default,
``workers=1, executor="thread"``, is one assessment thread in this process.

Why worker *processes* for more than one core: much of an assessment holds the
GIL (order search, interval methods, stationarity tests), so threads gain little
and starve the ingest path, which is pure GIL work; processes put ingest and
assessments on separate interpreters, at the cost of one small pickle per window
(docs/performance-notes.md#worker-processes). The ``assess`` callable must
then be picklable (a module-level function;
:func:`~cpa_stream.stream.jobs.default_assess` is).
``executor="thread"`` keeps everything in-process (tests with closures; one
thread, where the big ``(B, N)`` numpy calls release the GIL while ingest runs).

Examples
--------
>>> default_workers() >= 1
True
"""
from __future__ import annotations

import os
import threading
from typing import Literal

__all__ = ["Executor", "default_workers", "follow_parent", "warm_worker"]

#: how often a worker process looks whether the process that started it still lives
PARENT_POLL_S = 1.0

Executor = Literal["thread", "process"]


def default_workers() -> int:
    """Cores this process may use (``os.sched_getaffinity``), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover (not Linux)
        return max(1, os.cpu_count() or 1)


def follow_parent(parent_pid: int) -> None:
    """Initializer of a worker process: leave when ``parent_pid`` is gone.

    A SIGKILLed ``watch`` cannot shut its pool down, and its idle workers, blocked on a
    queue the dead parent's feeder thread never closes, stayed behind (reparented) for
    good. A daemon thread compares ``os.getppid()`` with the parent every
    :data:`PARENT_POLL_S` seconds and ends the process when the parent has changed.
    """
    def watch() -> None:
        stop = threading.Event()
        while not stop.wait(PARENT_POLL_S):
            if os.getppid() != parent_pid:
                os._exit(0)

    threading.Thread(target=watch, name="cpa-follow-parent", daemon=True).start()


def warm_worker(_: int = 0) -> int:
    """Start-up work of a worker process: import the assessment code and load the compiled
    replicate and ARMA-refit kernels (numba's on-disk cache; seconds when they must compile) before
    the first window (``model = "auto"`` runs the ARMA kernel on every window)."""
    from cpa_stream.assess import assessment  # noqa: F401
    from cpa_stream.assess.replicates import warm_up
    from cpa_stream.models.arma_css import warm_up as warm_up_arma

    warm_up()
    warm_up_arma()

    return os.getpid()
