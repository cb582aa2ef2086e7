"""Say so when nobody is on the other end: publishers without subscribers, recorders without publishers.

Zenoh never fails a ``put`` that nobody receives, and a subscriber that nobody
publishes to just waits: a publisher and a recorder started with endpoints that
never meet run to the end and report success. Every publisher and recorder of
cpa-stream therefore warns once, after a grace period (``--match-grace``,
default :data:`DEFAULT_GRACE_S`), when nothing is matched:

* publishers (:class:`MatchTracker`): no declared publisher's
  ``matching_status.matching`` (the status object itself is always
  truthy) was ever true; at the end they also list the topics that never had a
  subscriber (:meth:`MatchTracker.close`);
* recorders (:func:`recorder_alone_message`): no message arrived; the warning
  says whether any peer or router is connected at all.

Examples
--------
>>> from cpa_stream.bus.zenoh_session import make_config, open_session
>>> with open_session(make_config("peer", listen=["tcp/127.0.0.1:0"], connect=[])) as s:
...     pub = s.declare_publisher("plant/a/L1/y")
...     with MatchTracker(grace_s=60, what="test") as tracker:
...         tracker.add("plant/a/L1/y", pub)
...     pub.undeclare()
>>> tracker.unmatched
('plant/a/L1/y',)
"""
from __future__ import annotations

import logging
import threading
import time

import zenoh

from cpa_stream.bus.endpoints import DEFAULT_GRACE_S, DEFAULT_ROUTER_ENDPOINT

__all__ = ["DEFAULT_GRACE_S", "MatchTracker", "connected_peers", "wait_for_peers", "recorder_alone_message"]

log = logging.getLogger(__name__)
_POLL_S = 0.25


def connected_peers(session: zenoh.Session) -> int:
    """Peers plus routers this session has a transport to right now."""
    info = session.info
    return len(list(info.peers_zid())) + len(list(info.routers_zid()))


def wait_for_peers(session: zenoh.Session, timeout_s: float, quiet_s: float = 0.3) -> int:
    """Peers and routers connected once no new one came for ``quiet_s`` (gossip settled); 0 if none in ``timeout_s``.

    A ``get`` sent right after ``zenoh.open`` may leave before the peers' queryables are known and come
    back empty; commands whose answer depends on who is out there (``status``, a bus resume) wait here first.
    """
    deadline = time.monotonic() + timeout_s
    seen, changed = 0, time.monotonic()
    while (now := time.monotonic()) < deadline:
        n = connected_peers(session)
        if n != seen:
            seen, changed = n, now
        elif seen and now - changed >= quiet_s:
            break
        time.sleep(0.02)
    return seen


def recorder_alone_message(session: zenoh.Session, key_expr: str, grace_s: float) -> str:
    """The warning of a subscriber that received nothing within ``grace_s``."""
    peers = connected_peers(session)
    if peers == 0:
        return (f"no message on {key_expr!r} after {grace_s:g} s and no Zenoh peer connected: nobody publishes to "
                f"this session (publishers connect to {DEFAULT_ROUTER_ENDPOINT} by default; check -e/-l)")
    return f"{peers} Zenoh peer(s) connected, but no message on {key_expr!r} after {grace_s:g} s"


class MatchTracker:
    """Watch the publishers of one run; warn once after ``grace_s`` if none has a subscriber.

    Parameters
    ----------
    grace_s : float
        Seconds before the warning (``<= 0``: only the end-of-run list).
    what : str
        Who is publishing, for the message (``"cpa-stream simulate"``).
    """

    def __init__(self, grace_s: float = DEFAULT_GRACE_S, what: str = "publisher"):
        self.grace_s, self.what = float(grace_s), what
        self._lock = threading.Lock()
        self._pubs: dict[str, zenoh.Publisher] = {}
        self._matched: set[str] = set()
        self._stop = threading.Event()
        self.warned = False
        self.unmatched: tuple[str, ...] = ()
        self._thread = threading.Thread(target=self._run, daemon=True, name="cpa-match-tracker")

    def __enter__(self) -> MatchTracker:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def add(self, topic: str, pub: zenoh.Publisher) -> None:
        with self._lock:
            self._pubs[topic] = pub

    def _poll(self) -> bool:
        """Note every publisher matched now; True when any ever was."""
        with self._lock:
            for topic, pub in self._pubs.items():
                if topic not in self._matched and pub.matching_status.matching:
                    self._matched.add(topic)
            return bool(self._matched)

    def _run(self) -> None:
        waited = 0.0
        while not self._stop.wait(_POLL_S):
            waited += _POLL_S
            matched = self._poll()
            if not self.warned and self.grace_s > 0 and waited >= self.grace_s and not matched:
                self.warned = True
                with self._lock:
                    n = len(self._pubs)
                log.warning("%s: no subscriber matched any of %d key(s) after %g s: the messages go nowhere "
                            "(record / watch listen on %s by default; is one running? check -e/-l)",
                            self.what, n, self.grace_s, DEFAULT_ROUTER_ENDPOINT)

    def close(self) -> tuple[str, ...]:
        """Stop watching (before the publishers are undeclared); the topics that never had a subscriber."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(5)
        self._poll()
        with self._lock:
            self.unmatched = tuple(sorted(set(self._pubs) - self._matched))
        return self.unmatched
