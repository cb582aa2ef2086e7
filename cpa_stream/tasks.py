"""Batch work as keyed tasks: the one shape a Monte Carlo study or an archive replay hands to whoever runs it.

A batch is an iterable of ``(key, args)`` pairs and a module-level function
``fn``; a :class:`TaskMap` runs ``fn(*args)`` for each and yields ``(key,
result)`` pairs *in completion order*. The key is the task's identity (a study's
``(loop, N, first window, end)``, a replay shard's index), never its position in
a queue or the worker that ran it: every seed is derived from the key's parts, so
the results do not depend on the order or the machine, and the caller files each
result under its key.

:func:`serial_map` is the map of this process (the default everywhere, in order);
:class:`cpa_stream.stream.dask_runner.DaskTaskMap` runs the same tasks on a Dask
cluster. :class:`KeyedResults` is the one place results are collected: a key
that arrives twice (a task recomputed after a lost worker) is kept once, and a
key that never arrived is an error, not a silently smaller study.

Examples
--------
>>> out = KeyedResults(["a", "b"])
>>> [out.add(k, v) for k, v in serial_map(lambda x: x * 2, [("a", (1,)), ("b", (2,))])]
[True, True]
>>> out.add("a", 2), out.duplicates, out.complete()
(False, 1, {'a': 2, 'b': 4})
"""
from __future__ import annotations

from collections.abc import Callable, Hashable, Iterable, Iterator
from typing import Any, Protocol

from cpa_stream.errors import CpaError

__all__ = ["Task", "TaskMap", "serial_map", "KeyedResults", "MissingResultsError"]

Task = tuple[Hashable, tuple]


class TaskMap(Protocol):
    """``task_map(fn, tasks)`` → ``(key, fn(*args))`` for every ``(key, args)`` of ``tasks``, as they finish."""

    def __call__(self, fn: Callable[..., Any], tasks: Iterable[Task]) -> Iterator[tuple[Hashable, Any]]: ...


def serial_map(fn: Callable[..., Any], tasks: Iterable[Task]) -> Iterator[tuple[Hashable, Any]]:
    """Run every task here, one after the other, in the given order (lazily: one task per ``next``)."""
    for key, args in tasks:
        yield key, fn(*args)


class MissingResultsError(CpaError, RuntimeError):
    """A batch ended without a result for some of its tasks."""


class KeyedResults:
    """Results filed by task key: first arrival kept, repeats counted and dropped.

    Parameters
    ----------
    expected : iterable of keys, optional
        Every key the batch must produce (more with :meth:`expect`); :meth:`complete` checks them.
    """

    def __init__(self, expected: Iterable[Hashable] = ()):
        self.expected: list[Hashable] = []
        self.results: dict[Hashable, Any] = {}
        self.duplicates = 0
        self._known: set[Hashable] = set()
        for key in expected:
            self.expect(key)

    def expect(self, key: Hashable) -> None:
        """One more key the batch must produce (a lazy batch announces its keys as it submits them)."""
        if key in self._known:
            raise ValueError(f"task key {key!r} appears twice in one batch: keys must be unique")
        self._known.add(key)
        self.expected.append(key)

    def add(self, key: Hashable, result: Any) -> bool:
        """File ``result`` under ``key``; False (and nothing changed) when the key is already filed."""
        if key not in self._known:
            raise KeyError(f"task key {key!r} is not one of this batch's {len(self.expected)} keys")
        if key in self.results:
            self.duplicates += 1
            return False
        self.results[key] = result
        return True

    def resume(self, load: Callable[..., Any] | None) -> list[Hashable]:
        """File what ``load(*key)`` already holds (a chunk store; None: nothing), return the keys still to run."""
        if load is not None:
            for key in self.expected:
                if key not in self.results and (got := load(*key)) is not None:
                    self.add(key, got)
        return self.missing()

    def missing(self) -> list[Hashable]:
        return [k for k in self.expected if k not in self.results]

    def complete(self) -> dict[Hashable, Any]:
        """``{key: result}`` in the order of ``expected``; :class:`MissingResultsError` naming the missing keys."""
        missing = self.missing()
        if missing:
            raise MissingResultsError(f"{len(missing)} of {len(self.expected)} task(s) returned no result "
                                      f"(first: {missing[:3]})")
        return {k: self.results[k] for k in self.expected}
