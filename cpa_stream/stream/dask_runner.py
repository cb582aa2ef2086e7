"""Batch work on a Dask cluster: a :class:`~cpa_stream.tasks.TaskMap` whose tasks run on ``distributed`` workers.

``validate panel`` / ``validate coverage`` and a replay of an archive hand their
keyed tasks (:mod:`cpa_stream.tasks`) to a task map. :func:`open_task_map` gives
the map a command asked for:

* neither a scheduler nor more than one worker: :func:`~cpa_stream.tasks.serial_map`
  (this process, in order: the behaviour without Dask);
* ``scheduler="tcp://host:8786"``: a :class:`distributed.Client` of that running
  cluster (``dask scheduler`` / ``dask worker``, docs/scaling.md#batch-work-on-a-dask-cluster);
* ``workers=N > 1``: a :class:`distributed.LocalCluster` of ``N`` worker
  processes, one thread each, everything bound to 127.0.0.1 on free ports.

Why the results equal the serial run's: every seed comes from a task's key
(window, cell or loop identity), and :class:`DaskTaskMap` files each result
under its key through :class:`~cpa_stream.tasks.KeyedResults`. A worker that
dies takes its running tasks with it; the scheduler runs them again on another
worker (up to its ``distributed.scheduler.allowed-failures``) and each task's
future completes once, so nothing is lost, and a repeat that still arrived is
dropped by key, so nothing is doubled. A task that raises, or that killed its
workers too often, ends the batch with a one-line :class:`BatchError` (a
:class:`~cpa_stream.errors.CpaError` the task raised itself passes unchanged, as in
the serial run).

Submission is bounded (``max_in_flight``, default two tasks per worker thread)
so that a study with many chunks does not hold every chunk's data in the
client at once; the next task is submitted as each one finishes.

Examples
--------
>>> from cpa_stream.tasks import serial_map
>>> with open_task_map() as task_map:
...     task_map is serial_map
True
"""
from __future__ import annotations

import contextlib
import logging
import uuid
from collections.abc import Callable, Hashable, Iterable, Iterator
from typing import Any

import distributed

from cpa_stream.errors import CpaError, InvalidParameterError
from cpa_stream.tasks import KeyedResults, Task, TaskMap, serial_map

__all__ = ["DaskTaskMap", "BatchError", "open_task_map", "local_cluster"]


class BatchError(CpaError, RuntimeError):
    """A batch task failed on the cluster (its own error, or its workers were lost too many times)."""


class DaskTaskMap:
    """Run keyed tasks on a :class:`distributed.Client`; yield ``(key, result)`` as they complete, each key once.

    Parameters
    ----------
    client : distributed.Client
    max_in_flight : int, optional
        Tasks submitted and not yet collected (default: two per worker thread, at least 2).

    Attributes
    ----------
    duplicates : int
        Results of the last batch that arrived for a key already filed (dropped).
    """

    def __init__(self, client, *, max_in_flight: int | None = None):
        if max_in_flight is not None and max_in_flight < 1:
            raise InvalidParameterError(f"max_in_flight: expected an integer >= 1, got {max_in_flight!r}")
        self.client = client
        self.max_in_flight = max_in_flight
        self.duplicates = 0

    def threads(self) -> int:
        """Worker threads of the cluster now (it may grow or shrink while a batch runs)."""
        return max(1, sum(self.client.nthreads().values()))

    def _limit(self) -> int:
        if self.max_in_flight is not None:
            return self.max_in_flight
        return max(2, 2 * self.threads())

    def __call__(self, fn: Callable[..., Any], tasks: Iterable[Task]) -> Iterator[tuple[Hashable, Any]]:
        batch = f"cpa-{getattr(fn, '__name__', 'task')}-{uuid.uuid4().hex[:12]}"
        pending = iter(tasks)
        keys: dict[str, Hashable] = {}
        done = distributed.as_completed()
        filed = KeyedResults()      # keys announced as they are submitted: the task iterable is lazy

        def submit_more() -> None:
            limit = self._limit()
            while done.count() < limit:
                item = next(pending, None)
                if item is None:
                    return
                key, args = item
                filed.expect(key)
                # the Dask key names the batch and the position; the result is filed under the task's own key
                fut = self.client.submit(fn, *args, key=f"{batch}-{len(keys)}", pure=False)
                keys[fut.key] = key
                done.add(fut)

        self.duplicates = 0
        submit_more()
        for fut in done:
            key = keys[fut.key]
            try:
                result = fut.result()
            except CpaError:                 # the task's own input error, as the serial run raises it
                raise
            except Exception as exc:  # noqa: BLE001 - the cluster re-raises the task's own error or KilledWorker
                raise BatchError(f"batch task {key!r} failed on the cluster: {type(exc).__name__}: {exc}") from exc
            finally:
                fut.release()
            if filed.add(key, result):
                yield key, result
            self.duplicates = filed.duplicates
            submit_more()
        filed.complete()            # every submitted key filed, or MissingResultsError


def local_cluster(workers: int):
    """A :class:`distributed.LocalCluster` of ``workers`` processes, one thread each, all on 127.0.0.1."""
    # the scheduler's HTTP server starts even without a dashboard: loopback, any free port
    return distributed.LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                                    dashboard_address="127.0.0.1:0", silence_logs=logging.WARNING)


@contextlib.contextmanager
def open_task_map(*, scheduler: str | None = None, workers: int = 1) -> Iterator[TaskMap]:
    """The task map of a command's batch options (see the module docstring); closes what it opened."""
    if not isinstance(workers, int) or isinstance(workers, bool) or workers < 1:
        raise InvalidParameterError(f"--workers: expected an integer >= 1, got {workers!r}")
    if scheduler and workers > 1:
        raise InvalidParameterError(f"--scheduler, --workers: give one (the cluster at {scheduler} has its own "
                                    f"workers), got both")
    if not scheduler and workers == 1:
        yield serial_map
        return
    with contextlib.ExitStack() as stack:
        if scheduler:
            try:
                client = stack.enter_context(distributed.Client(scheduler, timeout="10s"))
            except OSError as exc:
                raise InvalidParameterError(f"--scheduler: no Dask scheduler answered at {scheduler!r} ({exc})") from None
        else:
            cluster = stack.enter_context(local_cluster(workers))
            client = stack.enter_context(distributed.Client(cluster))
        yield DaskTaskMap(client)
