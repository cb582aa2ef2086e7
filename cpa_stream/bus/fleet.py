"""A fleet of watch workers that share a plant's loops and take over for each other (``watch --fleet``).

Membership
    Every worker declares the liveliness token ``cpa/@workers/<id>`` (the one
    :class:`~cpa_stream.bus.worker.WorkerPresence` always declared) and
    subscribes to the others' (``liveliness().declare_subscriber(..., history=True)``).
    The live set is the fleet. Each worker computes the owner of every configured
    loop from it by rendezvous hashing (:func:`cpa_stream.stream.sharding.owner_of`),
    so all workers agree without talking to each other, and a join or a leave
    moves only the loops of the worker that joined or left (about L/N of them).
    A token disappears when its session ends: at once for a process that exits or
    is killed (its TCP connection closes), after Zenoh's lease (10 s by default)
    for a host that vanishes.

Handover (:meth:`FleetWorker.apply`, one membership change at a time, after the
changes of ``debounce_s`` are gathered)
    * a loop **given away** leaves the pipeline at once: its pending rows and
      queued windows are dropped, and the fence below refuses the one window that
      may be being assessed;
    * a loop **taken** resumes after the last window published for it: the highest
      window this worker saw on ``cpa/*/window`` (the *ledger*, a subscription
      every fleet worker keeps), or that live results buses answer when asked (a
      newcomer has no ledger yet), or that its own ``--state`` log holds. Its
      samples from the start of the next window on come from the historian
      (:mod:`cpa_stream.bus.history`), then the live ones received meanwhile, then
      live: no gap and no duplicated sample. Windows are cut on the fixed grid
      ``t0_s + k·ts_s`` and seeded from (seed, loop, start), so a window computed
      again by the new owner is identical to the one the old owner sent or would
      have sent; loops without ``t0_s`` cannot take part (refused at start).
      A loop that no window was published for yet gets the samples from the last
      window start ``window + hop`` samples before the latest window end seen on
      the bus (the first window its old owner was filling); in a fleet that has
      published nothing yet it starts from its live samples, like a fresh worker. Windows the historian can no longer give are counted in
      ``lost_windows`` and reported, never hidden.

Fencing epoch
    Each loop's ownership carries an epoch: the new owner's is one more than the
    highest epoch it has seen for the loop. Every published window carries
    ``owner`` and ``epoch``. A worker publishes a window only while it holds the
    loop (checked at the moment of the put), and gives a loop up as soon as the
    ledger shows a window of it from another owner with a higher epoch (equal
    epochs: the larger owner id wins); if the members still give it the loop, it
    takes it again above that epoch (the fencer, once it sees this worker, gives it
    up). Two workers disagree about membership only
    while a liveliness change propagates (milliseconds on one site), so for one
    loop at most the window in flight at a handover is published by both: the
    same key and the same assessment, with different ``owner`` / ``epoch``.

Router loss
    A window counts as published (the ledger, the ``--state`` log) only once a
    delivery barrier sent after its put came back with no router link lost in
    between (:meth:`FleetWorker.confirm`): a put has no acknowledgement, and a
    client whose router is gone sees its puts vanish without an error. When the
    link to a router closes (a transport event), the worker gives up every loop it
    holds (reason ``isolated``; their samples will have a gap) and, while no
    transport is open at all, takes none: it cannot tell a dead fleet from its own
    isolation, and it could neither receive a loop's samples nor publish its
    windows. Zenoh's client reconnects by itself (``connect/retry``: 1 s, doubling
    to 4 s); once a link is up the worker gathers the members for ``settle_s`` and
    takes its share again (reason ``reconnect``) from the last confirmed window and
    the historian, asked again for up to ``history_timeout_s`` while it is not back.
    Windows put just before the loss and not confirmed are published again, and so
    are those confirmed within :data:`REPUBLISH_S` of it (the router answers the
    barrier once it has the put, and may die before forwarding it): the same key
    and assessment under a higher epoch.

What is and is not guaranteed: docs/scaling.md#fleet. Members trust each other:
a peer that publishes forged windows with a high epoch on ``cpa/*/window`` can
silence a loop (the results prefix is the fleet's, as on the static shards).
"""
from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import queue
import socket
import threading
import time
from collections import Counter, deque
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

import zenoh

from cpa_stream.config import PipelineConfig
from cpa_stream.errors import ConfigError, InvalidParameterError, PayloadError
from cpa_stream.payload import Samples, decode_samples
from cpa_stream.stream.sharding import owner_of
from cpa_stream.bus.matching import wait_for_peers
from cpa_stream.bus.resume_check import unreachable_windows
from cpa_stream.bus.zenoh_source import feed_burst
from cpa_stream.bus.worker import (WORKERS_CHUNK, ResumeLog, WorkerPresence, delivery_barrier, pipeline_counts,
                                   resume_starts, workers_key)

__all__ = ["FLEET_SHARD", "FleetWorker", "FleetRouter", "Claim", "fleet_claims", "default_fleet_id", "check_fleet_config"]

log = logging.getLogger(__name__)

#: what a fleet worker shows in the ``shard`` field of its document and in ``status``
FLEET_SHARD = "fleet"
#: handovers kept in a worker's document (the newest)
HANDOVERS_KEPT = 50
#: loops named per handover in the document (the rest are counted)
LOOPS_NAMED = 20
#: after a router link is lost, windows confirmed this recently before are published again: the router
#: answers the barrier once it has a put, and may die before it forwarded the put to every subscriber
REPUBLISH_S = 0.5
#: confirmations remembered per loop for that rewind
_CONFIRMED_KEPT = 16

Claim = tuple[int, int, str]   #: (window, epoch, owner) of the last window published for a loop
_LINK = "\0link"               #: the control queue's event for a transport opened or closed (never a worker id)


def default_fleet_id() -> str:
    """``<host>-<pid>``: unique on a site; a restarted worker is a new member (it takes about L/N loops)."""
    return f"{socket.gethostname().split('.')[0] or 'host'}-{os.getpid()}"


def check_fleet_config(config: PipelineConfig) -> None:
    """Every unit needs ``t0_s``: a takeover recomputes windows on a grid every worker agrees on."""
    bare = [u.name for u in config.units if u.t0_s is None]
    if bare:
        raise ConfigError(f"--fleet: {len(bare)} loop(s) have no t0_s (e.g. {bare[0]!r}); a takeover recomputes "
                          "windows on the fixed grid t0_s + k*ts_s, so every loop needs t0_s in the configuration")


def _claim(doc: Any) -> tuple[str, Claim] | None:
    """``(loop, (window, epoch, owner))`` of one published window document, None when it is not one."""
    if not isinstance(doc, dict):
        return None
    loop, w, epoch, owner = doc.get("loop"), doc.get("window"), doc.get("epoch", 0), doc.get("owner", "")
    ints = all(isinstance(x, int) and not isinstance(x, bool) and x >= 0 for x in (w, epoch))
    if not isinstance(loop, str) or not ints or not isinstance(owner, str):
        return None
    return loop, (w, epoch, owner)


def _newer(a: Claim | None, b: Claim) -> bool:
    return a is None or b[0] > a[0] or (b[0] == a[0] and (b[1], b[2]) > (a[1], a[2]))


def _end_s(doc: dict) -> float | None:
    end = doc.get("end_s")
    return float(end) if isinstance(end, int | float) and not isinstance(end, bool) and math.isfinite(end) else None


def fleet_claims(session: zenoh.Session, loops: Iterable[str], *, prefix: str = "cpa",
                 timeout_s: float = 3.0) -> tuple[dict[str, Claim], float | None]:
    """The last window (with its epoch and owner) that live results buses answer for each of ``loops``,
    and the latest window end (plant time) among all answers."""
    wanted, out, latest = set(loops), {}, None
    if not wanted:
        return out, latest
    for reply in session.get(f"{prefix}/*/window", timeout=timeout_s, handler=zenoh.handlers.FifoChannel(1 << 20)):
        if reply.ok is None:
            continue
        try:
            doc = json.loads(reply.ok.payload.to_bytes())
            got = _claim(doc)
        except (ValueError, RecursionError):
            got = None
        if got is None:
            log.warning("ignoring a malformed result on %s", reply.ok.key_expr)
            continue
        end = _end_s(doc)
        if end is not None and (latest is None or end > latest):
            latest = end
        loop, claim = got
        if loop in wanted and _newer(out.get(loop), claim):
            out[loop] = claim
    return out, latest


class FleetRouter:
    """The source's sink on a fleet worker: live topics to the runner, topics being taken over buffered, others counted.

    A topic is *live* while a loop that reads it is held; a loop being taken over
    gets its own buffer of the topic's messages from the moment the takeover
    starts, fed to it (trimmed of what history gave) once its history is in.
    """

    def __init__(self, feed: Callable[..., None]):
        self._feed = feed
        self._lock = threading.Lock()
        self._live: Counter = Counter()                      # topic -> held loops reading it
        self._buffers: dict[str, dict[str, list]] = {}        # topic -> {loop taking over: [(data, ns)]}
        self.foreign = 0

    def __call__(self, topic: str, data, receive_time_ns: int | None = None) -> None:
        with self._lock:
            catching = self._buffers.get(topic)
            if catching:
                for buf in catching.values():
                    buf.append((data, receive_time_ns))
            if self._live[topic] > 0:
                self._feed(topic, data, receive_time_ns)
            elif not catching:
                self.foreign += 1

    def feed_many(self, messages: list) -> None:
        """:meth:`__call__` for a burst: the live messages handed on as one (``feed_burst``)."""
        live = []
        with self._lock:
            for topic, data, ns in messages:
                catching = self._buffers.get(topic)
                if catching:
                    for buf in catching.values():
                        buf.append((data, ns))
                if self._live[topic] > 0:
                    live.append((topic, data, ns))
                elif not catching:
                    self.foreign += 1
            if live:
                feed_burst(self._feed, live)

    def start_buffering(self, loop: str, topics: Iterable[str]) -> None:
        with self._lock:
            for t in topics:
                self._buffers.setdefault(t, {})[loop] = []

    def go_live(self, loops: Mapping[str, Iterable[str]], feed_buffered: Callable[[str, str, list], None],
                route: Callable[[list[str]], None]) -> None:
        """With no message in between: hand each loop its buffers, route it, mark its topics live."""
        with self._lock:
            for loop, topics in loops.items():
                for t in topics:
                    buf = self._buffers.get(t, {}).pop(loop, [])
                    if not self._buffers.get(t):
                        self._buffers.pop(t, None)
                    feed_buffered(loop, t, buf)
            route(list(loops))
            for topics in loops.values():
                for t in topics:
                    self._live[t] += 1

    def drop(self, loop: str, topics: Iterable[str], held: bool) -> None:
        """``loop`` is given away: stop its buffers, and (if it was live) its claim on its topics."""
        with self._lock:
            for t in topics:
                bufs = self._buffers.get(t)
                if bufs is not None:
                    bufs.pop(loop, None)
                    if not bufs:
                        self._buffers.pop(t, None)
                if held:
                    self._live[t] -= 1
                    if self._live[t] <= 0:
                        del self._live[t]


class _Guard:
    """The results bus of a fleet worker: publishes a window only while the loop is held, stamped owner/epoch."""

    def __init__(self, bus, fleet: FleetWorker):
        self.bus, self.fleet = bus, fleet
        self.fenced = self.suppressed = self.held_back = 0

    def publish_record(self, record: dict[str, Any]) -> list[str]:
        loop, w = record["loop"], record["window"]
        with self.fleet._lock:
            epoch = self.fleet.epochs.get(loop)
            done = self.fleet.done.get(loop, -1)
            if epoch is None:
                self.fenced += 1
                return []
            if w <= done:
                self.suppressed += 1
                return []
            gen, cut_off = self.fleet._link_gen, not self.fleet._links
        if cut_off:                          # nothing would get out; the loop is taken again on return
            self.held_back += 1
            return []
        keys = self.bus.publish_record({**record, "owner": self.fleet.worker_id, "epoch": epoch})
        self.fleet._sent(loop, w, epoch, gen)
        return keys

    def __getattr__(self, name: str):
        return getattr(self.bus, name)


class FleetWorker:
    """Membership, ledger, handover and fence of one ``watch --fleet`` worker (module docstring).

    Use: build it, pass :meth:`guard` of the results bus and :meth:`on_record`
    to a :class:`~cpa_stream.stream.runner.StreamRunner` built with ``active=()``,
    give :attr:`router` to the source as its sink, :meth:`start` once the source
    is subscribed, and :meth:`close` at the end.

    Parameters
    ----------
    session : zenoh.Session
    config : PipelineConfig
        Every loop of the plant (each worker holds those it owns).
    worker_id : str
    prefix : str
        Results prefix.
    history_timeout_s : float
        How long to wait for the historian when taking loops over.
    settle_s : float
        At start, how long to gather the other members before taking loops
        (a worker that took everything and gave most of it back a second later
        would only churn).
    debounce_s : float
        Membership changes arriving within this time are applied together.
    state_path : path, optional
        A :class:`~cpa_stream.bus.worker.ResumeLog` of the windows this worker
        published: a restart under the same id resumes the loops it gets back
        from it too (the ledger and the live buses usually know more).
    """

    def __init__(self, session: zenoh.Session, config: PipelineConfig, *, worker_id: str, prefix: str = "cpa",
                 history_timeout_s: float = 10.0, settle_s: float = 3.0, debounce_s: float = 0.3,
                 state_path: str | Path | None = None):
        check_fleet_config(config)
        from cpa_stream.assess.verdict import verdict

        self.session, self.config, self.worker_id, self.prefix = session, config, worker_id, prefix
        self.history_timeout_s, self.settle_s, self.debounce_s = history_timeout_s, settle_s, debounce_s
        self.barrier_timeout_s = 5.0
        self._verdict = verdict
        self.units = {u.name: u for u in config.units}
        # every member must own from the same loop list: status compares this digest across members
        self.loops_digest = hashlib.blake2b("\n".join(sorted(self.units)).encode(), digest_size=6).hexdigest()
        self.topics = {u.name: sorted(set(u.signals.values())) for u in config.units}
        self._lock = threading.RLock()
        self.members: set[str] = {worker_id}
        self.epochs: dict[str, int] = {}          # held loops -> the epoch this worker holds them under
        self.done: dict[str, int] = {}            # held loops -> last window published before this worker took it
        self.ledger: dict[str, Claim] = {}        # every loop -> the newest published window seen on the bus
        self.plant_now_s: float | None = None      # the latest window end seen on the bus (plant time)
        self.state = ResumeLog(state_path) if state_path is not None else None
        self.logged = self.state.load() if self.state is not None else {}
        self.handovers: list[dict[str, Any]] = []
        self.moves: list[dict[str, int]] = []     # per applied change: loops gained / lost (all of them)
        self.lost_windows: dict[str, int] = {}
        self.history_samples = 0
        self.fenced_by: dict[str, str] = {}
        self._first_after: dict[str, dict] = {}   # loop taken -> its handover entry, until its first window
        self._probe: dict[str, str] = {}          # topic -> loop taken with no history: its first live sample
        # the links (docs/scaling.md#fleet, "router loss"): remote zids of the open transports, and a count of
        # link losses; a window is confirmed (ledger, state log) by a delivery barrier with no loss in between
        self._links: set[str] = set()
        self._link_gen = 0
        self._lost_at: float | None = None       # monotonic time of the last link loss
        self._confirmed_at: dict[str, deque] = {}  # loop -> (window, monotonic time confirmed), newest last
        self._unconfirmed: list[tuple[str, int, int, int]] = []   # (loop, window, epoch, link generation) put
        self._confirm_wake = threading.Event()
        self.confirmed_windows = self.unconfirmed_windows = 0
        self.outages: list[dict[str, Any]] = []   # isolated_at_s, reconnected_at_s (newest last)
        self.runner = None
        self.router: FleetRouter | None = None
        self._guard: _Guard | None = None
        self._events: queue.SimpleQueue = queue.SimpleQueue()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        wait_for_peers(session, timeout_s=min(3.0, settle_s) if settle_s > 0 else 0.5)
        if any(r.ok is not None for r in session.liveliness().get(workers_key(prefix, worker_id), timeout=3.0)):
            raise InvalidParameterError(f"--worker-id: {worker_id!r} is already a live member of the fleet on this bus; "
                                        "two members with one id would both hold the same loops")
        self.presence = WorkerPresence(session, worker_id, FLEET_SHARD, _no_loops(config), prefix=prefix,
                                       stats=self._stats, extra=self._document_extra)
        self._ledger_sub = session.declare_subscriber(f"{prefix}/*/window", self._on_result)
        self._live_sub = None
        self._transports = session.info.declare_transport_events_listener(self._on_transport, history=True)
        self._confirmer: threading.Thread | None = None

    # ------------------------------------------------------------ wiring
    def attach(self, runner) -> FleetRouter:
        """The runner to hold loops in; returns the source's sink."""
        self.runner = runner
        self.router = FleetRouter(self._probed(runner.feed, getattr(runner, "feed_many", None)))
        return self.router

    def guard(self, bus):
        if bus is None:
            return None
        self._guard = _Guard(bus, self)
        return self._guard

    def _probed(self, feed, feed_many=None):
        def sink(topic: str, data, receive_time_ns: int | None = None) -> None:
            if self._probe and topic in self._probe:
                self._first_live(topic, data)
            feed(topic, data, receive_time_ns)

        def many(messages: list) -> None:
            if self._probe:
                for topic, data, _ in messages:
                    if topic in self._probe:
                        self._first_live(topic, data)
            if feed_many is not None:
                feed_many(messages)
            else:
                for m in messages:
                    feed(*m)
        sink.feed_many = many          # a burst from the source stays one (feed_burst)
        return sink

    def start(self) -> None:
        """Subscribe to membership, gather the members for ``settle_s``, take this worker's loops; then follow changes."""
        self._live_sub = self.session.liveliness().declare_subscriber(workers_key(self.prefix), self._on_token,
                                                                      history=True)
        self._thread = threading.Thread(target=self._control, name="cpa-fleet", daemon=True)
        self._thread.start()
        self._confirmer = threading.Thread(target=self._confirm_loop, name="cpa-fleet-confirm", daemon=True)
        self._confirmer.start()

    # ------------------------------------------------------------ callbacks (Zenoh threads)
    def _on_token(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        wid = key.split(f"/{WORKERS_CHUNK}/", 1)[-1]
        self._events.put((wid, sample.kind == zenoh.SampleKind.PUT))

    def _on_transport(self, event) -> None:
        """A transport opened or closed: losing a router's, or the last one, is a link loss (its generation + 1)."""
        zid, router = str(event.transport.zid), event.transport.whatami == zenoh.WhatAmI.ROUTER
        with self._lock:
            if event.kind == zenoh.SampleKind.PUT:
                self._links.add(zid)
            else:
                self._links.discard(zid)
                if router or not self._links:
                    self._link_gen += 1
                    self._lost_at = time.monotonic()
        self._events.put((_LINK, event.kind == zenoh.SampleKind.PUT))

    def isolated(self) -> bool:
        """No transport open: nothing this worker publishes gets out, nothing it subscribes to comes in."""
        with self._lock:
            return not self._links

    def _on_result(self, sample: zenoh.Sample) -> None:
        try:
            doc = json.loads(sample.payload.to_bytes())
            got = _claim(doc)
        except (ValueError, RecursionError):
            return
        if got is None:
            return
        loop, claim = got
        end = _end_s(doc)
        with self._lock:
            if end is not None and (self.plant_now_s is None or end > self.plant_now_s):
                self.plant_now_s = end
            w, epoch, owner = claim
            if owner == self.worker_id:      # our own put, delivered locally: it joins the ledger once confirmed
                return
            if _newer(self.ledger.get(loop), claim):
                self.ledger[loop] = claim
            mine = self.epochs.get(loop)
            if mine is None or (epoch, owner) < (mine, self.worker_id):
                return
            self.fenced_by[loop] = f"{owner} epoch {epoch}"
        log.warning("%s: window %d published by %s under epoch %d > ours (%d): giving the loop up", loop, w, owner,
                    epoch, mine)
        self._events.put((None, loop))       # the control thread releases it

    # ------------------------------------------------------------ control thread
    def _control(self) -> None:
        try:
            self._follow()
        except Exception:  # a bug here would leave loops unowned silently: say so loudly
            log.exception("the fleet's membership thread failed; this worker no longer follows the fleet")
            raise

    def _follow(self) -> None:
        members = {self.worker_id}
        fenced: set[str] = set()
        self._gather(members, fenced, self.settle_s)
        if self._stop.is_set():
            return
        self.apply(members, reason="start")
        cut_off = False          # every loop was given up when the links went: take this worker's share again
        with self._lock:
            gen_seen = self._link_gen
        while not self._stop.is_set():
            try:
                ev = self._events.get(timeout=0.2)
            except queue.Empty:
                continue
            changed = self._take_event(ev, members, fenced)
            # gather what else arrives within debounce_s (a restart is a leave and a join; a lost router is
            # every member leaving and the link closing)
            end = time.monotonic() + self.debounce_s
            while (left := end - time.monotonic()) > 0:
                try:
                    changed |= self._take_event(self._events.get(timeout=left), members, fenced)
                except queue.Empty:
                    break
            with self._lock:
                lost_link, gen_seen = self._link_gen != gen_seen, self._link_gen
            if lost_link or self.isolated():
                # A router's link was lost (nothing this worker put since is known to have got out, and its
                # loops' samples have a gap), or no transport is open at all (whether the others died or this
                # worker was cut off cannot be told; taking their loops would only fetch no history and count
                # windows lost). Give everything up; take this worker's share again once a link is up.
                if self.epochs:
                    self._isolate()
                cut_off, fenced = True, set()
                if self.isolated():
                    continue
            if cut_off:
                # A link is back: gather the members that come back with it, then take this worker's share
                # from the last window the bus confirmed and the historian.
                self._gather(members, fenced, self.settle_s)
                if self._stop.is_set() or self.isolated():
                    continue
                with self._lock:
                    if self.outages and self.outages[-1].get("reconnected_at_s") is None:
                        self.outages[-1]["reconnected_at_s"] = time.time()
                self.apply(members, reason="reconnect", fenced=fenced)
                cut_off, fenced = False, set()
                continue
            if changed or fenced:
                self.apply(members, reason="membership", fenced=fenced)
                fenced = set()

    def _gather(self, members: set[str], fenced: set[str], seconds: float) -> None:
        """Take membership events for ``seconds`` (the settle time at start and after a reconnection)."""
        deadline = time.monotonic() + seconds
        while not self._stop.is_set() and (left := deadline - time.monotonic()) > 0:
            try:
                self._take_event(self._events.get(timeout=min(left, 0.2)), members, fenced)
            except queue.Empty:
                pass

    def _isolate(self) -> None:
        """A router's link was lost, or every transport: give up every loop held (a handover, reason ``isolated``)."""
        with self._lock:
            held = sorted(self.epochs)
            self.outages.append({"isolated_at_s": time.time(), "reconnected_at_s": None, "held": len(held),
                                 "rewound": self._rewind(held)})
            del self.outages[:-HANDOVERS_KEPT]
        log.warning("fleet: the link to the router was lost: giving up the %d loop(s) held until a link is back; "
                    "they resume then from the last window the bus confirmed", len(held))
        self._release(held)
        at = time.time()
        with self._lock:
            self.moves.append({"gained": 0, "lost": len(held)})
            self.handovers.append({"at_s": at, "reason": "isolated", "members": sorted(self.members), "joined": [],
                                   "left": [], "gained": 0, "lost": len(held), "held": 0, "gained_loops": [],
                                   "lost_loops": held[:LOOPS_NAMED], "first_window_s": None})
            del self.handovers[:-HANDOVERS_KEPT]

    def _rewind(self, loops: Iterable[str]) -> int:
        """Move our own ledger claims back before the windows confirmed within REPUBLISH_S of the link loss.

        Those may have died in the router; the takeover after the reconnection publishes them again
        (identical copies). Returns how many loops were moved back. Call under the lock.
        """
        if self._lost_at is None:
            return 0
        cutoff, n = self._lost_at - REPUBLISH_S, 0
        for loop in loops:
            claim, seen = self.ledger.get(loop), self._confirmed_at.pop(loop, None)
            if claim is None or claim[2] != self.worker_id or not seen:
                continue
            old = [w for w, t in seen if t <= cutoff]
            safe = max(old) if old else min(w for w, _ in seen) - 1
            if safe < claim[0]:
                n += 1
                if safe >= 0:
                    self.ledger[loop] = (safe, claim[1], claim[2])
                else:
                    del self.ledger[loop]
        return n

    def _take_event(self, ev, members: set[str], fenced: set[str]) -> bool:
        wid, what = ev
        if wid is None:                      # a fence
            fenced.add(what)
            return False
        if wid == _LINK:                     # a transport opened or closed: the control loop reads the state
            return False
        before = set(members)
        if what:
            members.add(wid)
        elif wid != self.worker_id:
            members.discard(wid)
        return members != before

    def apply(self, members: Iterable[str], *, reason: str = "membership", fenced: Iterable[str] = ()) -> dict:
        """Hold exactly the loops ``members`` give this worker: give away the others, take over the new ones."""
        members = set(members) | {self.worker_id}
        fenced = set(fenced)
        with self._lock:
            before = set(self.members)
            self.members = members
            held = set(self.epochs)
        owned = {n for n in self.units if owner_of(n, members) == self.worker_id}
        lost = sorted((held - owned) | (held & fenced))
        # a loop fenced that the members still give this worker is taken again, above the fencer's epoch: the
        # fencer gives it up once it sees this worker (otherwise nobody would hold it until the next change)
        gained = sorted(owned - (held - set(lost)))
        # in the list before the takeover: a window from history may be published before _take returns
        entry = {"at_s": time.time(), "reason": reason, "members": sorted(members),
                 "joined": sorted(members - before), "left": sorted(before - members),
                 "gained": len(gained), "lost": len(lost), "held": len(held),
                 "gained_loops": gained[:LOOPS_NAMED], "lost_loops": lost[:LOOPS_NAMED],
                 "first_window_s": None}
        with self._lock:
            self.moves.append({"gained": len(gained), "lost": len(lost)})
            self.handovers.append(entry)
            del self.handovers[:-HANDOVERS_KEPT]
        if lost:
            self._release(lost)
        if gained:
            self._take(gained, entry, wait_history=reason == "reconnect")
        with self._lock:
            entry["held"] = len(self.epochs)
        log.info("fleet %s: %d member(s); took %d loop(s), gave away %d; holding %d", reason, len(members),
                 len(gained), len(lost), len(self.epochs))
        return entry

    def _release(self, loops: list[str]) -> None:
        with self._lock:
            for loop in loops:
                self.epochs.pop(loop, None)
                self.done.pop(loop, None)
                self._first_after.pop(loop, None)
        for loop in loops:
            self.router.drop(loop, self.topics[loop], held=True)
            for t in self.topics[loop]:
                self._probe.pop(t, None)
            self.presence.release(loop)
        self.runner.remove_loops(loops)

    def _take(self, loops: list[str], entry: dict[str, Any], *, wait_history: bool = False) -> None:
        for loop in loops:
            self.router.start_buffering(loop, self.topics[loop])
        with self._lock:
            known = {k: self.ledger[k] for k in loops if k in self.ledger}
        ask = [k for k in loops if k not in known]
        if ask:   # a newcomer has no ledger: the live buses (the old owners among them) answer
            claims, latest = fleet_claims(self.session, ask, prefix=self.prefix)
            # our own bus answers with what we put, delivered or not: our windows count once confirmed (ledger)
            claims = {k: c for k, c in claims.items() if c[2] != self.worker_id}
            with self._lock:
                if latest is not None and (self.plant_now_s is None or latest > self.plant_now_s):
                    self.plant_now_s = latest
                for k, c in claims.items():
                    known[k] = c
                    if _newer(self.ledger.get(k), c):
                        self.ledger[k] = c
        done, epochs = {}, {}
        for k in loops:
            w, e, _ = known.get(k, (-1, 0, ""))
            w = max(w, self.logged.get(k, -1))
            if w >= 0:
                done[k] = w
            epochs[k] = e + 1
        with self._lock:
            self.done.update(done)
            self.epochs.update(epochs)
            for k in loops:
                self._first_after[k] = entry
        for k in loops:
            self.presence.hold(k, self.units[k], epoch=epochs[k], resumed=done.get(k))
        self.runner.add_loops(loops, routed=False)
        starts, _ = resume_starts(self.config, done)
        for topic, start in self._first_window_starts([k for k in loops if k not in done]).items():
            starts[topic] = min(starts.get(topic, start), start)
        from cpa_stream.bus.history import fetch_history

        history = fetch_history(self.session, starts, timeout_s=self.history_timeout_s) if starts else {}
        if wait_history:
            # after a reconnection the historian may not be back yet (each client retries on its own):
            # ask again for what is missing, up to history_timeout_s
            deadline = time.monotonic() + self.history_timeout_s
            while (missing := {t: starts[t] for t in starts if t not in history}) and not self._stop.is_set() \
                    and time.monotonic() < deadline:
                self._stop.wait(0.2)
                history.update(fetch_history(self.session, missing, timeout_s=self.history_timeout_s))
        cut: dict[str, float] = {}
        readers = {}
        for k in loops:
            for t in self.topics[k]:
                readers.setdefault(t, []).append(k)
        for topic, s in history.items():
            self.runner.pipeline.feed_units(readers.get(topic, []), topic, s)
            self.history_samples += len(s) * len(readers.get(topic, []))
            cut[topic] = float(s.t[-1])
        for k in done:
            if not any(t in history for t in self.topics[k]):
                for t in self.topics[k]:
                    self._probe[t] = k      # no history at all: the first live sample says what is lost
        missing = sorted(set(starts) - set(history))
        if missing:
            log.warning("no history for %d topic(s) (e.g. %s): the windows of the loops taken over since their "
                        "last published one are lost and reported", len(missing), missing[0])

        def feed_buffered(loop: str, topic: str, buf: list) -> None:
            edge = cut.get(topic)
            for data, _ns in buf:
                s = _after(data, edge)
                if s is not None:
                    self.runner.pipeline.feed_units([loop], topic, s)

        self.router.go_live({k: self.topics[k] for k in loops}, feed_buffered, self.runner.pipeline.route)

    def _first_window_starts(self, loops: list[str]) -> dict[str, float]:
        """History for loops taken before any window of theirs was published (the old owner was filling the first).

        Once the fleet has published anything, plant time is known (the latest window end on the bus):
        such a loop's samples are fetched from the last window start at least ``window + hop`` samples
        before it, so the window the old owner was filling is not lost. Before that (a fleet starting
        fresh) it starts live, like a fresh worker.
        """
        with self._lock:
            now = self.plant_now_s
        if now is None:
            return {}
        starts: dict[str, float] = {}
        for k in loops:
            u = self.units[k]
            hop_s = u.hop * u.ts_s
            back = now - (u.window + u.hop) * u.ts_s - float(u.t0_s)
            start = float(u.t0_s) + max(0.0, math.floor(back / hop_s)) * hop_s
            for t in self.topics[k]:
                starts[t] = min(starts.get(t, start), start)
        return starts

    def _first_live(self, topic: str, data) -> None:
        loop = self._probe.pop(topic, None)
        if loop is None:
            return
        for t in self.topics[loop]:
            self._probe.pop(t, None)
        try:
            s = data if isinstance(data, Samples) else decode_samples(bytes(data))
        except PayloadError:
            return
        if len(s):
            n = unreachable_windows(self.units[loop], self.done.get(loop, -1), float(s.t.min()))
            if n:
                with self._lock:
                    self.lost_windows[loop] = self.lost_windows.get(loop, 0) + n
                log.warning("%s: %d window(s) after window %d cannot be computed (no history)", loop, n,
                            self.done.get(loop, -1))

    # ------------------------------------------------------------ publishing
    def on_record(self, loop: str, record: dict) -> None:
        """After each window the runner handed to the bus: presence, first window after a takeover, state log."""
        with self._lock:
            if loop not in self.epochs or record["window"] <= self.done.get(loop, -1):
                return
            taken = self._first_after.pop(loop, None)
            if taken is not None and taken["first_window_s"] is None:
                taken["first_window_s"] = time.time() - taken["at_s"]
        self.presence.note(loop, record, self._verdict(record))
        if self._guard is None:              # no results bus (--no-results): the state log still follows
            self._sent(loop, record["window"], self.epochs.get(loop, 0))

    # ------------------------------------------------------------ confirmation
    def _sent(self, loop: str, window: int, epoch: int, gen: int | None = None) -> None:
        """A window was put (under link generation ``gen``): the confirmer checks that it got out."""
        with self._lock:
            self._unconfirmed.append((loop, window, epoch, self._link_gen if gen is None else gen))
        self._confirm_wake.set()

    def _confirm_loop(self) -> None:
        while not self._stop.is_set():
            self._confirm_wake.wait(0.5)
            self._confirm_wake.clear()
            self.confirm()

    def confirm(self) -> int:
        """One delivery barrier for every window put so far; returns how many it confirmed.

        A window is confirmed when a barrier sent after its put comes back with no link lost in between
        (:func:`~cpa_stream.bus.worker.delivery_barrier`, which cannot tell by itself: with no router it
        returns at once). Confirmed windows enter the ledger and the ``--state`` log; a window put under
        a link that was lost is never confirmed: the takeover after the reconnection publishes it again
        (the same key and assessment, a higher epoch).
        """
        with self._lock:
            batch, self._unconfirmed = self._unconfirmed, []
            gen, linked = self._link_gen, bool(self._links)
        if not batch:
            return 0
        ok = linked and delivery_barrier(self.session, self.prefix, self.barrier_timeout_s)
        done = []
        with self._lock:
            ok = ok and self._link_gen == gen
            retry = []
            for loop, w, epoch, g in batch:
                if ok and g == gen:
                    done.append((loop, w))
                    self._confirmed_at.setdefault(loop, deque(maxlen=_CONFIRMED_KEPT)).append((w, time.monotonic()))
                    claim = (w, epoch, self.worker_id)
                    if _newer(self.ledger.get(loop), claim):
                        self.ledger[loop] = claim
                elif not ok and g == self._link_gen and self._links:
                    retry.append((loop, w, epoch, g))          # the same link, no answer yet: ask again
                else:
                    self.unconfirmed_windows += 1             # put under a lost link: republished on return
            self._unconfirmed[:0] = retry
            self.confirmed_windows += len(done)
        if self.state is not None:
            for loop, w in done:
                self.state.record(loop, w)
        if retry:
            log.warning("%d window(s): no round trip through the bus within %.1f s; asking again", len(retry),
                        self.barrier_timeout_s)
        return len(done)

    # ------------------------------------------------------------ reporting
    def _document_extra(self) -> dict[str, Any]:
        with self._lock:
            return {"members": sorted(self.members), "handovers": [dict(h) for h in self.handovers[-10:]],
                    "lost_windows": dict(self.lost_windows), "loops_digest": self.loops_digest}

    def _stats(self) -> dict[str, Any]:
        if self.runner is None:
            return {}
        return {**pipeline_counts(self.runner.pipeline.stats()), "history_samples": self.history_samples,
                "foreign_messages": self.router.foreign if self.router is not None else 0}

    def report(self) -> dict[str, Any]:
        """The ``worker`` object of ``watch --json`` for a fleet worker."""
        with self._lock:
            return {"id": self.worker_id, "shard": FLEET_SHARD, "members": sorted(self.members),
                    "held": sorted(self.epochs), "handovers": [dict(h) for h in self.handovers],
                    "moves": list(self.moves), "lost_windows": dict(self.lost_windows),
                    "history_samples": self.history_samples, "fenced_by": dict(self.fenced_by),
                    "fenced_windows": self._guard.fenced if self._guard else 0,
                    "suppressed_windows": self._guard.suppressed if self._guard else 0,
                    "held_back_windows": self._guard.held_back if self._guard else 0,
                    "confirmed_windows": self.confirmed_windows, "unconfirmed_windows": self.unconfirmed_windows,
                    "outages": [dict(o) for o in self.outages],
                    "foreign_messages": self.router.foreign if self.router is not None else 0}

    def stop(self) -> None:
        """Stop following membership (before the runner is closed: nothing moves during the final flush)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(30)
        if self._confirmer is not None:
            self._confirm_wake.set()
            self._confirmer.join(30)
            self._confirmer = None
        if self._live_sub is not None:
            self._live_sub.undeclare()
            self._live_sub = None

    def close(self) -> None:
        self.stop()
        self.confirm()                       # the windows of the final flush (the runner is closed by now)
        self._transports.undeclare()
        self._ledger_sub.undeclare()
        self.presence.close()
        if self.state is not None:
            self.state.close()


def _no_loops(config: PipelineConfig) -> PipelineConfig:
    from dataclasses import replace

    return replace(config, loops=[], groups=[])


def _after(data, edge: float | None):
    """The samples of one message later than ``edge`` (all of them when None); None when nothing is left.

    A payload that does not decode is passed on whole: the pipeline counts and reports it.
    """
    if edge is None:
        return data
    try:
        s = data if isinstance(data, Samples) else decode_samples(bytes(data))
    except PayloadError:
        return data
    keep = s.t > edge
    if not keep.any():
        return None
    return s if keep.all() else Samples(s.t[keep], s.v[keep], None if s.q is None else s.q[keep])
