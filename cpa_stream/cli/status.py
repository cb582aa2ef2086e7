"""cpa-stream status: which worker assesses which loop, its last window, and the loops nobody assesses.

Examples::

    cpa-stream status -e tcp/127.0.0.1:7447 --config loops.toml
    cpa-stream status -e tcp/127.0.0.1:7447 --json -

Built on Zenoh queries only (nothing is stored, nothing is written):
``liveliness().get("cpa/@workers/**")`` lists the live workers and
``get("cpa/@workers/**")`` fetches each one's document (its shard, every loop it
owns with the last window published). With ``--config`` every configured loop
is listed, so a loop that no live worker owns shows up as ``unassessed``.

Workers started with ``watch --fleet`` also list the fleet's members and
their last handovers (when, why, how many loops taken and given away, and how
long until the first window of a taken loop was published).

States: ``ok`` (last window recent), ``waiting`` (owned, no window yet: the first
window needs ``window`` samples), ``stale`` (no window for ``--stale-hops`` hops
of plant time), ``error`` / ``not assessed`` (the last window failed or was
incomplete), ``unassessed`` (no live worker owns the loop), ``duplicated`` (two
or more workers own it: overlapping shards), and ``silent`` for a worker whose
liveliness token is up but whose document did not arrive in ``--timeout``.
A document that is not a worker's (wrong types, nested too deeply, too large)
is left out and named on stderr and under ``malformed`` in ``--json``.

With no peer or router reachable within ``--timeout`` (default endpoint
``tcp/127.0.0.1:7447``, where ``watch`` and ``record`` listen) it says so and
exits 2.
"""
from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Iterable, Mapping
from typing import Any

from cpa_stream.bus.matching import wait_for_peers
from cpa_stream.bus.endpoints import DEFAULT_ROUTER_ENDPOINT
from cpa_stream.cli.options import add_zenoh_args, open_from_args
from cpa_stream.errors import InvalidParameterError
from cpa_stream.cli.common import add_json_arg, write_json

__all__ = ["add_parser", "run", "loop_states", "collect", "EXIT_NO_PEER"]

EXIT_NO_PEER = 2  #: nothing reachable: unusable input, nothing reported


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("status", help="list workers and loops on the bus (a loop nobody assesses shows)",
                              description=__doc__.splitlines()[0])
    add_zenoh_args(p)
    from cpa_stream.cli.options import add_loop_config_arg

    add_loop_config_arg(p)
    p.add_argument("--results-prefix", default="cpa", help="first key level of the results (default cpa)")
    p.add_argument("--timeout", type=float, default=3.0, metavar="S", help="seconds to wait for replies (default 3)")
    p.add_argument("--stale-hops", type=float, default=3.0, metavar="H",
                   help="a loop is stale after this many hops without a window (default 3)")
    add_json_arg(p)
    return p


def collect(session, prefix: str = "cpa", timeout_s: float = 3.0,
            malformed: dict[str, str] | None = None) -> tuple[dict[str, dict], list[str]]:
    """``({worker_id: document}, [live worker ids])`` from the bus.

    Every document is checked (:func:`~cpa_stream.bus.worker_document.parse_worker_document`);
    one that is not a worker's is left out, its key and reason put in ``malformed`` and on stderr.
    """
    from cpa_stream.bus.worker import WORKERS_CHUNK, workers_key
    from cpa_stream.bus.worker_document import WorkerDocumentError, parse_worker_document

    alive = []
    for reply in session.liveliness().get(workers_key(prefix), timeout=timeout_s):
        if reply.ok is not None:
            alive.append(str(reply.ok.key_expr).split(f"/{WORKERS_CHUNK}/", 1)[1])
    docs = {}
    for reply in session.get(workers_key(prefix), timeout=timeout_s):
        if reply.ok is None:
            continue
        key = str(reply.ok.key_expr)
        try:
            doc = parse_worker_document(reply.ok.payload.to_bytes())
        except WorkerDocumentError as exc:
            print(f"cpa-stream status: ignoring a malformed worker document on {key}: {exc}", file=sys.stderr)
            if malformed is not None:
                malformed[key] = str(exc)
            continue
        docs[doc["worker"]] = doc
    return docs, sorted(set(alive))


def _loop_state(entry: Mapping[str, Any], now_s: float, stale_hops: float) -> str:
    if entry.get("window") is None:
        return "waiting"
    state = entry.get("state") or "ok"
    if state in ("error", "not assessed"):
        return state
    hop_s, published = entry.get("hop_s"), entry.get("published_s")
    if hop_s and published is not None and now_s - published > stale_hops * hop_s:
        return "stale"
    return "ok"


def loop_states(docs: Mapping[str, Mapping[str, Any]], configured: Iterable[str] = (), *, now_s: float | None = None,
                stale_hops: float = 3.0) -> list[dict[str, Any]]:
    """One row per loop (configured first, in order, then any other a worker reports).

    Examples
    --------
    >>> docs = {"w1": {"worker": "w1", "shard": "1/2", "loops": {"A": {"window": 3, "end_s": 10.0,
    ...         "published_s": 100.0, "state": "ok", "hop_s": 5.0}}}}
    >>> [(r["loop"], r["state"]) for r in loop_states(docs, ["A", "B"], now_s=101.0)]
    [('A', 'ok'), ('B', 'unassessed')]
    """
    now_s = time.time() if now_s is None else now_s
    owners: dict[str, list[tuple[str, Mapping[str, Any], Mapping[str, Any]]]] = {}
    for wid, doc in docs.items():
        for loop, entry in (doc.get("loops") or {}).items():
            owners.setdefault(loop, []).append((wid, doc, entry))
    order = list(dict.fromkeys([*configured, *sorted(owners)]))
    rows = []
    for loop in order:
        own = owners.get(loop, [])
        if not own:
            rows.append({"loop": loop, "worker": None, "shard": None, "window": None, "end_s": None,
                         "age_s": None, "state": "unassessed"})
            continue
        wid, doc, entry = max(own, key=lambda o: (o[2].get("window") is not None, o[2].get("window") or -1))
        published = entry.get("published_s")
        state = "duplicated" if len(own) > 1 else _loop_state(entry, now_s, stale_hops)
        rows.append({"loop": loop, "worker": wid if len(own) == 1 else ",".join(sorted(o[0] for o in own)),
                     "shard": doc.get("shard"), "window": entry.get("window"), "end_s": entry.get("end_s"),
                     "age_s": None if published is None else max(0.0, now_s - published), "state": state})
    return rows


def _table(rows: list[dict[str, Any]]) -> str:
    head = ["loop", "worker", "shard", "window", "end_s", "age_s", "state"]
    fmt = lambda v, spec="": "—" if v is None else format(v, spec)  # noqa: E731
    body = [[r["loop"], fmt(r["worker"]), fmt(r["shard"]), fmt(r["window"]), fmt(r["end_s"], ".1f"),
             fmt(r["age_s"], ".1f"), r["state"]] for r in rows]
    widths = [max(len(x[i]) for x in [head, *body]) for i in range(len(head))]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(line, widths)).rstrip() for line in [head, *body])


def _handover_lines(workers: list[dict[str, Any]]) -> list[str]:
    """One line per fleet worker: its members and its last handovers (UTC wall time, loops taken / given away)."""
    lines = []
    digests = {w.get("loops_digest") for w in workers if "members" in w}
    if len(digests) > 1:
        lines.append(f"fleet: warning: the members run {len(digests)} different loop configurations: a loop one "
                     "member owns by the hash but does not know goes unassessed; give every member the same --config")
    for w in workers:
        if "members" not in w:
            continue
        last = [f"{time.strftime('%H:%M:%S', time.gmtime(h['at_s']))} {h.get('reason') or ''} "
                f"+{h.get('gained') or 0}/-{h.get('lost') or 0}"
                + (f" (first window {h['first_window_s']:.1f} s later)" if h.get("first_window_s") is not None else "")
                for h in w["handovers"][-3:] if h.get("at_s") is not None]
        lines.append(f"fleet {w['worker']}: {len(w['members'])} member(s); handovers " + ("; ".join(last) or "none"))
    return lines


def run(args: argparse.Namespace) -> int:
    from cpa_stream.config import load_config

    if not args.timeout > 0:
        raise InvalidParameterError(f"--timeout: expected seconds > 0, got {args.timeout}")
    if not args.stale_hops > 0:
        raise InvalidParameterError(f"--stale-hops: expected a number of hops > 0, got {args.stale_hops}")
    configured = [u.name for u in load_config(args.loops_config).units] if args.loops_config else []
    malformed: dict[str, str] = {}
    with open_from_args(args) as session:
        if not wait_for_peers(session, args.timeout):  # gossip settled on at least one peer, or none in time
            where = ", ".join(args.connect) or DEFAULT_ROUTER_ENDPOINT
            print(f"cpa-stream status: error: no Zenoh peer or router reachable ({where}) within {args.timeout:g} s: "
                  "is a watch / record running? (give -e ENDPOINT)", file=sys.stderr)
            return EXIT_NO_PEER
        docs, alive = collect(session, args.results_prefix, args.timeout, malformed)
    rows = loop_states(docs, configured, stale_hops=args.stale_hops)
    workers = [{"worker": wid, "shard": d.get("shard"), "host": d.get("host"), "pid": d.get("pid"),
                "loops": len(d.get("loops") or {}), "queue_depth": (d.get("stats") or {}).get("queue_depth"),
                "lost_windows": d.get("lost_windows") or {}, "state": "alive",
                **({"members": d["members"], "handovers": d["handovers"], "loops_digest": d.get("loops_digest")}
                   if d.get("members") is not None else {})}
               for wid, d in sorted(docs.items())]
    workers += [{"worker": wid, "shard": None, "host": None, "pid": None, "loops": None, "queue_depth": None,
                 "lost_windows": {}, "state": "silent"} for wid in alive if wid not in docs]
    out = sys.stderr if args.json == "-" else sys.stdout
    names = ", ".join(f"{w['worker']} {w['shard'] or '?'}" for w in workers) or "none"
    print(f"workers: {len(workers)} ({names})", file=out)
    print(_table(rows), file=out)
    counts: dict[str, int] = {}
    for r in rows:
        counts[r["state"]] = counts.get(r["state"], 0) + 1
    print("loops: " + ", ".join(f"{k} {n}" for k, n in sorted(counts.items())), file=out)
    for line in _handover_lines(workers):
        print(line, file=out)
    write_json({"workers": workers, "loops": rows, "counts": counts, "malformed": malformed}, args.json)
    return 0


if __name__ == "__main__":  # pragma: no cover
    from cpa_stream.cli.main import main

    sys.exit(main(["status", *sys.argv[1:]]))
