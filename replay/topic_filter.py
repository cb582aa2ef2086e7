"""Topic filters over logged topics with Zenoh's own key-expression semantics (the same as ``watch``).

``replay --topics``, ``mismatch`` and ``assess --topic`` select topics of a log
with the key expressions a live subscriber would use: a filter keeps a topic
exactly when ``zenoh.KeyExpr(filter).includes(topic)``, which is what a
``declare_subscriber(filter)`` in ``watch`` receives. A filter that Zenoh
refuses (``a//b``, ``a/**/**``, a trailing ``/``, ``?``, ``#`` …) is refused
here too, with Zenoh's reason, instead of a hand-written matcher quietly
accepting it. A logged topic that is itself no valid key is never matched by a
pattern (only by an exact filter equal to it).

Examples
--------
>>> keep = topic_matcher(["plant/a/**", "plant/b/L1/y"])
>>> [t for t in ["plant/a/L1/y", "plant/a/x/L2/u", "plant/b/L1/y", "plant/b/L2/y"] if keep(t)]
['plant/a/L1/y', 'plant/a/x/L2/u', 'plant/b/L1/y']
>>> topic_matcher(["plant//y"])  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
cpa_stream.errors.InvalidParameterError: topics: 'plant//y' is not a valid Zenoh key expression (...)
"""
from __future__ import annotations

from collections.abc import Callable, Iterable

import zenoh

from cpa_stream.errors import InvalidParameterError

__all__ = ["topic_matcher", "resolve_topic"]


def _key_exprs(topics: Iterable[str]) -> list[zenoh.KeyExpr]:
    out = []
    for t in topics:
        try:
            out.append(zenoh.KeyExpr(t))
        except (zenoh.ZError, TypeError) as exc:
            reason = str(exc).split(" at ")[0]
            raise InvalidParameterError(f"topics: {t!r} is not a valid Zenoh key expression ({reason})") from None
    return out


def topic_matcher(topics: Iterable[str] | str | None) -> Callable[[str], bool]:
    """A predicate ``keep(topic)`` for exact topics and key expressions (None: everything)."""
    if topics is None:
        return lambda _t: True
    topics = [topics] if isinstance(topics, str) else list(topics)
    exprs = _key_exprs(topics)
    exact = {t for t in topics if not any(c in t for c in "*$")}
    wild = [e for t, e in zip(topics, exprs) if t not in exact]
    seen: dict[str, bool] = {}

    def keep(topic: str) -> bool:
        hit = seen.get(topic)
        if hit is None:
            hit = topic in exact
            if not hit and wild:
                try:
                    key = zenoh.KeyExpr(topic)
                except (zenoh.ZError, TypeError):
                    key = None
                hit = key is not None and any(e.includes(key) for e in wild)
            seen[topic] = hit
        return hit

    return keep


def resolve_topic(pattern: str, topics: Iterable[str], where: str) -> str:
    """The one topic ``pattern`` (a topic or key expression) selects among ``topics``, or an error naming them.

    Examples
    --------
    >>> resolve_topic("plant/*/L1/y", ["plant/a/L1/y", "plant/a/L1/u"], "log.mcap")
    'plant/a/L1/y'
    """
    topics = sorted(topics)
    if pattern in topics:
        return pattern
    keep = topic_matcher([pattern])
    hits = [t for t in topics if keep(t)]
    if len(hits) == 1:
        return hits[0]
    if hits:
        raise InvalidParameterError(f"--topic: {pattern!r} matches {len(hits)} topics in {where} "
                                    f"({', '.join(hits[:10])}); name one")
    raise InvalidParameterError(f"--topic: no topic {pattern!r} in {where}; topics: {', '.join(topics) or 'none'}")
