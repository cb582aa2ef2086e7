"""Read a worker's presence document (``cpa/@workers/<id>``) as untrusted input.

Anyone on the bus can answer ``get("cpa/@workers/**")``. ``cpa-stream status``
must survive whatever comes back: a payload too large, JSON nested a million
levels deep (``json.loads`` raises ``RecursionError``), or the right keys with
the wrong types (a ``loops`` that is a list, a ``window`` that is a string …).
:func:`parse_worker_document` checks the shape that
:class:`cpa_stream.bus.worker.WorkerPresence` writes and returns a copy
holding only the checked keys, or raises :class:`WorkerDocumentError` with the
reason; a bad document is reported, never half-used.

Examples
--------
>>> parse_worker_document(b'{"worker": "w1", "loops": {"A": {"window": 3}}}')["loops"]["A"]["window"]
3
>>> parse_worker_document(b'{"worker": "w1", "loops": []}')
Traceback (most recent call last):
...
cpa_stream.bus.worker_document.WorkerDocumentError: 'loops' must be an object of loop entries, got list
"""
from __future__ import annotations

import json
import math
from typing import Any

from cpa_stream.errors import PayloadError

__all__ = ["WorkerDocumentError", "parse_worker_document", "MAX_DOCUMENT_BYTES"]

MAX_DOCUMENT_BYTES = 64 * 1024 * 1024
_NUMBER_KEYS = ("started_s", "now_s")
_ENTRY_NUMBERS = ("end_s", "published_s", "hop_s", "window_s")


class WorkerDocumentError(PayloadError):
    """A worker document that is not what a cpa-stream worker writes."""


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_num(v: Any) -> bool:
    return (_is_int(v) or isinstance(v, float)) and math.isfinite(v)


def _opt(doc: dict, key: str, ok, expected: str, where: str = "") -> Any:
    v = doc.get(key)
    if v is not None and not ok(v):
        raise WorkerDocumentError(f"{where}{key!r} must be {expected} or null, got {type(v).__name__}")
    return v


def _entry(loop: str, e: Any) -> dict[str, Any]:
    where = f"loop {loop[:40]!r}: "
    if not isinstance(e, dict):
        raise WorkerDocumentError(f"{where}expected an object, got {type(e).__name__}")
    out = {"window": _opt(e, "window", lambda v: _is_int(v) and v >= 0, "an integer >= 0", where),
           "state": _opt(e, "state", lambda v: isinstance(v, str) and len(v) <= 64, "a short string", where)}
    for k in _ENTRY_NUMBERS:
        out[k] = _opt(e, k, _is_num, "a finite number", where)
    out["epoch"] = _opt(e, "epoch", lambda v: _is_int(v) and v >= 0, "an integer >= 0", where)
    return out


def _handover(h: Any) -> dict[str, Any]:
    if not isinstance(h, dict):
        raise WorkerDocumentError(f"a handover must be an object, got {type(h).__name__}")
    out = {"at_s": _opt(h, "at_s", _is_num, "a finite number", "handover: "),
           "first_window_s": _opt(h, "first_window_s", _is_num, "a finite number", "handover: "),
           "reason": _opt(h, "reason", lambda v: isinstance(v, str) and len(v) <= 64, "a short string", "handover: ")}
    for k in ("gained", "lost", "held"):
        out[k] = _opt(h, k, lambda v: _is_int(v) and v >= 0, "an integer >= 0", "handover: ")
    for k in ("joined", "left"):
        v = h.get(k) or []
        if not isinstance(v, list) or len(v) > 4096 or not all(isinstance(x, str) and len(x) <= 256 for x in v):
            raise WorkerDocumentError(f"handover: {k!r} must be a list of worker ids")
        out[k] = list(v)
    return out


def _counts(doc: dict, key: str) -> dict[str, int]:
    v = {} if doc.get(key) is None else doc[key]
    if not isinstance(v, dict) or not all(_is_int(n) for n in v.values()):
        raise WorkerDocumentError(f"{key!r} must be an object of loop -> integer, got {type(v).__name__}")
    return dict(v)


def parse_worker_document(data: bytes) -> dict[str, Any]:
    """The checked worker document of one reply payload (module docstring); :class:`WorkerDocumentError` if not."""
    if len(data) > MAX_DOCUMENT_BYTES:
        raise WorkerDocumentError(f"{len(data)} bytes exceed the {MAX_DOCUMENT_BYTES}-byte limit of a worker document")
    try:
        doc = json.loads(data)
    except RecursionError:
        raise WorkerDocumentError("JSON nested too deeply") from None
    except ValueError as exc:  # also invalid UTF-8 and integers beyond the digit limit
        raise WorkerDocumentError(f"not JSON: {exc}") from None
    if not isinstance(doc, dict):
        raise WorkerDocumentError(f"expected a JSON object, got {type(doc).__name__}")
    worker = doc.get("worker")
    if not isinstance(worker, str) or not worker or len(worker) > 256:
        raise WorkerDocumentError(f"'worker' must be a non-empty string, got {type(worker).__name__}")
    loops = {} if doc.get("loops") is None else doc["loops"]
    if not isinstance(loops, dict):
        raise WorkerDocumentError(f"'loops' must be an object of loop entries, got {type(loops).__name__}")
    out: dict[str, Any] = {"worker": worker, "loops": {str(k): _entry(str(k), e) for k, e in loops.items()}}
    for k in ("shard", "host", "loops_digest"):
        out[k] = _opt(doc, k, lambda v: isinstance(v, str) and len(v) <= 256, "a short string")
    out["pid"] = _opt(doc, "pid", _is_int, "an integer")
    for k in _NUMBER_KEYS:
        out[k] = _opt(doc, k, _is_num, "a finite number")
    stats = _opt(doc, "stats", lambda v: isinstance(v, dict), "an object")
    stats = {} if stats is None else stats
    out["stats"] = {"queue_depth": _opt(stats, "queue_depth", _is_int, "an integer", "stats: ")}
    members = doc.get("members")
    if members is not None and (not isinstance(members, list) or len(members) > 4096
                                or not all(isinstance(m, str) and len(m) <= 256 for m in members)):
        raise WorkerDocumentError("'members' must be a list of worker ids")
    out["members"] = members
    handovers = doc.get("handovers") or []
    if not isinstance(handovers, list) or len(handovers) > 1000:
        raise WorkerDocumentError("'handovers' must be a list of at most 1000 handovers")
    out["handovers"] = [_handover(h) for h in handovers]
    out["lost_windows"] = _counts(doc, "lost_windows")
    out["resumed"] = _counts(doc, "resumed")
    return out
