"""Run window assessments off the ingest path, with an explicit back-pressure policy.

Why a worker *thread* (not a process pool): the expensive part of an assessment
is the batched bootstrap — ``(B, N)`` blocks through ``lfilter``, ``einsum`` and
LAPACK solves — and numpy releases the GIL inside those calls, so ingest keeps
running while the worker computes. Ingest itself is vectorised per message (a
few numpy calls per batch, microseconds of GIL). A process pool would add
pickling of every window and result, a start-up cost, and would require the
injected ``assess`` callable to be picklable (no closures, no lambdas). The
pure-Python parts of an assessment (small-array bookkeeping) do hold the GIL and
slow ingest down, never stop it: :meth:`AssessmentScheduler.submit` only appends
to a deque under a lock that the worker never holds while assessing.

Back-pressure: each unit (loop / group) has its own queue of pending windows.
When a unit has more than ``max_backlog`` windows waiting and the policy is
``"coalesce"``, all but the newest are dropped, counted in ``skipped`` and
reported through ``on_event`` (kind ``"coalesced"``, with the skipped window
indices): the live output stays current and the worker catches up. ``"keep_all"``
never drops (replay, batch). Samples are never dropped either way — only
assessments of windows are skipped, and each skip is reported. Units are served
round-robin, so one busy loop cannot starve the others.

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
"""
from __future__ import annotations

import logging
import threading
from collections import deque
from collections.abc import Callable
from typing import Any, Literal

from ..errors import InvalidParameterError

__all__ = ["AssessmentScheduler"]

log = logging.getLogger(__name__)


class AssessmentScheduler:
    """One worker thread serving per-unit queues of jobs.

    Parameters
    ----------
    run : callable
        ``run(job) -> result``; exceptions are caught, reported as an
        ``"assess_error"`` event and counted in ``failed``.
    on_result : callable
        Called with each result, from the worker thread.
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
    """

    def __init__(self, run: Callable[[Any], Any], on_result: Callable[[Any], None], *,
                 on_event: Callable[[dict], None] | None = None, max_backlog: int = 4,
                 backlog: Literal["coalesce", "keep_all"] = "coalesce",
                 mode: Literal["thread", "inline"] = "thread", key: Callable[[Any], Any] | None = None,
                 limits: dict[str, tuple[int, str]] | None = None):
        if backlog not in ("coalesce", "keep_all"):
            raise InvalidParameterError(f"backlog: expected 'coalesce' or 'keep_all', got {backlog!r}")
        if mode not in ("thread", "inline"):
            raise InvalidParameterError(f"mode: expected 'thread' or 'inline', got {mode!r}")
        if max_backlog < 1:
            raise InvalidParameterError(f"max_backlog: expected an integer >= 1, got {max_backlog!r}")
        self._run, self._on_result, self._on_event = run, on_result, on_event
        self.max_backlog, self.backlog, self.mode = int(max_backlog), backlog, mode
        self._key = key or (lambda job: None)
        self._limits = dict(limits or {})
        self._queues: dict[str, deque] = {}
        self._order: deque[str] = deque()          # round-robin of units with work
        self._cv = threading.Condition()
        self._busy = False
        self._closed = False
        self.submitted = self.completed = self.failed = self.skipped = 0
        self.max_depth = 0
        self._thread = None
        if mode == "thread":
            self._thread = threading.Thread(target=self._loop, name="cpa-assess", daemon=True)
            self._thread.start()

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
            bound, policy = self._limits.get(unit, (self.max_backlog, self.backlog))
            if policy == "coalesce" and len(q) > bound:
                while len(q) > 1:
                    skipped.append(self._key(q.popleft()))
                self.skipped += len(skipped)
            if unit not in self._order:
                self._order.append(unit)
            self.max_depth = max(self.max_depth, self.depth)
            self._cv.notify_all()             # flush() waits on the same condition
        if skipped:
            self._event({"kind": "coalesced", "loop": unit, "count": len(skipped), "windows": skipped,
                         "message": f"assessment behind: {len(skipped)} pending window(s) of {unit!r} "
                                    f"skipped, assessing the newest"})

    @property
    def depth(self) -> int:
        """Windows waiting (not counting the one being assessed)."""
        return sum(len(q) for q in self._queues.values())

    # ------------------------------------------------------------ worker side
    def _next(self) -> tuple[str, Any] | None:
        while self._order:
            unit = self._order.popleft()
            q = self._queues[unit]
            if q:
                job = q.popleft()
                if q:
                    self._order.append(unit)
                return unit, job
        return None

    def _loop(self) -> None:
        while True:
            with self._cv:
                while not self._closed and not self._order:
                    self._cv.wait()
                item = self._next()
                if item is None:        # closed and drained
                    self._cv.notify_all()
                    return
                self._busy = True
            try:
                self._execute(*item)
            finally:
                with self._cv:
                    self._busy = False
                    self._cv.notify_all()

    def _execute(self, unit: str, job: Any) -> None:
        try:
            result = self._run(job)
        except Exception as exc:  # a bad window must not kill the worker
            self.failed += 1
            log.exception("assessment of %s failed", unit)
            self._event({"kind": "assess_error", "loop": unit, "window": self._key(job),
                         "message": f"{type(exc).__name__}: {exc}"})
            return
        self.completed += 1
        try:
            self._on_result(result)
        except Exception:
            log.exception("on_result callback raised")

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
            return self._cv.wait_for(lambda: not self._busy and not self.depth, timeout=timeout)

    def close(self, timeout: float | None = None) -> None:
        """Finish the queued jobs, then stop the worker."""
        with self._cv:
            self._closed = True
            self._cv.notify_all()
        if self._thread is not None:
            self._thread.join(timeout)
