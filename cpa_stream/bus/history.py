"""Sample history over Zenoh queries: what a restarted worker asks the plant historian for.

A worker that was down missed the samples of its loops. To resume without a
lost window it asks, per topic, for the samples from the start of the first
window it has not published (:mod:`cpa_stream.bus.worker`), with the
selector parameter Zenoh storages use for time ranges::

    get("plant/area1/FIC101/y?_time=[<start_s>..<end_s>]")     # end optional: "[<start_s>..]"

``start_s`` / ``end_s`` are plant time in seconds (floats), the range is
half-open ``[start_s, end_s)``. The answer is one or more replies on the topic's
own key, each a batch payload (docs/formats.md#sample-payload); the worker concatenates them.

:class:`HistoryServer` is the answering side, for a synthetic historian (the
tests' and benchmarks' publisher fleet) or a gateway in front of a real one: it
keeps the last ``capacity`` samples per topic in memory and answers from them.
It is read-only like the results bus: it never subscribes to anything, a
query's payload is ignored. (A plant that runs a Zenoh storage on ``plant/**``
answers the same queries itself.)

Examples
--------
>>> import numpy as np
>>> from cpa_stream.bus.zenoh_session import make_config, open_session
>>> with open_session(make_config("peer", listen=["tcp/127.0.0.1:0"], connect=[])) as s:
...     with HistoryServer(s, "plant/**") as hist:
...         hist.add("plant/a/L1/y", np.arange(10.0), np.arange(10.0) * 2)
...         got = fetch_history(s, {"plant/a/L1/y": 7.0}, timeout_s=5)
>>> got["plant/a/L1/y"].t.tolist(), got["plant/a/L1/y"].v.tolist()
([7.0, 8.0, 9.0], [14.0, 16.0, 18.0])
"""
from __future__ import annotations

import logging
import math
import threading
from collections.abc import Mapping

import numpy as np
import zenoh

from cpa_stream.errors import InvalidParameterError, PayloadError
from cpa_stream.payload import Samples, decode_samples, encode_samples

__all__ = ["HistoryServer", "fetch_history", "time_range", "parse_time_range"]

log = logging.getLogger(__name__)


def time_range(start_s: float, end_s: float | None = None) -> str:
    """The ``_time`` parameter value for ``[start_s, end_s)`` (``repr`` keeps every bit of the float)."""
    return f"[{float(start_s)!r}..{'' if end_s is None else repr(float(end_s))}]"


def parse_time_range(text: str | None) -> tuple[float, float]:
    """``"[a..b]"`` → ``(a, b)``, open ends as ``-inf`` / ``inf``; None (no parameter) is everything.

    Examples
    --------
    >>> parse_time_range("[1.5..]"), parse_time_range(None)
    ((1.5, inf), (-inf, inf))
    """
    if text is None:
        return -math.inf, math.inf
    body = text.strip()
    try:
        if not (body.startswith("[") and body.endswith("]")) or body.count("..") != 1:
            raise ValueError
        a, b = (x.strip() for x in body[1:-1].split(".."))
        lo, hi = float(a) if a else -math.inf, float(b) if b else math.inf
        if math.isnan(lo) or math.isnan(hi):
            raise ValueError
    except ValueError:
        raise InvalidParameterError(f"_time: expected [start_s..end_s] in plant seconds, got {text!r}") from None
    return lo, hi


class HistoryServer:
    """Answer ``_time`` queries on ``key_expr`` from an in-memory ring of samples per topic.

    Parameters
    ----------
    session : zenoh.Session
    key_expr : str
        What it answers for (e.g. ``plant/**``).
    capacity : int
        Samples kept per topic (oldest dropped first).
    """

    def __init__(self, session: zenoh.Session, key_expr: str, *, capacity: int = 100_000):
        if capacity < 1:
            raise InvalidParameterError(f"capacity: expected samples per topic >= 1, got {capacity!r}")
        self.capacity = int(capacity)
        self._lock = threading.Lock()
        self._store: dict[str, list[np.ndarray]] = {}
        self.queries = self.replies = self.bad_queries = 0
        self._queryable = session.declare_queryable(key_expr, self._on_query)

    def add(self, topic: str, t, v) -> None:
        """Keep samples ``(t, v)`` of ``topic`` (in arrival order; answers are sorted by time)."""
        t, v = np.asarray(t, float).ravel(), np.asarray(v, float).ravel()
        with self._lock:
            have = self._store.get(topic)
            if have is None:
                have = self._store[topic] = [np.empty(0), np.empty(0)]
            have[0] = np.concatenate([have[0], t])[-self.capacity:]
            have[1] = np.concatenate([have[1], v])[-self.capacity:]

    def _on_query(self, query: zenoh.Query) -> None:
        with self._lock:
            self.queries += 1
        try:
            lo, hi = parse_time_range(query.parameters.get("_time"))
        except InvalidParameterError as exc:
            with self._lock:
                self.bad_queries += 1
            query.reply_err(str(exc))
            return
        text = str(query.key_expr)
        with self._lock:
            if not any(c in text for c in "*$"):   # a concrete topic, what a worker asks: one lookup, not a scan
                hits = [(text, *self._store[text])] if text in self._store else []
            else:
                hits = [(k, *tv) for k, tv in self._store.items() if zenoh.KeyExpr(k).intersects(query.key_expr)]
        for key, t, v in hits:
            order = np.argsort(t, kind="stable")
            t, v = t[order], v[order]
            keep = (t >= lo) & (t < hi)
            if not keep.any():
                continue
            try:
                query.reply(key, encode_samples(t[keep], v[keep]), encoding=zenoh.Encoding.APPLICATION_JSON)
                with self._lock:
                    self.replies += 1
            except zenoh.ZError as exc:  # the querier went away
                log.debug("history reply to %s failed: %s", key, exc)

    def close(self) -> None:
        self._queryable.undeclare()

    def __enter__(self) -> HistoryServer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def fetch_history(session: zenoh.Session, starts: Mapping[str, float], *, end_s: float | None = None,
                  timeout_s: float = 10.0) -> dict[str, Samples]:
    """Ask for each ``topic``'s samples from ``starts[topic]`` on; ``{topic: Samples}`` sorted by time.

    Topics nobody answers for are absent from the result (the caller reports
    the windows it therefore cannot recompute). Malformed replies raise
    :class:`~cpa_stream.errors.PayloadError` naming the topic.
    """
    pending = {topic: session.get(f"{topic}?_time={time_range(start, end_s)}", timeout=timeout_s,
                                  consolidation=zenoh.ConsolidationMode.NONE)
               for topic, start in starts.items()}
    out: dict[str, Samples] = {}
    for topic, replies in pending.items():
        parts = []
        for reply in replies:
            if reply.ok is None:
                log.warning("history of %s: the historian answered with an error: %s", topic,
                            reply.err.payload.to_string() if reply.err is not None else "?")
                continue
            try:
                parts.append(decode_samples(reply.ok.payload.to_bytes()))
            except PayloadError as exc:
                raise PayloadError(f"history of {topic}: {exc}") from None
        if parts:
            s = Samples.concatenate(parts)
            order = np.argsort(s.t, kind="stable")
            out[topic] = Samples(s.t[order], s.v[order], None if s.q is None else s.q[order])
    return out
