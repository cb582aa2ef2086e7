"""Replay an archive of MCAP logs into the pipeline: one stream in the given order, its loops split into keyed tasks.

An archive is several logs of one plant, oldest first (a rotating historian's
``<stem>-0001.mcap``, ``-0002`` …, docs/formats.md#mcap-logs): they are fed one after
the other into the same pipeline, so a window that spans two files is whole.

Batch work splits the loops, not the files: :func:`replay_archive` cuts the
configuration into ``shards`` by the stable hash of each loop's name
(:mod:`cpa_stream.stream.sharding`), and each shard is one task that reads the
whole archive and feeds its own loops' topics to its own inline pipeline. A
loop's windows depend only on its own samples and seeds on ``(seed, loop,
window start)`` (:func:`cpa_stream.stream.jobs.window_seed`), so every window
record equals the one a single process gives, however many shards there are and
wherever they run (``task_map``: :mod:`cpa_stream.tasks`, a Dask cluster with
:mod:`cpa_stream.stream.dask_runner`). Results are filed by shard, and each loop
belongs to exactly one shard, so a task run twice cannot double a window.

What is not the same as one pipeline: ``stats["bad_messages"]`` counts a
malformed message once per shard whose loops read its topic (a topic shared by
loops of two shards counts twice); topics no loop reads are counted once (by
the first shard); the events' order (``first_events``) is per shard.

Examples
--------
>>> import io
>>> import numpy as np
>>> from cpa_stream.config import load_config
>>> from recorders.mcap_log import write_signals
>>> logs = []
>>> for part in range(2):
...     t = np.arange(150.0) + 150 * part
...     logs.append(io.BytesIO())
...     _ = write_signals(logs[-1], {"plant/a/L1/y": (t, np.sin(t))}, batch_size=50)
>>> cfg = load_config('''
... [defaults]
... window = 100
... hop = 100
... stationarity = "off"
... reps = 39
... [[loop]]
... name = "L1"
... ts_s = 1.0
... delay_samples = 2
... y = "plant/a/L1/y"
... ''')
>>> res, read = replay_archive([io.BytesIO(b.getvalue()) for b in logs], cfg)
>>> [w["window"] for w in res.windows["L1"]], read.messages
([0, 1, 2], 6)
"""
from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from cpa_stream.config import PipelineConfig
from cpa_stream.errors import InvalidParameterError
from cpa_stream.stream.runner import RunResult, StreamRunner, loop_summaries
from cpa_stream.stream.sharding import Shard, select_config
from cpa_stream.tasks import KeyedResults, TaskMap, serial_map

from replay.to_pipeline import PipelineReplayReport, replay_config, replay_to_pipeline

__all__ = ["ArchiveReport", "replay_logs", "replay_shard", "replay_archive"]

Log = str | Path | IO[bytes]


@dataclass(frozen=True)
class ArchiveReport:
    """What feeding several logs read: one :class:`~replay.to_pipeline.PipelineReplayReport` per log."""

    logs: tuple[PipelineReplayReport, ...]

    @property
    def reads(self):
        return tuple(r.read for r in self.logs)

    @property
    def messages(self) -> int:
        """Messages read on the selected topics, every log."""
        return sum(r.read.messages for r in self.logs)

    @property
    def refused_encoding(self) -> int:
        return sum(r.refused_encoding for r in self.logs)

    @property
    def per_topic(self) -> dict[str, int]:
        total: Counter = Counter()
        for r in self.logs:
            total.update(r.read.per_topic)
        return dict(total)

    def summary(self) -> str:
        return "; ".join(r.read.summary() for r in self.logs)

    def to_dict(self) -> dict[str, Any]:
        """One log: its report as it always was; several: the totals and ``"logs"``, one report each."""
        if len(self.logs) == 1:
            return self.logs[0].to_dict()
        return {"messages": sum(r.messages for r in self.logs), "payload_bytes": sum(r.payload_bytes for r in self.logs),
                "elapsed_s": sum(r.elapsed_s for r in self.logs), "waits": sum(r.waits for r in self.logs),
                "stopped": any(r.stopped for r in self.logs), "refused_encoding": self.refused_encoding,
                "logs": [r.to_dict() for r in self.logs]}


def replay_logs(paths: Sequence[Log], feed: Callable[[str, bytes, int], None], **kwargs) -> ArchiveReport:
    """:func:`~replay.to_pipeline.replay_to_pipeline` of each log in turn into the same ``feed``."""
    if not paths:
        raise InvalidParameterError("logs: expected at least one MCAP log, got none")
    return ArchiveReport(tuple(replay_to_pipeline(p, feed, **kwargs) for p in paths))


def replay_shard(paths: Sequence[Log], config: PipelineConfig, topics: Iterable[str] | str | None = None,
                 skip: frozenset[str] | None = None) -> tuple[RunResult, ArchiveReport]:
    """One task: the whole archive into an inline pipeline of ``config``'s loops (every window assessed).

    ``skip=None`` feeds only the topics those loops read; a set feeds every topic but those (the shard that
    also counts the topics no loop reads skips just the other shards' topics).
    """
    runner = StreamRunner(replay_config(config), mode="inline")
    own = {t for u in config.units for t in u.signals.values()}

    def feed(topic: str, data: bytes, log_time_ns: int) -> None:
        if topic in own if skip is None else topic not in skip:
            runner.feed(topic, data, log_time_ns)

    try:
        report = replay_logs(paths, feed, topics=topics)
    finally:
        res = runner.close()
    return res, report


def _merge_stats(config: PipelineConfig, parts: list[dict]) -> dict[str, Any]:
    loops = {}
    for st in parts:
        loops.update(st["loops"])
    windows: Counter = Counter()
    for st in parts:
        windows.update(st["windows"])
    return {"loops": {u.name: loops[u.name] for u in config.units if u.name in loops},
            "bad_messages": sum(st["bad_messages"] for st in parts),
            "unknown_topics": dict(sum((Counter(st["unknown_topics"]) for st in parts), Counter())),
            "samples_in": sum(st["samples_in"] for st in parts), "windows": dict(windows), "queue_depth": 0,
            "max_queue_depth": max(st["max_queue_depth"] for st in parts), "in_flight": 0,
            "workers": {"count": len(parts), "executor": "batch", "pool_restarts": 0}}


def replay_archive(paths: Sequence[Log], config: PipelineConfig, *, shards: int = 1,
                   topics: Iterable[str] | str | None = None, task_map: TaskMap | None = None,
                   progress=None) -> tuple[RunResult, ArchiveReport]:
    """Replay the archive with its loops split into ``shards`` tasks; the merged :class:`RunResult` and what
    was read (the first shard's reading: every shard reads the same logs).

    ``windows``, ``summary`` and the per-loop ``stats["loops"]`` equal those of one pipeline fed every log in
    order (see the module docstring for the counters that differ). ``extra["batch"]`` holds the shard and
    task counts.
    """
    if not isinstance(shards, int) or shards < 1:
        raise InvalidParameterError(f"shards: expected an integer >= 1, got {shards!r}")
    paths = list(paths)
    if shards > 1 or task_map is not None:
        if not all(isinstance(p, (str, Path)) for p in paths):
            raise InvalidParameterError("logs: a replay split into tasks needs file paths (every task reads the logs "
                                        "again), got an open file")
        paths = [str(Path(p).resolve()) for p in paths]   # a worker's working directory is not ours
    parts = {k: select_config(config, Shard(k, shards)) for k in range(shards)}
    keys = [k for k, part in parts.items() if part.units]
    topics_of = {k: {t for u in part.units for t in u.signals.values()} for k, part in parts.items()}
    others = frozenset().union(*topics_of.values()) - topics_of[keys[0]] if keys else frozenset()
    tasks = ((k, (paths, parts[k], topics, others if k == keys[0] else None)) for k in keys)
    finished = (task_map or serial_map)(replay_shard, tasks)
    if progress is not None:
        finished = progress(finished, len(keys), f"replay ({len(paths)} log(s), {shards} shard(s))")
    filed = KeyedResults(keys)
    for key, result in finished:
        filed.add(key, result)
    done = filed.complete()
    results = [done[k][0] for k in keys]
    windows = {}
    for res in results:
        windows.update(res.windows)
    windows = {u.name: windows.get(u.name, []) for u in config.units}
    events: Counter = Counter()
    for res in results:
        events.update(res.events)
    report = done[keys[0]][1] if keys else replay_logs(paths, lambda *a: None, topics=topics)
    res = RunResult(loop_summaries(config, windows), windows, _merge_stats(config, [r.stats for r in results]),
                    dict(events), [e for r in results for e in r.first_events],
                    {"batch": {"shards": shards, "tasks": len(keys)}})
    return res, report
