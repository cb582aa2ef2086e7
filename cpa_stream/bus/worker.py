"""A watch worker on a shared bus: identity, presence, and resuming after a restart.

Key space (results prefix ``cpa``, docs/formats.md#key-space):

``cpa/<loop>/<index>``
    window results, unchanged (:mod:`cpa_stream.bus.results_bus`).
``cpa/@workers/<worker_id>``
    a **liveliness token** (present exactly while the worker's session lives,
    so a killed worker disappears from ``liveliness().get`` at once) and a
    **queryable** answering with the worker's document (:meth:`WorkerPresence.document`):
    its shard, every loop it owns with the last window published, when, and the
    verdict, plus queue depth and counts. ``@workers`` is a verbatim chunk: a
    ``get("cpa/**")`` for results never reaches it, and ``cpa/*/window`` never
    matches it. Nothing is ever stored by others: both are read-only.

Resume (a worker killed and restarted, possibly elsewhere):

1. the last window published per owned loop is the larger of the worker's
   **resume log** (``--state FILE``: one ``loop<TAB>window`` line appended after
   each window's documents have reached the router, :func:`delivery_barrier`;
   a torn last line from a kill is ignored) and what
   live results buses still answer on ``cpa/*/window`` (a handover, where the old
   worker is still up);
2. live samples are buffered from the moment of subscription; the samples of
   each such loop from the start of its next window on are fetched from the
   historian (:mod:`cpa_stream.bus.history`), fed first, then the buffer,
   trimmed of what history already gave: no gap, no duplicate sample;
3. windows at or before the resume point are never published again
   (:class:`ResumeGuard`), and a window that can no longer be recomputed (no
   history that far back) is counted in ``lost_windows`` and reported, never
   hidden.

Windows are cut on the grid ``t0_s + k·ts_s`` and seeded from (seed, loop, start):
a recomputed window is identical to the one the dead worker would have sent.
A put carries no acknowledgement, so a SIGKILL between a window's put and its
log line leaves it unknown whether the window got out: it is republished after
the restart (at-least-once; at most the one window that was in flight, with
the same loop, window and seed, so consumers drop it by key), never lost.
That needs a fixed anchor: a loop without ``t0_s`` restarts its window count at
its first sample and is reported as not resumable.
"""
from __future__ import annotations

import json
import logging
import os
import socket
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

import zenoh

from cpa_stream.config import PipelineConfig
from cpa_stream.errors import PayloadError
from cpa_stream.payload import Samples, decode_samples
from cpa_stream.stream.sharding import Shard

__all__ = ["WORKERS_CHUNK", "workers_key", "ResumeLog", "last_published", "delivery_barrier", "resume_starts",
           "WorkerPresence", "ResumeGuard", "TrimmingSink", "TopicFilter", "covering_keys", "default_worker_id",
           "ShardWorker"]

log = logging.getLogger(__name__)
WORKERS_CHUNK = "@workers"


def workers_key(prefix: str = "cpa", worker_id: str = "**") -> str:
    """``<prefix>/@workers/<worker_id>`` (``**``: every worker)."""
    return f"{prefix}/{WORKERS_CHUNK}/{worker_id}"


def default_worker_id(shard: Shard) -> str:
    """``<host>-shard<K>of<N>``: stable across restarts of the same shard on the same host."""
    host = socket.gethostname().split(".")[0] or "host"
    return f"{host}-shard{shard.index + 1}of{shard.count}"


class ResumeLog:
    """Append-only ``loop<TAB>window`` lines: the last window published per loop survives a kill.

    Examples
    --------
    >>> import tempfile, os
    >>> path = os.path.join(tempfile.mkdtemp(), "w.state")
    >>> with ResumeLog(path) as st:
    ...     st.record("L1", 0); st.record("L1", 1); st.record("L2", 4)
    >>> ResumeLog(path).load()
    {'L1': 1, 'L2': 4}
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self._fh = None
        self._lock = threading.Lock()
        self.torn_lines = 0

    def load(self) -> dict[str, int]:
        """Last window per loop (empty when the file does not exist)."""
        out: dict[str, int] = {}
        if not self.path.exists():
            return out
        for line in self.path.read_text(encoding="utf-8", errors="replace").splitlines():
            loop, _, w = line.partition("\t")
            try:
                out[loop] = max(out.get(loop, -1), int(w))
            except ValueError:          # the line a kill cut in half
                self.torn_lines += 1
        return out

    def record(self, loop: str, window: int) -> None:
        with self._lock:
            if self._fh is None:
                self.path.parent.mkdir(parents=True, exist_ok=True)
                self._fh = open(self.path, "a", encoding="utf-8")  # noqa: SIM115 (kept open for appends)
            self._fh.write(f"{loop}\t{int(window)}\n")
            self._fh.flush()            # in the OS after every window: a SIGKILL loses nothing written

    def close(self) -> None:
        with self._lock:
            if self._fh is not None:
                self._fh.close()
                self._fh = None

    def __enter__(self) -> ResumeLog:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def last_published(session: zenoh.Session, loops: Iterable[str], *, prefix: str = "cpa",
                   timeout_s: float = 3.0) -> dict[str, int]:
    """Highest window index any live results bus still answers for each of ``loops``."""
    wanted, out = set(loops), {}
    # One reply per loop on the site: Zenoh's default 256-slot reply channel can hang past the
    # timeout with more replies than that, and a site has thousands of loops
    # (docs/performance-notes.md#zenoh-queries).
    for reply in session.get(f"{prefix}/*/window", timeout=timeout_s, handler=zenoh.handlers.FifoChannel(1 << 20)):
        if reply.ok is None:
            continue
        try:
            doc = json.loads(reply.ok.payload.to_bytes())
            loop, w = doc["loop"], int(doc["window"])
        except (ValueError, KeyError, TypeError):
            log.warning("ignoring a malformed result on %s", reply.ok.key_expr)
            continue
        if loop in wanted:
            out[loop] = max(out.get(loop, -1), w)
    return out


def delivery_barrier(session: zenoh.Session, prefix: str = "cpa", timeout_s: float = 5.0) -> bool:
    """True once everything ``session`` put before this call has reached its router (or peers).

    A ``get`` on ``<prefix>/@barrier/<zid>``, a key nobody serves (``@barrier``
    is a verbatim chunk: no ``cpa/**`` queryable matches it), still travels to
    the router, which answers with the final reply; queries and puts of the
    default priority share one queue per link, so the reply means the earlier
    puts were on the wire before it. ``False`` when no round trip completed
    within ``timeout_s`` (the router is gone: an error reply, or nothing).
    A loopback round trip is well under a millisecond; with the router stopped the get
    waits the full timeout (docs/performance-notes.md#zenoh-queries). In peer mode
    without a router, a key no peer serves may be answered locally at once: the barrier then gives no guarantee.
    """
    replies = list(session.get(f"{prefix}/@barrier/{session.zid()}", timeout=timeout_s))
    return not any(r.ok is None for r in replies)


def resume_starts(config: PipelineConfig, done: Mapping[str, int]) -> tuple[dict[str, float], list[str]]:
    """Plant time from which each resumed loop's topics are needed; loops that cannot resume (no ``t0_s``)."""
    starts: dict[str, float] = {}
    no_anchor = []
    for unit in config.units:
        if unit.name not in done:
            continue
        if unit.t0_s is None:
            no_anchor.append(unit.name)
            continue
        start = unit.t0_s + (done[unit.name] + 1) * unit.hop * unit.ts_s
        for topic in unit.signals.values():
            starts[topic] = min(starts.get(topic, start), start)
    return starts, no_anchor


class TrimmingSink:
    """Feed ``sink``, dropping samples at or before ``cut[topic]`` (history already delivered them)."""

    def __init__(self, sink: Callable[[str, Any, int], None], cut: Mapping[str, float]):
        self.sink, self.cut, self.trimmed = sink, dict(cut), 0

    def __call__(self, topic: str, data, receive_time_ns: int | None = None) -> None:
        edge = self.cut.get(topic)
        if edge is None:
            self.sink(topic, data, receive_time_ns)
            return
        try:
            s = decode_samples(bytes(data)) if isinstance(data, bytes | bytearray) else data
        except PayloadError:
            self.sink(topic, data, receive_time_ns)     # the pipeline counts and reports it
            return
        keep = s.t > edge
        if keep.all():
            del self.cut[topic]                         # past the history: no more checks on this topic
            self.sink(topic, data, receive_time_ns)
        elif keep.any():
            self.trimmed += int((~keep).sum())
            self.sink(topic, Samples(s.t[keep], s.v[keep], None if s.q is None else s.q[keep]), receive_time_ns)
        else:
            self.trimmed += len(s)


def covering_keys(topics: Iterable[str], max_keys: int = 256) -> tuple[list[str], frozenset[str] | None]:
    """Subscriptions for ``topics``: the topics themselves, or, past ``max_keys``, one ``<area>/**`` per area.

    Declaring one subscriber per tag makes a 10 000-tag worker slow to start
    (docs/performance-notes.md#zenoh-publishing-and-subscribing), so a large shard
    subscribes its areas' wildcards instead and filters: the second value is then the set of topics to accept (None: all).

    Examples
    --------
    >>> keys, accept = covering_keys(["plant/a/L1/y", "plant/a/L2/y", "plant/b/L3/u"], max_keys=2)
    >>> keys, sorted(accept)
    (['plant/a/**', 'plant/b/**'], ['plant/a/L1/y', 'plant/a/L2/y', 'plant/b/L3/u'])
    """
    topics = sorted(set(topics))
    if len(topics) <= max_keys:
        return topics, None
    areas = sorted({t.rsplit("/", 2)[0] if t.count("/") >= 2 else t for t in topics})
    return [f"{a}/**" for a in areas], frozenset(topics)


class TopicFilter:
    """Forward only ``accept``-ed topics to ``sink``; count the rest (other shards' tags under a wildcard)."""

    def __init__(self, sink: Callable[..., None], accept: frozenset[str] | None):
        self.sink, self.accept, self.foreign = sink, accept, 0

    def __call__(self, topic: str, data, receive_time_ns: int | None = None) -> None:
        if self.accept is None or topic in self.accept:
            self.sink(topic, data, receive_time_ns)
        else:
            self.foreign += 1


class ResumeGuard:
    """A results-bus wrapper that never republishes a window at or before the resume point."""

    def __init__(self, bus, done: Mapping[str, int]):
        self.bus, self.done, self.suppressed = bus, dict(done), 0

    def publish_record(self, record: dict[str, Any]) -> list[str]:
        if record["window"] <= self.done.get(record["loop"], -1):
            self.suppressed += 1
            return []
        return self.bus.publish_record(record)

    def __getattr__(self, name: str):
        return getattr(self.bus, name)


class WorkerPresence:
    """Liveliness token and document queryable of one worker (module docstring).

    Parameters
    ----------
    session : zenoh.Session
    worker_id : str
    shard : Shard
    config : PipelineConfig
        The loops this worker owns (after sharding).
    prefix : str
    stats : callable, optional
        ``stats() -> dict`` merged into the document (queue depth, counts).
    resumed : dict, optional
        ``{loop: window}`` the worker resumed after.
    """

    def __init__(self, session: zenoh.Session, worker_id: str, shard: Shard, config: PipelineConfig, *,
                 prefix: str = "cpa", stats: Callable[[], dict] | None = None,
                 resumed: Mapping[str, int] | None = None, not_resumable: Iterable[str] = ()):
        self.worker_id, self.shard, self.prefix = worker_id, shard, prefix
        self._stats = stats
        self._lock = threading.Lock()
        self.started_s = time.time()
        self.resumed = dict(resumed or {})
        self.not_resumable = sorted(not_resumable)
        self.lost_windows: dict[str, int] = {}
        self._loops: dict[str, dict[str, Any]] = {
            u.name: {"window": None, "end_s": None, "published_s": None, "state": "waiting",
                     "hop_s": u.hop * u.ts_s, "window_s": u.window * u.ts_s} for u in config.units}
        key = workers_key(prefix, worker_id)
        self._token = session.liveliness().declare_token(key)
        self._queryable = session.declare_queryable(key, self._on_query)

    def note(self, loop: str, record: Mapping[str, Any], state: str) -> None:
        """After each published window: remember it; count windows a resume could not recompute."""
        w = int(record["window"])
        with self._lock:
            entry = self._loops.setdefault(loop, {"hop_s": None, "window_s": None})
            prev = entry.get("window")
            if prev is None and loop in self.resumed and w > self.resumed[loop] + 1:
                self.lost_windows[loop] = w - self.resumed[loop] - 1
                log.warning("%s: windows %d..%d could not be recomputed after the restart (no history)", loop,
                            self.resumed[loop] + 1, w - 1)
            entry.update(window=w, end_s=record.get("end_s"), published_s=time.time(), state=state)

    def document(self) -> dict[str, Any]:
        with self._lock:
            doc = {"worker": self.worker_id, "shard": str(self.shard), "host": socket.gethostname(),
                   "pid": os.getpid(), "started_s": self.started_s, "now_s": time.time(),
                   "loops": {k: dict(v) for k, v in self._loops.items()}, "resumed": dict(self.resumed),
                   "not_resumable": list(self.not_resumable), "lost_windows": dict(self.lost_windows)}
        if self._stats is not None:
            try:
                doc["stats"] = self._stats()
            except Exception:  # a failing counter must not hide the worker
                log.exception("worker stats failed")
        return doc

    def _on_query(self, query: zenoh.Query) -> None:
        data = json.dumps(self.document(), allow_nan=False, default=str).encode()
        try:
            query.reply(workers_key(self.prefix, self.worker_id), data, encoding=zenoh.Encoding.APPLICATION_JSON)
        except zenoh.ZError as exc:
            log.debug("presence reply failed: %s", exc)

    def close(self) -> None:
        self._queryable.undeclare()
        self._token.undeclare()

    def __enter__(self) -> WorkerPresence:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class ShardWorker:
    """What ``watch --shard K/N`` adds around its :class:`StreamRunner`: resume point, catch-up, presence.

    Use: build it (reads the resume point), pass :meth:`guard` of the results bus
    and :meth:`on_record` to the runner, subscribe the source with a buffering
    sink, then :meth:`catch_up` (history, buffer, live) and finally :meth:`close`.

    Parameters
    ----------
    session : zenoh.Session
    config : PipelineConfig
        The loops this worker owns.
    shard : Shard
    worker_id : str
    prefix : str
        Results prefix.
    state_path : path, optional
        The :class:`ResumeLog`.
    history_timeout_s : float
    """

    def __init__(self, session: zenoh.Session, config: PipelineConfig, *, shard: Shard, worker_id: str,
                 prefix: str = "cpa", state_path: str | Path | None = None, history_timeout_s: float = 10.0):
        from cpa_stream.assess.verdict import verdict

        self.session, self.config, self.prefix = session, config, prefix
        self.history_timeout_s = history_timeout_s
        self.barrier_timeout_s = 5.0
        self._verdict = verdict
        self.state = ResumeLog(state_path) if state_path is not None else None
        names = [u.name for u in config.units]
        done = self.state.load() if self.state is not None else {}
        for loop, w in last_published(session, names, prefix=prefix).items():
            done[loop] = max(done.get(loop, -1), w)
        self.done = {k: v for k, v in done.items() if k in set(names)}
        self.starts, no_anchor = resume_starts(config, self.done)
        for loop in no_anchor:
            log.warning("%s: no t0_s configured, window numbers restart with the data: not resumable", loop)
        self.runner = None
        self.presence = WorkerPresence(session, worker_id, shard, config, prefix=prefix, stats=self._stats,
                                       resumed={k: v for k, v in self.done.items() if k not in no_anchor},
                                       not_resumable=no_anchor)
        self.history_samples = 0
        self.trimmed = 0
        self._sink: TrimmingSink | None = None
        self.filter: TopicFilter | None = None

    def guard(self, bus):
        return None if bus is None else ResumeGuard(bus, self.done)

    def on_record(self, loop: str, record: dict) -> None:
        if record["window"] <= self.done.get(loop, -1):
            return
        self.presence.note(loop, record, self._verdict(record))
        if self.state is not None:
            # Log the window only once its documents have left this process: a put is queued in Zenoh's
            # transmission pipeline, so a SIGKILL right after it could lose the window while the log said it
            # was published (docs/performance-notes.md#zenoh-queries). Not logged = republished after a restart.
            if delivery_barrier(self.session, self.prefix, self.barrier_timeout_s):
                self.state.record(loop, record["window"])
            else:
                log.warning("%s window %d: no round trip through the bus within %.1f s; not logged as published "
                            "(a restart republishes it)", loop, record["window"], self.barrier_timeout_s)

    def _stats(self) -> dict[str, Any]:
        if self.runner is None:
            return {}
        s = self.runner.pipeline.stats()
        return {"samples_in": s["samples_in"], "windows": s["windows"], "queue_depth": s["queue_depth"],
                "max_queue_depth": s["max_queue_depth"], "in_flight": s.get("in_flight", 0),
                "workers": s.get("workers", {"count": 1, "executor": "thread"}),
                "history_samples": self.history_samples,
                "foreign_messages": self.filter.foreign if self.filter is not None else 0,
                "trimmed_samples": self._sink.trimmed if self._sink is not None else 0}

    def catch_up(self, runner, source, backlog: list, accept: frozenset[str] | None = None) -> None:
        """Feed the history of resumed loops, then the buffered live samples, then switch the source to live."""
        from cpa_stream.bus.history import fetch_history

        self.runner = runner
        history = fetch_history(self.session, self.starts, timeout_s=self.history_timeout_s) if self.starts else {}
        cut = {}
        for topic, s in history.items():
            runner.feed(topic, s)
            self.history_samples += len(s)
            cut[topic] = float(s.t[-1])
        missing = sorted(set(self.starts) - set(history))
        if missing:
            log.warning("no history for %d topic(s) (e.g. %s): windows since the restart point are lost and "
                        "reported", len(missing), missing[0])
        self._sink = TrimmingSink(runner.feed, cut)
        self.filter = TopicFilter(self._sink, accept)
        source.switch(self.filter, backlog)
        backlog.clear()

    def close(self) -> None:
        self.presence.close()
        if self.state is not None:
            self.state.close()
