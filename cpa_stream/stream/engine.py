"""The streaming pipeline: (topic, samples) in, per-window results and events out.

Pure: no bus, log or recording library here. Adapters call :meth:`Pipeline.feed`
with what they receive (decoded :class:`~cpa_stream.payload.Samples`, or the raw
payload bytes, decoded here); results and events leave through callbacks.

Data path per message: topic → (loop, signal) → :class:`LoopAligner` (grid, gaps,
late, duplicates) → :class:`SlidingWindows` (window ``w`` = grid ``[w·H, w·H+N)``,
incremental AR point estimate) → :class:`AssessmentScheduler` (``workers``
threads, or processes with ``executor="process"``) → :func:`run_window`
(stationarity, assessment, ε–dither correlation) → ``on_result``.

Threads: :meth:`feed` may be called from several threads (Zenoh callbacks);
ingest is serialised by a lock that assessments never take. ``on_result`` runs on
a dispatcher thread (on the feeding thread in ``mode="inline"``); ``on_event`` on
whichever thread noticed the event. Without callbacks, results and events are
put on the :attr:`Pipeline.results` / :attr:`Pipeline.events` queues.

Examples
--------
>>> import numpy as np
>>> from cpa_stream.config import load_config
>>> cfg = load_config('''
... [defaults]
... window = 200
... hop = 100
... stationarity = "off"
... [[loop]]
... name = "L1"
... ts_s = 1.0
... delay_samples = 2
... y = "plant/a/L1/y"
... ''')
>>> seen = []
>>> fake = lambda y, **kw: float(np.var(y))
>>> with Pipeline(cfg, assess=fake, on_result=seen.append, mode="inline") as p:
...     p.feed("plant/a/L1/y", (np.arange(500.0), np.random.default_rng(0).standard_normal(500)))
>>> [(r.window, r.start_index, r.complete) for r in seen]
[(0, 0, True), (1, 100, True), (2, 200, True), (3, 300, True)]
"""
from __future__ import annotations

import dataclasses
import functools
import logging
import queue
import threading
from collections import Counter
from collections.abc import Callable
from typing import Any, Literal

import numpy as np

from cpa_stream.config import GroupConfig, LoopConfig, PipelineConfig
from cpa_stream.errors import PayloadError
from cpa_stream.payload import decode_burst, decode_samples
from cpa_stream.stream.alignment import (
    BAD_QUALITY,
    MISSING,
    NON_FINITE,
    AlignedBlock,
    LoopAligner,
    grid_slots,
)
from cpa_stream.stream.jobs import (
    Assess,
    WindowJob,
    default_assess,
    required_roles,
    run_window,
    window_seed,
)
from cpa_stream.stream.records import PipelineEvent, WindowResult
from cpa_stream.stream.scheduler import AssessmentScheduler
from cpa_stream.stream.window import SlidingWindows
from cpa_stream.stream.workers import Executor

__all__ = ["Pipeline"]

log = logging.getLogger(__name__)
_MAX_RECEIVED = 100_000   #: receive times kept for windows waiting for their result
_RAW = (bytes, bytearray, memoryview, str)   # payloads decoded here (a tuple: ``a | b`` builds a union per call)


class _Unit:
    """Runtime state of one loop or group."""

    def __init__(self, cfg: LoopConfig | GroupConfig):
        self.cfg = cfg
        roles = tuple(cfg.signals)
        self.aligner = LoopAligner(cfg.name, cfg.ts_s, roles, t0_s=cfg.t0_s, reorder_samples=cfg.reorder_samples,
                                   max_skew_samples=max(cfg.max_skew_samples, cfg.reorder_samples))
        self.windows = SlidingWindows(cfg.name, roles, window=cfg.window, hop=cfg.hop, max_order=cfg.max_order,
                                      ar_role="y" if cfg.kind == "loop" else None, ar_order=cfg.order)
        self.required = required_roles(cfg)
        self.single = len(roles) == 1            # one signal: a burst's contiguous messages join (feed_many)
        self.incomplete = 0
        self.last_receive_ns: int | None = None   # wall-clock receive time of the unit's latest message


class Pipeline:
    """Streaming assessment of every loop and group of a configuration.

    Parameters
    ----------
    config : PipelineConfig
    assess : callable or None
        ``assess(y, *, loop, seed, start_s, end_s, difference, stationary)``;
        default :func:`~cpa_stream.stream.jobs.default_assess`.
    on_result, on_event : callable or None
        Receive :class:`WindowResult` / :class:`PipelineEvent`; default: the queues.
    mode : {"thread", "inline"}
        Where assessments run (see :mod:`cpa_stream.stream.scheduler`).
    workers : int
        Assessments in parallel (``mode="thread"`` only).
    executor : {"thread", "process"}
        In dispatcher threads or on ``workers`` spawned processes (then
        ``assess`` must be picklable; see :mod:`cpa_stream.stream.workers`).
        Results are the same either way.
    """

    def __init__(self, config: PipelineConfig, *, assess: Assess | None = None,
                 on_result: Callable[[WindowResult], None] | None = None,
                 on_event: Callable[[PipelineEvent], None] | None = None,
                 mode: Literal["thread", "inline"] = "thread", workers: int = 1, executor: Executor = "thread"):
        self.config = config
        self.results: queue.SimpleQueue = queue.SimpleQueue()
        self.events: queue.SimpleQueue = queue.SimpleQueue()
        self._hand_on = on_result or self.results.put
        self._received: dict[tuple[str, int], int] = {}   # (unit, window) -> receive time of the message completing it
        self._on_event = on_event or self.events.put
        self._assess = assess or default_assess
        self._units: dict[str, _Unit] = {}
        self._routes: dict[str, list[tuple[_Unit, str]]] = {}
        for u in config.units:
            self._add(u)
        self._lock = threading.Lock()
        self.bad_messages = 0
        self.unknown_topics: Counter = Counter()
        d = config.defaults
        # a partial of a module-level function: picklable for executor="process", the same call in a thread
        self._scheduler = AssessmentScheduler(
            functools.partial(run_window, assess=self._assess), self._on_result, on_event=self._scheduler_event,
            max_backlog=d.max_backlog, backlog=d.backlog, mode=mode, key=_window_of,
            limits={u.name: (u.max_backlog, u.backlog) for u in config.units}, workers=workers, executor=executor)

    # ------------------------------------------------------------ units
    def _add(self, cfg: LoopConfig | GroupConfig, routed: bool = True) -> None:
        unit = self._units[cfg.name] = _Unit(cfg)
        if routed:
            self._route(unit)

    def _route(self, unit: _Unit) -> None:
        for role, topic in unit.cfg.signals.items():
            routes = self._routes.setdefault(topic, [])
            if not any(u is unit for u, _ in routes):
                routes.append((unit, role))

    def add_units(self, units, *, routed: bool = True) -> None:
        """Start assessing ``units`` (loop / group configs) from their next sample on (a fleet worker's takeover).

        A unit already present is left as it is. Its aligner starts empty. With
        ``routed=False`` messages on its topics do not reach it yet: feed its
        history with :meth:`feed_units`, then :meth:`route` it, so that samples of
        a topic another unit already reads go to the new one in time order.
        """
        with self._lock:
            for cfg in units:
                if cfg.name not in self._units:
                    self._add(cfg, routed)
                    self._scheduler.set_limit(cfg.name, (cfg.max_backlog, cfg.backlog))

    def route(self, names) -> None:
        """From now on, messages on the topics of ``names`` reach them (see :meth:`add_units`)."""
        with self._lock:
            for name in names:
                if name in self._units:
                    self._route(self._units[name])

    def feed_units(self, names, topic: str, samples) -> None:
        """:meth:`feed`, to the units ``names`` only (their history; bad payloads counted the same way)."""
        with self._lock:
            self._deliver(topic, samples, [(self._units[n], role) for n in names if n in self._units
                                           for role, t in self._units[n].cfg.signals.items() if t == topic])

    def _deliver(self, topic: str, samples, targets: list[tuple[_Unit, str]],
                 receive_time_ns: int | None = None) -> None:
        """Decode one message and ingest it into ``targets`` (call under the lock); a bad payload is counted."""
        try:
            checked = isinstance(samples, _RAW)   # decode_samples checks them
            t, v, q = self._unpack(samples)
            for unit, role in targets:
                if receive_time_ns is not None:
                    unit.last_receive_ns = int(receive_time_ns)
                self._ingest(unit, role, t, v, q, checked)
        except PayloadError as exc:
            self.bad_messages += 1
            self._emit("bad_message", None, f"{topic}: {exc}", topic=topic)

    def remove_units(self, names) -> dict[str, int]:
        """Stop assessing ``names``: their pending rows and queued windows are dropped (another worker took them).

        Returns ``{name: windows dropped from the queue}``; a window being assessed
        right now still reaches ``on_result`` (the caller's fence decides whether it
        is published). Samples for their topics count as unknown afterwards, so a
        caller that gives loops away also stops routing their topics here.
        """
        dropped = {}
        with self._lock:
            for name in names:
                unit = self._units.pop(name, None)
                if unit is None:
                    continue
                for role, topic in unit.cfg.signals.items():
                    left = [r for r in self._routes.get(topic, []) if r[0] is not unit]
                    if left:
                        self._routes[topic] = left
                    else:
                        self._routes.pop(topic, None)
                dropped[name] = self._scheduler.discard(name)
                for key in [k for k in self._received if k[0] == name]:
                    del self._received[key]
        return dropped

    def has_unit(self, name: str) -> bool:
        with self._lock:
            return name in self._units

    # ------------------------------------------------------------ results
    def _on_result(self, result: WindowResult) -> None:
        """Hand a result on, with the receive time of the message that completed its window (live sources)."""
        received = self._received.pop((result.loop, result.window), None)
        if received is not None:
            result = dataclasses.replace(result, receive_time_ns=received)
        self._hand_on(result)

    # ------------------------------------------------------------ events
    def _emit(self, kind: str, loop: str | None, message: str, **data: Any) -> None:
        log.debug("%s %s: %s", kind, loop, message)
        try:
            self._on_event(PipelineEvent(kind, loop, message, data))
        except Exception:
            log.exception("on_event callback raised")

    def _scheduler_event(self, ev: dict) -> None:
        ev = dict(ev)
        self._emit(ev.pop("kind"), ev.pop("loop"), ev.pop("message"), **ev)

    # ------------------------------------------------------------ ingest
    def feed(self, topic: str, samples, receive_time_ns: int | None = None) -> None:
        """Ingest one message: decoded ``Samples``, a ``(t, v[, q])`` tuple, or payload bytes.

        Never waits for an assessment. Bad payloads and unknown topics are
        counted and reported as events, never raised: a live feed must survive them.
        ``receive_time_ns`` (wall clock, from a live source or a recorded log) never moves
        alignment, which uses plant time only; a window's result carries the receive time
        of the message that completed it (:attr:`WindowResult.receive_time_ns`).
        """
        with self._lock:
            routes = self._routes.get(topic)
            if routes is None:
                self._unknown(topic)
                return
            self._deliver(topic, samples, routes, receive_time_ns)

    def _unknown(self, topic: str) -> None:
        self.unknown_topics[topic] += 1
        if self.unknown_topics[topic] == 1:
            self._emit("unknown_topic", None, f"topic {topic!r} belongs to no configured loop (ignored, counted)",
                       topic=topic)

    def feed_many(self, messages) -> None:
        """Ingest a burst of messages ``(topic, samples, receive_time_ns)``: per unit what :meth:`feed` one by one does.

        The same windows, results, counters and events of each loop, in the same order;
        only the interleaving *between* loops may differ (each loop's messages of the
        burst are taken together). Cheaper per message: binary payloads without quality
        that share a sample count are decoded as one array
        (:func:`~cpa_stream.payload.decode_burst`), their grid slots computed in one pass,
        and a one-signal loop's in-step messages (the live case: each continues where the
        last ended, all good) are appended to its aligner and windows as one run, not one
        by one (:meth:`LoopAligner.add_run`); per-window work runs only where a window fell
        due. Anything else (gaps, duplicates, out of order, bad samples, several signals,
        a topic read by several units) takes :meth:`feed`'s path, message by message, in
        arrival order. A window's receive time is still that of the message that completed it.
        """
        with self._lock:
            seg: list = []
            for topic, samples, ns in messages:
                routes = self._routes.get(topic)
                if routes is not None and len(routes) > 1:     # one message, several units: feed()'s path
                    if seg:
                        self._burst(seg)
                        seg = []
                    self._deliver(topic, samples, routes, ns)
                else:
                    seg.append((topic, samples, ns, routes))
            if seg:
                self._burst(seg)

    def _burst(self, seg: list) -> None:
        """:meth:`feed_many` of messages that each reach one unit (or none): decode all, then each unit's in order."""
        entries: list = [None] * len(seg)      # per message: (t, v, q, checked) or the PayloadError
        raw_at, raw = [], []
        for pos, (topic, samples, _, routes) in enumerate(seg):
            if routes is None:
                self._unknown(topic)
            elif isinstance(samples, _RAW):
                raw_at.append(pos)
                raw.append(samples if type(samples) is bytes else
                           samples.encode() if isinstance(samples, str) else bytes(samples))
            else:
                try:
                    entries[pos] = (*self._unpack(samples), False)
                except PayloadError as exc:
                    entries[pos] = exc
        rows, other = decode_burst(raw)
        for j, got in other.items():
            entries[raw_at[j]] = got if isinstance(got, PayloadError) else (got.t, got.v, got.q, True)
        run_from: dict[int, int] = {}          # message -> its first slot: good, contiguous, one-signal loop anchored
        for g in rows:
            at = [raw_at[j] for j in g.index]
            sel, t0s, tss = [], [], []
            for i, pos in enumerate(at):
                entries[pos] = (g.t[i], g.v[i], None, True)
                unit = seg[pos][3][0][0]
                al = unit.aligner
                if unit.single and al.anchored:
                    sel.append(i)
                    t0s.append(al.t0_s)
                    tss.append(al.ts_s)
            if not sel:
                continue
            k = grid_slots(g.t if len(sel) == len(at) else g.t[sel], t0s, tss)
            if k is None:
                continue
            firsts = k[:, 0].tolist()
            ok = (np.diff(k, axis=1) == 1).all(axis=1).tolist() if k.shape[1] > 1 else [True] * len(sel)
            for i, k0, good in zip(sel, firsts, ok):
                if good:
                    run_from[at[i]] = k0
        per_unit: dict[_Unit, list] = {}
        for pos, (topic, _, ns, routes) in enumerate(seg):
            e = entries[pos]
            if routes is None:
                continue
            if isinstance(e, PayloadError):
                self.bad_messages += 1
                self._emit("bad_message", None, f"{topic}: {e}", topic=topic)
                continue
            unit, role = routes[0]
            per_unit.setdefault(unit, []).append((pos, role, ns))
        for unit, msgs in per_unit.items():
            self._ingest_burst(seg, unit, msgs, entries, run_from)

    def _ingest_burst(self, seg: list, unit: _Unit, msgs: list, entries: list, run_from: dict[int, int]) -> None:
        """One unit's messages of a burst, in arrival order: in-step runs joined, the rest as :meth:`_deliver`."""
        al = unit.aligner
        i, count = 0, len(msgs)
        while i < count:
            pos, role, ns = msgs[i]
            k0 = run_from.get(pos)
            step = 0 if k0 is None else al.run_step(k0)
            if step:
                # in step. Join the next messages while each continues the last one and the rows they finalise
                # hold no gap (then the blocks' split, the only difference, shows in no event)
                parts, end, j = [entries[pos][1]], k0 + entries[pos][1].size - 1, i + 1
                rx = unit.last_receive_ns if ns is None else int(ns)
                done = [(end - al.reorder_samples, rx)]       # (last final row after the message, its receive time)
                if j < count and step == 2 and (al.reorder_samples == 0 or al.pending_good()):
                    while j < count and run_from.get(msgs[j][0]) == end + 1:
                        v = entries[msgs[j][0]][1]
                        parts.append(v)
                        end += v.size
                        rx = rx if msgs[j][2] is None else int(msgs[j][2])
                        done.append((end - al.reorder_samples, rx))
                        j += 1
                unit.last_receive_ns = rx
                blocks = al.add_run(k0, parts[0] if len(parts) == 1 else np.concatenate(parts))
                self._push(unit, blocks, done if len(done) > 1 else None)
                i = j
                continue
            if ns is not None:
                unit.last_receive_ns = int(ns)
            try:
                self._ingest(unit, role, *entries[pos])
            except PayloadError as exc:
                topic = seg[pos][0]
                self.bad_messages += 1
                self._emit("bad_message", None, f"{topic}: {exc}", topic=topic)
            i += 1

    @staticmethod
    def _unpack(samples) -> tuple[Any, Any, Any]:
        if isinstance(samples, _RAW):
            samples = decode_samples(bytes(samples) if not isinstance(samples, str) else samples.encode())
        if hasattr(samples, "t") and hasattr(samples, "v"):
            return samples.t, samples.v, getattr(samples, "q", None)
        if isinstance(samples, tuple) and len(samples) in (2, 3):
            return samples[0], samples[1], samples[2] if len(samples) == 3 else None
        raise PayloadError(f"samples: expected Samples, (t, v[, q]) or payload bytes, got {type(samples).__name__}")

    def _ingest(self, unit: _Unit, role: str, t, v, q, checked: bool = False) -> None:
        blocks = unit.aligner.add_samples(role, t, v, q) if checked else unit.aligner.add(role, t, v, q)
        self._drain_notes(unit)
        self._push(unit, blocks)

    def _drain_notes(self, unit: _Unit) -> None:
        notes, unit.aligner.notes = unit.aligner.notes, []
        for note in notes:
            note = dict(note)
            self._emit(note.pop("kind"), unit.cfg.name, note.pop("message"), **note)

    def _push(self, unit: _Unit, blocks: list[AlignedBlock], done: list[tuple[int, int | None]] | None = None) -> None:
        """Cut windows from ``blocks`` and submit them. ``done``: for a joined run of messages, each one's last
        final row and receive time (a window's receive time is that of the message that completed it)."""
        for block in blocks:
            self._report_block(unit, block)
            dropped = unit.windows.dropped
            for snap in unit.windows.push(block):
                if not snap.complete(unit.required):
                    unit.incomplete += 1
                    self._emit("incomplete_window", unit.cfg.name,
                               f"window {snap.index} has invalid rows: {snap.invalid}; marked, not assessed",
                               window=snap.index, invalid=snap.invalid)
                seed = window_seed(unit.cfg.seed, unit.cfg.name, snap.start_index)
                received = unit.last_receive_ns
                if done is not None:
                    last = snap.start_index + snap.n - 1
                    received = next(rx for row, rx in done if row >= last)
                if received is not None:
                    if len(self._received) >= _MAX_RECEIVED:    # results the scheduler dropped never come back
                        self._received.pop(next(iter(self._received)))
                    self._received[(unit.cfg.name, snap.index)] = received
                self._scheduler.submit(unit.cfg.name, WindowJob(unit.cfg, snap, seed))
            if unit.windows.dropped > dropped:
                self._emit("window_dropped", unit.cfg.name, "grid restarted: the window being filled was dropped",
                           start_index=block.start_index)

    def _report_block(self, unit: _Unit, block: AlignedBlock) -> None:
        if block.all_good or not block.status.any():      # all good: the usual block costs no pass, or one
            return
        gaps = {r: int(n) for r, n in zip(block.roles, (block.status == MISSING).sum(axis=1)) if n}
        bad = {r: int(n) for r, n in zip(block.roles, np.isin(block.status, (BAD_QUALITY, NON_FINITE)).sum(axis=1)) if n}
        if gaps:
            self._emit("gap", unit.cfg.name, f"missing grid points (not interpolated): {gaps}",
                       start_index=block.start_index, counts=gaps)
        if bad:
            self._emit("bad_samples", unit.cfg.name, f"bad-quality / non-finite samples marked: {bad}",
                       start_index=block.start_index, counts=bad)

    # ------------------------------------------------------------ lifecycle
    def flush(self, timeout: float | None = None) -> bool:
        """Finalise all pending rows (end of data) and wait for every queued assessment."""
        with self._lock:
            for unit in self._units.values():
                self._push(unit, unit.aligner.flush())
        return self._scheduler.flush(timeout)

    def close(self) -> None:
        """:meth:`flush`, then stop the worker."""
        self.flush()
        self._scheduler.close()

    def __enter__(self) -> Pipeline:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------ stats
    def stats(self) -> dict[str, Any]:
        """A snapshot of the counters (plain dicts and ints, JSON-ready)."""
        with self._lock:                 # counters change under feed(); copy them consistently
            return self._stats_locked()

    def totals(self) -> dict[str, Any]:
        """:meth:`stats` without its per-loop table: what a worker's presence document needs, at a fraction
        of the cost at plant scale (no dict per loop)."""
        with self._lock:
            return self._totals_locked(sum(sum(u.aligner.stats.samples.values()) for u in self._units.values()))

    def _totals_locked(self, samples_in: int) -> dict[str, Any]:
        s = self._scheduler
        return {
            "bad_messages": self.bad_messages, "unknown_topics": dict(self.unknown_topics), "samples_in": samples_in,
            "windows": {"submitted": s.submitted, "assessed": s.completed, "skipped": s.skipped, "failed": s.failed,
                        "incomplete": sum(u.incomplete for u in self._units.values())},
            "queue_depth": s.depth, "max_queue_depth": s.max_depth, "in_flight": s.in_flight,
            "workers": {"count": s.workers, "executor": s.executor, "pool_restarts": s.pool_restarts},
        }

    def _stats_locked(self) -> dict[str, Any]:
        loops = {}
        for name, unit in self._units.items():
            st = unit.aligner.stats
            loops[name] = {
                "samples_in": dict(st.samples), "late": dict(st.late), "duplicates": dict(st.duplicates),
                "gaps": dict(st.gaps), "bad_quality": dict(st.bad_quality), "non_finite": dict(st.non_finite),
                "resyncs": st.resyncs, "rows": st.rows, "pending_rows": unit.aligner.pending_rows,
                "windows": unit.windows.emitted, "windows_incomplete": unit.incomplete,
                "windows_dropped": unit.windows.dropped,
            }
        return {"loops": loops,
                **self._totals_locked(sum(sum(v["samples_in"].values()) for v in loops.values()))}


def _window_of(job: WindowJob) -> int:
    return job.window
