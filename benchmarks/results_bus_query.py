"""ResultsBus ``get``: the loop / index dicts against the old scan of every stored key, in the same run.

A bus holds the latest ``harris``, ``settling_time`` and ``window`` documents of
``--loops`` loops (10 000 × 3 keys by default), published through
``ResultsBus.publish_record`` as a worker does. For each selector shape a query
takes — a concrete key, one loop (``cpa/<loop>/**``, ``cpa/<loop>/*``), one index
across loops (``cpa/*/window``, what a resuming worker asks), everything
(``cpa/**``) — two things are timed:

* the lookup alone: the old answer (``KeyExpr(k).intersects(selector)`` for every
  stored key, kept here as the baseline, the package no longer has it) against
  :meth:`ResultsBus.matching`; the answers are checked equal first;
* a whole ``get`` over loopback TCP from a second session in this process, with
  the bus answering by the old scan, then by the index (replies included: for
  ``cpa/*/window`` the 10 000 replies, not the lookup, are most of the time).

First, storing the documents: the bus's ``session.put`` against the old
publish path (one ``declare_publisher`` per key, then ``Publisher.put``), kept
here as the baseline and run on a session of its own (``--no-old-publish``
skips it: it takes ~35 s at 30 000 keys).

Times are medians of ``--repeat`` runs; on a shared machine they are noisy, the
ratios (same run, same machine) less so.

Usage::

    python benchmarks/results_bus_query.py [--loops 10000] [--repeat 21] [--get-repeat 5] [--no-old-publish]
"""
from __future__ import annotations

import sys as _sys
from pathlib import Path as _Path

_sys.path.insert(0, str(_Path(__file__).resolve().parents[1]))  # run from a checkout without installing
_sys.path.insert(0, str(_Path(__file__).resolve().parent))
from timing import median_time as _median_s  # noqa: E402  (benchmarks/timing.py)

import argparse  # noqa: E402
import json  # noqa: E402
import socket  # noqa: E402
import time  # noqa: E402

import zenoh  # noqa: E402

from cpa_stream.bus.results_bus import ResultsBus, result_documents  # noqa: E402
from cpa_stream.bus.zenoh_session import make_config  # noqa: E402


def full_scan(latest: dict[str, bytes], ke: zenoh.KeyExpr) -> list[tuple[str, bytes]]:
    """The answer before the index (results_bus.py up to ab27b45): intersect every stored key."""
    return [(k, v) for k, v in latest.items() if zenoh.KeyExpr(k).intersects(ke)]


class BaselineBus(ResultsBus):
    """The same bus; with ``scan`` set it answers queries with :func:`full_scan` instead of the index."""

    scan = False

    def matching(self, selector):
        if not self.scan:
            return super().matching(selector)
        ke = selector if isinstance(selector, zenoh.KeyExpr) else zenoh.KeyExpr(selector)
        with self._lock:
            return full_scan(self.latest, ke)


def old_publish(session: zenoh.Session, records: list[dict]) -> float:
    """Seconds to publish ``records`` the old way: a publisher declared per key on its first document."""
    pubs: dict[str, zenoh.Publisher] = {}
    t0 = time.perf_counter()
    for rec in records:
        for index, doc in result_documents(rec).items():
            key = f"cpa/{rec['loop']}/{index}"
            data = json.dumps(doc, allow_nan=False, separators=(",", ":")).encode()
            pub = pubs.get(key)
            if pub is None:
                pub = pubs[key] = session.declare_publisher(
                    key, encoding=zenoh.Encoding.APPLICATION_JSON, congestion_control=zenoh.CongestionControl.BLOCK,
                    reliability=zenoh.Reliability.RELIABLE)
            pub.put(data)
    elapsed = time.perf_counter() - t0
    for pub in pubs.values():
        pub.undeclare()
    return elapsed



def _record(i: int) -> dict:
    return {"loop": f"L{i}", "window": 40, "complete": True, "seed": i,
            "assessment": {"start_s": 0.0, "end_s": 999.0, "n": 1000, "stationary": True, "order": 4,
                           "harris": {"xi": 1.0 + (i % 97) / 100, "eta": 0.9, "ci": {"bc_percentile": [1.0, 2.0]}},
                           "settling_time": {"value": i % 11, "ci": {"bc_percentile": [3, 12]}}}}


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _fmt(s: float) -> str:
    return f"{s * 1e3:9.3f} ms" if s >= 1e-3 else f"{s * 1e6:9.1f} µs"


def main(loops: int, repeat: int, get_repeat: int, old_pub: bool = True) -> None:
    mid = f"L{loops // 2}"
    selectors = [("concrete key", f"cpa/{mid}/harris"), ("one loop **", f"cpa/{mid}/**"),
                 ("one loop *", f"cpa/{mid}/*"), ("one index", "cpa/*/window"), ("everything", "cpa/**")]
    port = _free_port()
    server_conf = make_config("peer", listen=[f"tcp/127.0.0.1:{port}"], connect=[])
    client_conf = make_config("peer", listen=["tcp/127.0.0.1:0"], connect=[f"tcp/127.0.0.1:{port}"])
    records = [_record(i) for i in range(loops)]
    old_s = None
    if old_pub:
        with zenoh.open(make_config("peer", listen=["tcp/127.0.0.1:0"], connect=[])) as s:
            old_s = old_publish(s, records)
    with zenoh.open(server_conf) as server, BaselineBus(server) as bus:
        t0 = time.perf_counter()
        for rec in records:
            bus.publish_record(rec)
        new_s = time.perf_counter() - t0
        print(f"{len(bus.latest)} keys stored ({loops} loops × 3): session.put {new_s:.2f} s", end="")
        print(f", old declare_publisher per key {old_s:.2f} s ({old_s / new_s:.0f}×)" if old_s else "")
        print("\nlookup alone (median of %d)" % repeat)
        print(f"{'selector':<28} {'replies':>7} {'old scan':>12} {'index':>12} {'ratio':>9}")
        for name, sel in selectors:
            ke = zenoh.KeyExpr(sel)
            assert sorted(bus.matching(ke)) == sorted(full_scan(bus.latest, ke)), sel
            old = _median_s(lambda: full_scan(bus.latest, ke), max(3, repeat // 4))  # each old lookup is slow
            new = _median_s(lambda: bus.matching(ke), repeat)
            print(f"{name + ' ' + sel:<28} {len(bus.matching(ke)):>7} {_fmt(old)} {_fmt(new)} {old / new:8.0f}×")
        with zenoh.open(client_conf) as client:
            deadline = time.monotonic() + 10
            while not [r for r in client.get(f"cpa/{mid}/harris", timeout=2) if r.ok is not None]:
                if time.monotonic() > deadline:
                    raise SystemExit("the client session never reached the bus")
            print(f"\nwhole get over loopback TCP, replies received (median of {get_repeat})")
            print(f"{'selector':<28} {'replies':>7} {'old scan':>12} {'index':>12} {'ratio':>9}")
            for name, sel in selectors:
                got = {}

                def get(sel=sel):
                    # deep reply channel: Zenoh's default (256) can hang on more replies (docs/scaling.md §4)
                    replies = client.get(sel, timeout=30, handler=zenoh.handlers.FifoChannel(1 << 20))
                    got["n"] = sum(1 for r in replies if r.ok is not None)

                bus.scan = True
                old = _median_s(get, get_repeat)
                n_old = got["n"]
                bus.scan = False
                new = _median_s(get, get_repeat)
                assert got["n"] == n_old, (sel, got["n"], n_old)
                print(f"{name + ' ' + sel:<28} {got['n']:>7} {_fmt(old)} {_fmt(new)} {old / new:8.1f}×")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--loops", type=int, default=10_000)
    ap.add_argument("--repeat", type=int, default=21, help="lookups per selector (median; old scan: a quarter)")
    ap.add_argument("--get-repeat", type=int, default=5, help="whole gets per selector and answer (median)")
    ap.add_argument("--no-old-publish", action="store_true", help="skip the old publish path (~35 s at 30 000 keys)")
    a = ap.parse_args()
    main(a.loops, a.repeat, a.get_repeat, not a.no_old_publish)
