"""Window results on the bus (docs/formats.md#results-on-the-bus): ``put`` on ``cpa/<loop>/<index>``, answer ``get`` on ``cpa/**``.

Each assessed window is published as UTF-8 JSON (``application/json``) on:

``cpa/<loop>/harris``
    ``{"loop", "window", "start_s", "end_s", "n", "stationary", "order", "model",
    "xi", "eta", "bias", "se", "ci", ...}`` (the window record's ``harris`` object plus
    the window's identity);
``cpa/<loop>/settling_time``
    the same identity plus the window record's ``settling_time`` object (``value``, ``ci`` …);
``cpa/<loop>/window``
    the whole record (:meth:`WindowResult.to_dict`, the window record of docs/formats.md#window-record under
    ``assessment``), incomplete windows and their flags included.

A queryable on ``cpa/**`` answers every ``get`` with the latest payload of each
stored key the query's key expression intersects, replying with that *concrete*
key (not ``query.key_expr``, which may hold wildcards). It is not a storage: a ``put`` by
anyone else on ``cpa/**`` is never subscribed to, and a query's payload or
parameters are ignored — the bus can read results, never change them.

What is stored is indexed by loop and by index, so a ``get`` costs what it
answers, not what is stored: a concrete key is one dict lookup,
``cpa/<loop>/**`` or ``cpa/<loop>/*`` looks up one loop, ``cpa/*/<index>``
(e.g. ``cpa/*/window``, asked by a resuming worker) walks that index's
documents only, ``cpa/**`` walks everything. Any other selector, and any key
whose loop or index is not a plain chunk (a verbatim ``@`` chunk, a wildcard,
a ``/``), is matched with Zenoh's own ``KeyExpr.intersects``
(:meth:`ResultsBus.matching`).

Documents go out with ``session.put`` (reliable, congestion control BLOCK),
not a publisher declared per key: declaring slows as more are declared and a
session holding 30 000 publishers makes every wildcard ``get`` slower in Zenoh's
routing (docs/performance-notes.md#zenoh-publishing-and-subscribing).

Examples
--------
>>> from cpa_stream.bus.zenoh_session import make_config, open_session
>>> with open_session(make_config("peer", listen=["tcp/127.0.0.1:0"], connect=[])) as s:
...     with ResultsBus(s) as bus:
...         key = bus.publish("FIC101", "harris", {"xi": 1.5})
...         replies = [str(r.ok.key_expr) for r in s.get("cpa/**", timeout=2) if r.ok is not None]
>>> key, replies
('cpa/FIC101/harris', ['cpa/FIC101/harris'])
"""
from __future__ import annotations

import json
import logging
import threading
from typing import Any

import zenoh

from cpa_stream.errors import InvalidParameterError

__all__ = ["ResultsBus", "result_documents", "DEFAULT_RESULTS_PREFIX"]

DEFAULT_RESULTS_PREFIX = "cpa"
log = logging.getLogger(__name__)

_IDENTITY = ("loop", "window", "start_s", "end_s", "n", "stationary", "order", "model", "seed", "complete")


def _plain(chunk: str) -> bool:
    """One chunk that ``*`` matches and that matches only itself: no ``/``, no wildcard, not verbatim (``@``)."""
    return bool(chunk) and not chunk.startswith("@") and not any(c in chunk for c in "/*$")


def result_documents(record: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """``{index: JSON document}`` for one :meth:`WindowResult.to_dict` record.

    Examples
    --------
    >>> docs = result_documents({"loop": "L1", "window": 3, "complete": False, "assessment": None})
    >>> sorted(docs), docs["window"]["window"]
    (['window'], 3)
    """
    out = {"window": record}
    a = record.get("assessment")
    if a:
        ident = {k: a.get(k, record.get(k)) for k in _IDENTITY}
        ident.update(loop=record.get("loop"), window=record.get("window"), seed=record.get("seed"),
                     complete=record.get("complete"))
        out["harris"] = {**ident, **a["harris"]}
        out["settling_time"] = {**ident, **a["settling_time"]}
    return out


class ResultsBus:
    """Publisher of window results plus the ``cpa/**`` queryable of the latest ones.

    Parameters
    ----------
    session : zenoh.Session
    prefix : str
        First key level (default ``cpa``).
    """

    def __init__(self, session: zenoh.Session, prefix: str = DEFAULT_RESULTS_PREFIX):
        if not prefix or any(c in prefix for c in "*$?#") or prefix.startswith("/") or prefix.endswith("/"):
            raise InvalidParameterError(f"prefix: expected a plain key expression chunk like 'cpa', got {prefix!r}")
        self.session, self.prefix = session, prefix
        self._lock = threading.Lock()
        self.latest: dict[str, bytes] = {}
        self._pre = prefix.split("/")
        self._by_loop: dict[str, dict[str, bytes]] = {}   # plain loop chunk -> {key: payload}
        self._by_index: dict[str, dict[str, bytes]] = {}  # plain index chunk -> {key: payload}
        self._irregular: dict[str, bytes] = {}            # keys the shapes above cannot answer: always intersected
        self.published = self.queries = self.replies = 0
        self._queryable = session.declare_queryable(f"{prefix}/**", self._on_query)

    def publish(self, loop: str, index: str, doc: dict[str, Any]) -> str:
        """Put ``doc`` (JSON, NaN refused) on ``<prefix>/<loop>/<index>``; remember it for ``get``."""
        key = f"{self.prefix}/{loop}/{index}"
        data = json.dumps(doc, allow_nan=False, separators=(",", ":")).encode()
        with self._lock:
            self._store(loop, index, key, data)
            self.published += 1
        # session.put, not one declared publisher per key: declaring slows with every key declared
        # (docs/performance-notes.md#zenoh-publishing-and-subscribing).
        # Reliable is Zenoh's default; BLOCK so that no result is dropped under congestion.
        self.session.put(key, data, encoding=zenoh.Encoding.APPLICATION_JSON,
                         congestion_control=zenoh.CongestionControl.BLOCK)
        return key

    def publish_record(self, record: dict[str, Any]) -> list[str]:
        """Publish every document of one window record (see :func:`result_documents`)."""
        return [self.publish(record["loop"], index, doc) for index, doc in result_documents(record).items()]

    def _store(self, loop: str, index: str, key: str, data: bytes) -> None:
        self.latest[key] = data
        if _plain(loop) and _plain(index):
            self._by_loop.setdefault(loop, {})[key] = data
            self._by_index.setdefault(index, {})[key] = data
        else:
            self._irregular[key] = data

    def matching(self, selector: str | zenoh.KeyExpr) -> list[tuple[str, bytes]]:
        """``[(key, payload), …]`` a ``get`` on ``selector`` is answered with: every stored key it intersects.

        The same set as ``[(k, v) for k, v in latest.items() if KeyExpr(k).intersects(selector)]``, found through
        the loop / index dicts for the shapes listed in the module docstring.

        Examples
        --------
        >>> from cpa_stream.bus.zenoh_session import make_config, open_session
        >>> with open_session(make_config("peer", listen=["tcp/127.0.0.1:0"], connect=[])) as s:
        ...     with ResultsBus(s) as bus:
        ...         _ = [bus.publish(loop, i, {}) for loop in ("A", "B") for i in ("harris", "window")]
        ...         [k for k, _ in bus.matching("cpa/*/window")], [k for k, _ in bus.matching("cpa/A/*")]
        (['cpa/A/window', 'cpa/B/window'], ['cpa/A/harris', 'cpa/A/window'])
        """
        ke = selector if isinstance(selector, zenoh.KeyExpr) else zenoh.KeyExpr(selector)
        with self._lock:
            hits = self._indexed(ke)
            if hits is None:  # not a shape the index answers
                return [(k, v) for k, v in self.latest.items() if zenoh.KeyExpr(k).intersects(ke)]
            return hits + [(k, v) for k, v in self._irregular.items() if zenoh.KeyExpr(k).intersects(ke)]

    def _indexed(self, ke: zenoh.KeyExpr) -> list[tuple[str, bytes]] | None:
        """Plain keys matching ``ke`` from the dicts, or None when ``ke`` needs a scan (call under the lock)."""
        text = str(ke)
        if "*" not in text:  # concrete: intersects means equal
            data = None if text in self._irregular else self.latest.get(text)
            return [] if data is None else [(text, data)]
        chunks, n = text.split("/"), len(self._pre)
        if chunks[:n] != self._pre or len(chunks) <= n:
            return None
        head, rest = chunks[n], chunks[n + 1:]
        if "*" not in head:  # one loop: its few keys
            keys = self._by_loop.get(head, {})
            if rest in (["*"], ["**"]):
                return list(keys.items())
            return [(k, v) for k, v in keys.items() if zenoh.KeyExpr(k).intersects(ke)]
        if head == "*" and len(rest) == 1 and "*" not in rest[0]:  # one index across loops
            return list(self._by_index.get(rest[0], {}).items())
        if head == "**" and not rest:
            if not self._irregular:
                return list(self.latest.items())
            return [(k, v) for k, v in self.latest.items() if k not in self._irregular]
        return None

    def _on_query(self, query: zenoh.Query) -> None:
        # Answer from memory only; whatever the query carries (payload, parameters) is not acted on.
        hits = self.matching(query.key_expr)
        with self._lock:
            self.queries += 1
        for key, data in hits:
            try:
                query.reply(key, data, encoding=zenoh.Encoding.APPLICATION_JSON)
                with self._lock:
                    self.replies += 1
            except zenoh.ZError as exc:  # the querier went away
                log.debug("reply to %s failed: %s", query.key_expr, exc)

    def close(self) -> None:
        self._queryable.undeclare()

    def __enter__(self) -> ResultsBus:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
