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

1. the last window published per owned loop is read from the worker's own
   **resume log** (``--state FILE``: one ``loop<TAB>window`` line appended after
   each window's documents have reached the router, :func:`delivery_barrier`;
   a torn last line from a kill is ignored). Only with ``resume_from_bus``
   (``watch --resume-from-bus``) is a later window that live results buses
   answer on ``cpa/*/window`` taken too (a handover, where the old worker is
   still up), and only once the data agrees: the claimed window must have ended
   by the latest sample this worker received for the loop
   (:func:`cpa_stream.bus.resume_check.check_claims`); other claims are
   ignored and reported (``ignored_claims``);
2. live samples are buffered from the moment of subscription; the samples of
   each such loop from the start of its next window on are fetched from the
   historian (:mod:`cpa_stream.bus.history`), fed first, then the buffer,
   trimmed of what history already gave: no gap, no duplicate sample;
3. windows at or before the resume point are never published again
   (:class:`ResumeGuard`, its count ``suppressed``), and a window that can no
   longer be recomputed (no history that far back) is counted in
   ``lost_windows`` and reported, never hidden: as soon as the first live
   sample of a loop without history arrives, not only when its next window is
   published.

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
from cpa_stream.bus.matching import wait_for_peers
from cpa_stream.bus.zenoh_source import feed_burst
from cpa_stream.bus.resume_check import check_claims, latest_times, unreachable_windows

__all__ = ["WORKERS_CHUNK", "workers_key", "pipeline_counts", "ResumeLog", "last_published", "delivery_barrier", "resume_starts",
           "WorkerPresence", "ResumeGuard", "TrimmingSink", "TopicFilter", "FirstSampleProbe", "covering_keys",
           "default_worker_id", "ShardWorker"]

log = logging.getLogger(__name__)
WORKERS_CHUNK = "@workers"


def workers_key(prefix: str = "cpa", worker_id: str = "**") -> str:
    """``<prefix>/@workers/<worker_id>`` (``**``: every worker)."""
    return f"{prefix}/{WORKERS_CHUNK}/{worker_id}"


def default_worker_id(shard: Shard) -> str:
    """``<host>-shard<K>of<N>``: stable across restarts of the same shard on the same host."""
    host = socket.gethostname().split(".")[0] or "host"
    return f"{host}-shard{shard.index + 1}of{shard.count}"


def pipeline_counts(s: Mapping[str, Any]) -> dict[str, Any]:
    """The part of :meth:`Pipeline.stats` a worker document carries under ``stats``."""
    return {"samples_in": s["samples_in"], "windows": s["windows"], "queue_depth": s["queue_depth"],
            "max_queue_depth": s["max_queue_depth"], "in_flight": s.get("in_flight", 0),
            "workers": s.get("workers", {"count": 1, "executor": "thread"})}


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
        try:  # anyone can answer: deep nesting, huge numbers, wrong types are all possible
            doc = json.loads(reply.ok.payload.to_bytes())
            loop, w = doc["loop"], doc["window"]
            if not isinstance(loop, str) or not isinstance(w, int) or isinstance(w, bool) or w < 0:
                raise TypeError
        except (ValueError, KeyError, TypeError, RecursionError):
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
    within ``timeout_s`` (an error reply), and when the session has no transport
    open, before or after the get: a client whose router is gone gets its get
    answered locally at once, with nothing, which looked like a success
    (measured: 20 µs, router SIGKILLed). A loopback round trip is well under a
    millisecond. In peer mode without a router, a key no peer serves may be answered locally at once: the
    barrier then gives no guarantee; nor does it see a router that died and came back between the puts
    and the get (a fleet worker counts its link losses for that: :meth:`cpa_stream.bus.fleet.FleetWorker.confirm`).
    """
    if not session.info.transports():
        return False
    replies = list(session.get(f"{prefix}/@barrier/{session.zid()}", timeout=timeout_s))
    return not any(r.ok is None for r in replies) and bool(session.info.transports())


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
        kept = self._trim(topic, data)
        if kept is not None:
            self.sink(topic, kept, receive_time_ns)

    def feed_many(self, messages: list) -> None:
        """:meth:`__call__` for a burst, handed on as one (``feed_burst``)."""
        if self.cut:
            messages = [(topic, kept, ns) for topic, data, ns in messages
                        if (kept := self._trim(topic, data)) is not None]
        feed_burst(self.sink, messages)

    def _trim(self, topic: str, data):
        """What of ``data`` to hand on (None: nothing)."""
        edge = self.cut.get(topic)
        if edge is None:
            return data
        try:
            s = decode_samples(bytes(data)) if isinstance(data, bytes | bytearray) else data
        except PayloadError:
            return data                                 # the pipeline counts and reports it
        keep = s.t > edge
        if keep.all():
            del self.cut[topic]                         # past the history: no more checks on this topic
            return data
        if keep.any():
            self.trimmed += int((~keep).sum())
            return Samples(s.t[keep], s.v[keep], None if s.q is None else s.q[keep])
        self.trimmed += len(s)
        return None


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

    def feed_many(self, messages: list) -> None:
        """:meth:`__call__` for a burst, handed on as one (``feed_burst``)."""
        if self.accept is not None:
            kept = [m for m in messages if m[0] in self.accept]
            self.foreign += len(messages) - len(kept)
            messages = kept
        if messages:
            feed_burst(self.sink, messages)


class FirstSampleProbe:
    """Forward to ``sink``; call ``on_first(loop, t)`` with the first sample time of each watched loop."""

    def __init__(self, sink: Callable[..., None], watch: Mapping[str, str], on_first: Callable[[str, float], None]):
        self.sink, self.watch, self.on_first = sink, dict(watch), on_first

    def __call__(self, topic: str, data, receive_time_ns: int | None = None) -> None:
        self._probe(topic, data)
        self.sink(topic, data, receive_time_ns)

    def feed_many(self, messages: list) -> None:
        """:meth:`__call__` for a burst, handed on as one (``feed_burst``)."""
        if self.watch:
            for topic, data, _ in messages:
                self._probe(topic, data)
        feed_burst(self.sink, messages)

    def _probe(self, topic: str, data) -> None:
        loop = self.watch.get(topic)
        if loop is not None:
            try:
                s = data if isinstance(data, Samples) else decode_samples(bytes(data))
                t = float(s.t.min()) if len(s) else None
            except PayloadError:  # the pipeline counts it; the next good message is the first
                t = None
            if t is not None:
                self.watch = {k: v for k, v in self.watch.items() if v != loop}
                self.on_first(loop, t)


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
                 resumed: Mapping[str, int] | None = None, not_resumable: Iterable[str] = (),
                 extra: Callable[[], dict] | None = None):
        self.worker_id, self.shard, self.prefix = worker_id, shard, prefix
        self._stats, self._extra = stats, extra
        self._lock = threading.Lock()
        self.started_s = time.time()
        self.resumed = dict(resumed or {})
        self.not_resumable = sorted(not_resumable)
        self.lost_windows: dict[str, int] = {}
        self._loops: dict[str, dict[str, Any]] = {u.name: self._entry(u) for u in config.units}
        key = workers_key(prefix, worker_id)
        self._token = session.liveliness().declare_token(key)
        self._queryable = session.declare_queryable(key, self._on_query)

    @staticmethod
    def _entry(unit) -> dict[str, Any]:
        return {"window": None, "end_s": None, "published_s": None, "state": "waiting",
                "hop_s": unit.hop * unit.ts_s, "window_s": unit.window * unit.ts_s}

    def hold(self, loop: str, unit, *, epoch: int | None = None, resumed: int | None = None) -> None:
        """A fleet worker took ``loop`` over (after window ``resumed``, under ``epoch``)."""
        with self._lock:
            self._loops[loop] = {**self._entry(unit), "window": resumed, "epoch": epoch, "since_s": time.time(),
                                 "state": "waiting" if resumed is None else "taken over"}

    def release(self, loop: str) -> None:
        """A fleet worker gave ``loop`` away."""
        with self._lock:
            self._loops.pop(loop, None)

    def note(self, loop: str, record: Mapping[str, Any], state: str) -> None:
        """After each published window: remember it; count windows a resume could not recompute."""
        w = int(record["window"])
        with self._lock:
            entry = self._loops.setdefault(loop, {"hop_s": None, "window_s": None})
            prev = entry.get("window")
            if prev is None and loop in self.resumed and w > self.resumed[loop] + 1 + self.lost_windows.get(loop, 0):
                self.lost_windows[loop] = w - self.resumed[loop] - 1
                log.warning("%s: windows %d..%d could not be recomputed after the restart (no history)", loop,
                            self.resumed[loop] + 1, w - 1)
            entry.update(window=w, end_s=record.get("end_s"), published_s=time.time(), state=state)
            if "epoch" in record:
                entry["epoch"] = record["epoch"]

    def note_lost(self, loop: str, count: int) -> None:
        """``count`` windows after the resume point of ``loop`` can no longer be computed (no history)."""
        with self._lock:
            if count > self.lost_windows.get(loop, 0):
                self.lost_windows[loop] = count
                log.warning("%s: windows %d..%d cannot be computed after the restart (no history; the first live "
                            "sample comes later)", loop, self.resumed[loop] + 1, self.resumed[loop] + count)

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
        if self._extra is not None:
            doc.update(self._extra())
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
    resume_from_bus : bool
        Also take later windows live results buses answer on ``cpa/*/window``, once
        the data agrees (module docstring); off by default: a fresh worker trusts
        only its own resume log.
    """

    def __init__(self, session: zenoh.Session, config: PipelineConfig, *, shard: Shard, worker_id: str,
                 prefix: str = "cpa", state_path: str | Path | None = None, history_timeout_s: float = 10.0,
                 resume_from_bus: bool = False):
        from cpa_stream.assess.verdict import verdict

        self.session, self.config, self.prefix = session, config, prefix
        self.history_timeout_s = history_timeout_s
        self.barrier_timeout_s = 5.0
        self._verdict = verdict
        self.state = ResumeLog(state_path) if state_path is not None else None
        names = {u.name for u in config.units}
        logged = self.state.load() if self.state is not None else {}
        self.logged = {k: v for k, v in logged.items() if k in names}
        claims = {}
        if resume_from_bus:
            wait_for_peers(session, timeout_s=3.0)      # a get sent before the mesh is known answers nothing
            claims = last_published(session, names, prefix=prefix)
        self.bus_claims = {k: w for k, w in claims.items() if k in names and w > self.logged.get(k, -1)}
        self.ignored_claims: dict[str, dict[str, Any]] = {}
        _, no_anchor = resume_starts(config, {**self.logged, **self.bus_claims})
        for loop in no_anchor:
            log.warning("%s: no t0_s configured, window numbers restart with the data: not resumable", loop)
        # Without t0_s window numbers restart with the data: suppressing "old" numbers would drop new windows.
        self.done = {k: v for k, v in self.logged.items() if k not in no_anchor}
        self.bus_claims = {k: v for k, v in self.bus_claims.items() if k not in no_anchor}
        self.starts, _ = resume_starts(config, self.done)
        self.runner = None
        self.presence = WorkerPresence(session, worker_id, shard, config, prefix=prefix, stats=self._stats,
                                       resumed=dict(self.done), not_resumable=no_anchor)
        self.history_samples = 0
        self.trimmed = 0
        self._sink: TrimmingSink | None = None
        self.filter: TopicFilter | None = None
        self._guard: ResumeGuard | None = None

    def guard(self, bus):
        if bus is None:
            return None
        self._guard = ResumeGuard(bus, self.done)
        return self._guard

    @property
    def suppressed(self) -> int:
        """Windows at or before the resume point that were computed again but not republished."""
        return 0 if self._guard is None else self._guard.suppressed

    def _check_bus_claims(self, backlog: list) -> None:
        """Believe a bus claim only when its window ended by the loop's latest received sample (wait for one)."""
        units = {u.name: u for u in self.config.units}
        topics = {t for loop in self.bus_claims for t in units[loop].signals.values()}
        latest: dict[str, float] = {}
        seen, deadline = 0, time.monotonic() + self.history_timeout_s
        while True:
            new = backlog[seen:]
            seen += len(new)
            for t, x in latest_times(new, topics).items():
                latest[t] = max(latest.get(t, x), x)
            have = all(any(t in latest for t in units[loop].signals.values()) for loop in self.bus_claims)
            if have or time.monotonic() >= deadline:
                break
            time.sleep(0.05)  # the subscriber's pump threads fill the backlog
        believed, self.ignored_claims = check_claims(self.config, self.bus_claims, latest)
        for loop, why in self.ignored_claims.items():
            log.warning("%s: ignoring the bus's resume point window %d (ends at t=%s, latest sample t=%s): %s; "
                        "resuming from the state log (%s)", loop, why["window"], why["end_s"], why["data_s"],
                        why["reason"], self.logged.get(loop, "none"))
        self.done.update(believed)
        if self._guard is not None:
            self._guard.done.update(believed)
        self.presence.resumed.update(believed)
        self.starts, _ = resume_starts(self.config, self.done)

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
        return {**pipeline_counts(self.runner.pipeline.totals()), "history_samples": self.history_samples,
                "foreign_messages": self.filter.foreign if self.filter is not None else 0,
                "trimmed_samples": self._sink.trimmed if self._sink is not None else 0}

    def catch_up(self, runner, source, backlog: list, accept: frozenset[str] | None = None) -> None:
        """Feed the history of resumed loops, then the buffered live samples, then switch the source to live."""
        from cpa_stream.bus.history import fetch_history

        self.runner = runner
        if self.bus_claims:
            self._check_bus_claims(backlog)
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
        # Loops resumed with no history at all: their first live sample says which windows are out of reach.
        units = {u.name: u for u in self.config.units}
        bare = {t: loop for loop in self.done if loop in units and units[loop].t0_s is not None
                for t in units[loop].signals.values() if not any(x in history for x in units[loop].signals.values())}
        probe = FirstSampleProbe(self._sink, bare, self._on_first_live) if bare else self._sink
        self.filter = TopicFilter(probe, accept)
        source.switch(self.filter, backlog)
        backlog.clear()

    def _on_first_live(self, loop: str, t: float) -> None:
        unit = next(u for u in self.config.units if u.name == loop)
        n = unreachable_windows(unit, self.done[loop], t)
        if n:
            self.presence.note_lost(loop, n)

    def close(self) -> None:
        self.presence.close()
        if self.state is not None:
            self.state.close()
