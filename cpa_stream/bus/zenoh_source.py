"""Zenoh → pipeline: subscribe the configured keys (or key expressions) and feed what arrives.

:class:`ZenohSource` declares one subscriber per key and hands every received
``PUT`` to a sink ``sink(topic, payload_bytes, receive_time_ns)`` — normally
:meth:`cpa_stream.stream.Pipeline.feed`, which decodes, aligns and counts
(bad payloads, unknown topics, gaps … are the pipeline's business).

Decisions:

* **Never stall Zenoh.** ``handler="fifo"`` (default) gives each subscriber a
  large ``FifoChannel``, filled by Zenoh's receive thread without the GIL and
  drained by one thread per subscriber that feeds the sink. Back-pressure is
  *not* lossless in Zenoh: a router that cannot push a ``BLOCK`` message to us
  for ``transport/link/tx/queue/congestion_control/block/wait_before_close``
  (5 s by default, the *sender's* setting) closes the transport ("Unable to
  push non droppable network message … Closing transport!") and whatever was
  in flight is lost. ``handler="callback"`` runs the sink (decoding, alignment,
  windows) on the receive thread behind the GIL, which under CPU load stalls
  the socket long enough for that (docs/performance-notes.md#zenoh-receive-path). The
  FIFO absorbs such bursts: ``capacity`` messages per subscriber (a full FIFO
  blocks Zenoh again — sustained overload — it never discards; a
  ``RingChannel`` would). ``handler="callback"`` remains for tests and tiny
  sinks.
* **Exactly once.** Keys may overlap (``plant/**`` next to the configured
  ``plant/a/L1/y``): each sample is taken only by the first subscriber, in
  ``keys`` order, whose key expression includes its key.
* **Bursts.** Each pump thread takes whatever is waiting in its FIFO (up to
  ``burst`` samples, :data:`BURST_MAX` by default, ``try_recv`` after a blocking
  ``recv``) and hands it over as one burst: ``sink.feed_many(messages)`` where the
  sink has it (:meth:`cpa_stream.stream.Pipeline.feed_many`, which decodes and
  aligns a burst at a fraction of the per-message cost), else the sink once per
  message (:func:`feed_burst`). A lone sample is handed over at once: a burst
  never waits to fill. A sink error counts once per burst.
* **Receive time** is ``time.time_ns()`` when the sample (or its burst) is handed to the sink.
* **Only samples are acted on.** ``DELETE`` samples carry no data: counted, not fed.
* **Shutdown** (:meth:`stop`): subscribers are undeclared, FIFOs drained (what
  was received is fed), and later callbacks are refused and counted
  (``after_stop``) instead of reaching a closed pipeline.
* :meth:`switch` swaps the sink atomically after feeding it a backlog first
  (``watch`` without a configuration buffers while it discovers the loops).

Examples
--------
>>> from cpa_stream.bus.zenoh_session import make_config, open_session
>>> got = []
>>> with open_session(make_config("peer", listen=["tcp/127.0.0.1:0"], connect=[])) as s:
...     with ZenohSource(s, lambda topic, data, ns: got.append((topic, data)), ["plant/a/L1/y"]) as src:
...         s.put("plant/a/L1/y", b'{"t":0,"v":1}')
...         _ = src.wait_for(1, timeout_s=5)
>>> got, src.stats.messages
([('plant/a/L1/y', b'{"t":0,"v":1}')], 1)
"""
from __future__ import annotations

import functools
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Literal

import zenoh

from cpa_stream.errors import InvalidParameterError

__all__ = ["ZenohSource", "SourceStats", "Sink", "FIFO_CAPACITY", "BURST_MAX", "keys_for_config", "feed_burst"]

#: ``sink(topic, payload_bytes, receive_time_ns)``
Sink = Callable[[str, bytes, int], None]
FIFO_CAPACITY = 100_000
#: Most samples a pump thread takes from its FIFO for one burst (what waits there, never waited for). 1024
#: 5-sample messages are ~0.2 s of a 25 000-loop plant's traffic: one message per loop, the alignment and
#: the windows of each loop still one step, but the decode and the grid slots one pass for all of them.
BURST_MAX = 1024
Handler = Literal["callback", "fifo"]


@dataclass(frozen=True)
class SourceStats:
    """What a :class:`ZenohSource` received.

    Attributes
    ----------
    messages, payload_bytes : int
        ``PUT`` samples handed to the sink, and their payload bytes.
    deletes : int
        ``DELETE`` samples (no data; counted, not fed).
    after_stop : int
        Samples that arrived while stopping, after the sink was closed (counted, not fed).
    sink_errors : int
        Times the sink raised (logged; the source keeps running).
    per_topic : dict
        Messages per topic.
    """

    messages: int = 0
    payload_bytes: int = 0
    deletes: int = 0
    after_stop: int = 0
    sink_errors: int = 0
    per_topic: dict[str, int] = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"messages": self.messages, "payload_bytes": self.payload_bytes, "deletes": self.deletes,
                "after_stop": self.after_stop, "sink_errors": self.sink_errors, "per_topic": dict(self.per_topic)}


def feed_burst(sink, messages: list) -> None:
    """Hand ``messages`` ``[(topic, data, receive_time_ns), …]`` to ``sink``: in one call where it takes
    bursts (``sink.feed_many``), else one call per message."""
    many = getattr(sink, "feed_many", None)
    if many is not None:
        many(messages)
    else:
        for m in messages:
            sink(*m)


def keys_for_config(config) -> list[str]:
    """Every topic a :class:`~cpa_stream.config.PipelineConfig` reads (sorted, unique)."""
    return sorted({topic for unit in config.units for topic in unit.signals.values()})


class ZenohSource:
    """Subscribe ``keys`` on ``session`` and feed every received sample to ``sink``.

    Parameters
    ----------
    session : zenoh.Session
    sink : callable
        ``sink(topic, payload_bytes, receive_time_ns)``.
    keys : sequence of str
        Concrete keys and/or key expressions (``plant/**``), one subscriber each.
    handler : {"callback", "fifo"}
        See the module docstring.
    capacity : int
        FIFO capacity per subscriber (``handler="fifo"``).
    burst : int
        Most samples handed over as one burst (``handler="fifo"``; 1: one by one).
    """

    def __init__(self, session: zenoh.Session, sink: Sink, keys: Sequence[str] | str, *,
                 handler: Handler = "fifo", capacity: int = FIFO_CAPACITY, burst: int = BURST_MAX):
        keys = [keys] if isinstance(keys, str) else list(keys)
        if not keys:
            raise InvalidParameterError("keys: expected at least one key expression to subscribe, got none")
        if handler not in ("callback", "fifo"):
            raise InvalidParameterError(f"handler: expected 'callback' or 'fifo', got {handler!r}")
        if capacity < 1:
            raise InvalidParameterError(f"capacity: expected a positive FIFO size, got {capacity!r}")
        if burst < 1:
            raise InvalidParameterError(f"burst: expected a positive number of samples, got {burst!r}")
        self.session, self.keys, self.handler, self.capacity = session, keys, handler, int(capacity)
        self.burst = int(burst)
        self._sink = sink
        self._lock = threading.Lock()
        self._arrived = threading.Condition(self._lock)
        self._closed = False
        self._subs: list = []
        self._pumps: list[threading.Thread] = []
        self._n = self._bytes = self._deletes = self._after = self._errors = 0
        self._per_topic: Counter = Counter()
        self._exprs: list = []
        self._owners: dict[str, int] = {}

    # ------------------------------------------------------------ lifecycle
    def start(self) -> ZenohSource:
        """Declare the subscribers (idempotent)."""
        if self._subs:
            return self
        try:
            self._exprs = [zenoh.KeyExpr(k) for k in self.keys]
            # A concrete key includes only itself: look those up in a dict, scan only the wildcard ones
            # (a scan of 10 000 configured keys per new topic took minutes at plant scale).
            self._exact = {}
            for i, k in enumerate(self.keys):
                if not any(c in k for c in "*$"):
                    self._exact.setdefault(k, i)
            self._wild = [(i, e) for i, (k, e) in enumerate(zip(self.keys, self._exprs)) if any(c in k for c in "*$")]
        except zenoh.ZError as exc:
            raise InvalidParameterError(f"keys: expected valid Zenoh key expressions, got {self.keys!r} ({exc})") from exc
        for index, key in enumerate(self.keys):
            take = functools.partial(self._take, index)
            try:
                if self.handler == "callback":
                    self._subs.append(self.session.declare_subscriber(key, take))
                else:
                    sub = self.session.declare_subscriber(key, zenoh.handlers.FifoChannel(self.capacity))
                    self._subs.append(sub)
                    pump = threading.Thread(target=self._pump,
                                            args=(sub.handler, take, functools.partial(self._take_many, index)),
                                            daemon=True, name=f"cpa-zenoh-{key}")
                    pump.start()
                    self._pumps.append(pump)
            except zenoh.ZError as exc:
                raise InvalidParameterError(f"keys: {key!r} is not a valid Zenoh key expression ({exc})") from exc
        return self

    def stop(self, timeout_s: float = 10.0) -> SourceStats:
        """Undeclare, feed what is still queued, then refuse (and count) anything later."""
        for sub in self._subs:
            sub.undeclare()          # FIFO channels close once drained: the pumps end
        for pump in self._pumps:
            pump.join(timeout_s)
        with self._lock:
            self._closed = True
        self._subs, self._pumps = [], []
        return self.stats

    def __enter__(self) -> ZenohSource:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def switch(self, sink: Sink, backlog: Iterable[tuple[str, bytes, int]] = ()) -> None:
        """Feed ``backlog`` to ``sink``, then make it the sink, with no sample in between."""
        with self._lock:
            for topic, data, ns in backlog:
                sink(topic, data, ns)
            self._sink = sink

    # ------------------------------------------------------------ receiving
    def _owner(self, topic: str) -> int:
        owner = self._owners.get(topic)
        if owner is None:
            exact = self._exact.get(topic, len(self.keys))
            owner = next((i for i, e in self._wild if i < exact and e.includes(topic)), exact)
            owner = -1 if owner == len(self.keys) else owner
            self._owners[topic] = owner
        return owner

    def _take(self, index: int, sample: zenoh.Sample) -> None:
        topic = str(sample.key_expr)
        if len(self._exprs) > 1 and self._owner(topic) not in (index, -1):
            return                          # another subscriber of ours takes this key
        if sample.kind == zenoh.SampleKind.DELETE:
            with self._lock:
                self._deletes += 1
            return
        data = sample.payload.to_bytes()
        with self._arrived:
            if self._closed:
                self._after += 1
                return
            self._n += 1
            self._bytes += len(data)
            self._per_topic[topic] += 1
            try:
                self._sink(topic, data, time.time_ns())
            except Exception:  # a sink failure must not kill Zenoh's receive thread
                self._errors += 1
                import logging

                logging.getLogger(__name__).exception("sink raised on %s", topic)
            self._arrived.notify_all()

    def _take_many(self, index: int, samples: list) -> None:
        """:meth:`_take` for a burst: the same filtering and counting, one sink call (:func:`feed_burst`)."""
        items, deletes = [], 0
        several = len(self._exprs) > 1
        for sample in samples:
            topic = str(sample.key_expr)
            if several and self._owner(topic) not in (index, -1):
                continue
            if sample.kind == zenoh.SampleKind.DELETE:
                deletes += 1
                continue
            items.append((topic, sample.payload.to_bytes()))
        with self._arrived:
            self._deletes += deletes
            if self._closed:
                self._after += len(items)
                return
            if not items:
                return
            self._n += len(items)
            for topic, data in items:
                self._bytes += len(data)
                self._per_topic[topic] += 1
            ns = time.time_ns()
            try:
                feed_burst(self._sink, [(topic, data, ns) for topic, data in items])
            except Exception:  # a sink failure must not kill the pump
                self._errors += 1
                import logging

                logging.getLogger(__name__).exception("sink raised on a burst of %d samples", len(items))
            self._arrived.notify_all()

    def _pump(self, handler, take, take_many) -> None:
        while True:
            try:
                sample = handler.recv()
            except zenoh.ZError:  # channel closed and empty: the subscriber was undeclared
                return
            burst = [sample]
            while len(burst) < self.burst:          # what is waiting already: never wait for more
                try:
                    more = handler.try_recv()
                except zenoh.ZError:
                    break
                if more is None:
                    break
                burst.append(more)
            if len(burst) == 1:
                take(sample)
            else:
                take_many(burst)

    # ------------------------------------------------------------ counts
    @property
    def stats(self) -> SourceStats:
        with self._lock:
            return SourceStats(self._n, self._bytes, self._deletes, self._after, self._errors, dict(self._per_topic))

    def wait_for(self, messages: int, timeout_s: float) -> bool:
        """Block until ``messages`` samples were fed in total; False on timeout."""
        with self._arrived:
            return self._arrived.wait_for(lambda: self._n >= messages, timeout=timeout_s)
