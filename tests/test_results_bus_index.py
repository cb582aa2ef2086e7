"""ResultsBus answers ``get`` from its loop / index dicts exactly as a brute-force intersect over every stored key."""
from __future__ import annotations

import json
import time

import pytest
import zenoh
from hypothesis import given, settings
from hypothesis import strategies as st

from cpa_stream.bus.results_bus import ResultsBus
from helpers_zenoh import free_port, loopback_config, peer_code, spawn

LOOPS = ["L0", "L1", "L2", "L10"]
INDICES = ["harris", "settling_time", "window"]
#: keys the loop / index dicts cannot answer: a verbatim chunk, a wildcard loop name, a '/' inside a loop name
ODD = [("@verb", "window"), ("F$*", "window"), ("area/L9", "harris"), ("L1", "@meta")]

SELECTORS = [
    "cpa/L1/harris", "cpa/L1/window", "cpa/L1/nope", "cpa/nobody/window", "cpa/L1", "cpa/L1/harris/x",  # concrete
    "cpa/L1/**", "cpa/L1/*", "cpa/L10/**", "cpa/nobody/**", "cpa/L1/**/harris", "cpa/L1/h$*",           # one loop
    "cpa/*/window", "cpa/*/harris", "cpa/*/nope", "cpa/*/@meta",                                         # one index
    "cpa/**", "**", "cpa/*/*", "cpa/**/window", "*/L1/harris", "cpa/L$*/window", "cpa/*/window/**",     # wild
    "cpa/@verb/window", "cpa/@verb/**", "cpa/area/**", "cpa/area/L9/harris", "cpa/F1/window",            # odd keys
    "cpa/F$*/window", "cpa/L1/@meta", "other/**", "cpa/@workers/**",
]


def _brute(bus: ResultsBus, selector: str) -> list[tuple[str, bytes]]:
    """The old answer: every stored key that intersects the selector, in storage order."""
    sel = zenoh.KeyExpr(selector)
    return [(k, v) for k, v in bus.latest.items() if zenoh.KeyExpr(k).intersects(sel)]


@pytest.fixture(scope="module")
def bus():
    with zenoh.open(loopback_config()) as session, ResultsBus(session) as b:
        for i, loop in enumerate(LOOPS):
            for index in INDICES:
                b.publish(loop, index, {"loop": loop, "index": index, "v": i})
        for loop, index in ODD:
            b.publish(loop, index, {"loop": loop, "index": index})
        b.publish("L2", "harris", {"loop": "L2", "index": "harris", "v": "updated"})  # the latest wins everywhere
        yield b


@pytest.mark.parametrize("selector", SELECTORS)
def test_every_selector_answers_as_the_brute_force_scan(bus, selector):
    assert sorted(bus.matching(selector)) == sorted(_brute(bus, selector))


def test_the_table_has_hits_misses_and_odd_keys(bus):
    """Zenoh's rules the index must agree with: verbatim chunks, wildcard keys, '/' inside a loop name."""
    hits = {s: [k for k, _ in _brute(bus, s)] for s in SELECTORS}
    assert hits["cpa/L1/**"] == ["cpa/L1/harris", "cpa/L1/settling_time", "cpa/L1/window"]  # not cpa/L1/@meta
    assert hits["cpa/*/@meta"] == ["cpa/L1/@meta"] and hits["cpa/@verb/**"] == ["cpa/@verb/window"]
    assert hits["cpa/*/window"] == [f"cpa/{x}/window" for x in LOOPS] + ["cpa/F$*/window"]  # a stored wildcard key
    assert hits["cpa/F1/window"] == ["cpa/F$*/window"] and hits["cpa/area/**"] == ["cpa/area/L9/harris"]
    assert len(hits["cpa/**"]) == len(bus.latest) - 2  # ** never matches the verbatim chunks @verb, @meta
    assert sum(1 for h in hits.values() if not h) >= 8


def test_latest_payload_and_storage_order_without_odd_keys(bus):
    assert dict(bus.matching("cpa/L2/harris"))["cpa/L2/harris"] == b'{"loop":"L2","index":"harris","v":"updated"}'
    assert dict(bus.matching("cpa/*/harris"))["cpa/L2/harris"].endswith(b'"updated"}')
    for sel in ("cpa/*/harris", "cpa/L0/*", "cpa/L2/harris"):  # no odd key matches these: the scan's order too
        assert bus.matching(sel) == _brute(bus, sel) and len(_brute(bus, sel)) >= 1


CHUNKS = st.sampled_from(["cpa", "*", "**", "L1", "L10", "harris", "window", "@verb", "F$*", "L$*", "area", "x"])


@settings(max_examples=300, deadline=None)
@given(st.lists(CHUNKS, min_size=1, max_size=5))
def test_random_selectors_answer_as_the_brute_force_scan(bus, chunks):
    try:
        selector = str(zenoh.KeyExpr.autocanonize("/".join(chunks)))
    except zenoh.ZError:  # e.g. '**/@verb' forms zenoh itself refuses
        return
    assert sorted(bus.matching(selector)) == sorted(_brute(bus, selector))


SERVER = """
import json, pathlib
from cpa_stream.bus.results_bus import ResultsBus
stop = pathlib.Path({stop!r})
with ResultsBus(session) as bus:
    for i in range({n}):
        rec = {{"loop": f"L{{i}}", "window": 7, "complete": i % 5 != 0, "seed": i,
               "assessment": None if i % 5 == 0 else {{"start_s": 0.0, "end_s": 99.0, "n": 100, "stationary": True,
               "order": 2, "harris": {{"xi": 1.0 + i / 1000}}, "settling_time": {{"value": i % 9}}}}}}
        bus.publish_record(rec)
    bus.publish("@verb", "window", {{"odd": True}})
    print("ready", len(bus.latest), file=sys.stderr, flush=True)
    deadline = time.monotonic() + 60
    while not stop.exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    print(json.dumps({{"latest": {{k: v.decode() for k, v in bus.latest.items()}}, "queries": bus.queries,
                      "replies": bus.replies}}))
session.close()
"""


CLIENT = """
import json
deadline = time.monotonic() + 15  # until this session has met the bus's queryable
while not [r for r in session.get("cpa/L0/window", timeout=2) if r.ok is not None]:
    if time.monotonic() > deadline:
        raise SystemExit("the results bus never answered")
# A reply channel deeper than the replies: with Zenoh's default FIFO (256) a get of 300 replies hung past its
# timeout in ~1 run in 10 on this machine (0 in 90 with this one), whichever bus answered.
deep = lambda: zenoh.handlers.FifoChannel(1 << 16)  # noqa: E731
got = {{sel: sorted((str(r.ok.key_expr), r.ok.payload.to_bytes().decode())
                   for r in session.get(sel, timeout=5, handler=deep()) if r.ok is not None) for sel in {selectors!r}}}
print(json.dumps(got))
session.close()
"""


def test_end_to_end_gets_over_loopback_match_the_brute_force(tmp_path):
    """Bus and querier in two other processes over tcp/127.0.0.1; every reply set equals the brute force."""
    port, n, stop = free_port(), 300, tmp_path / "stop"
    selectors = ["cpa/L7/harris", "cpa/L7/**", "cpa/L5/*", "cpa/*/window", "cpa/*/harris", "cpa/**",
                 "cpa/L1$*/window", "cpa/@verb/window", "cpa/nobody/*"]
    server = spawn(peer_code(listen_port=port) + SERVER.format(stop=str(stop), n=n))
    client = None
    try:
        server.wait_for("ready", timeout=30)
        client = spawn(peer_code(connect_ports=[port]) + CLIENT.format(selectors=selectors))
        crc, cout, cerr = client.finish(timeout=60)
        stop.touch()
        rc, out, err = server.finish(timeout=30)
    finally:
        server.kill()
        if client is not None:
            client.kill()
    assert crc == 0 and rc == 0, (cerr, err)
    got = {sel: [tuple(kv) for kv in kvs] for sel, kvs in json.loads(cout.strip().splitlines()[-1]).items()}
    state = json.loads(out.strip().splitlines()[-1])
    latest = state["latest"]
    assert len(latest) == n * 3 - (n // 5) * 2 + 1  # incomplete windows publish only their window document
    for sel in selectors:
        ke = zenoh.KeyExpr(sel)
        # Zenoh routes a get to the queryable only where the selector meets cpa/**: never for cpa/@verb/...
        routed = zenoh.KeyExpr("cpa/**").intersects(ke)
        assert got[sel] == sorted((k, v) for k, v in latest.items() if routed and zenoh.KeyExpr(k).intersects(ke)), sel
    assert got["cpa/@verb/window"] == [] and "cpa/@verb/window" in latest
    assert len(got["cpa/*/window"]) == n and len(got["cpa/L7/**"]) == 3 and got["cpa/nobody/*"] == []
    assert len(got["cpa/L1$*/window"]) == 111  # L1, L10..L19, L100..L199
    assert state["queries"] >= len(selectors) and state["replies"] >= sum(len(v) for v in got.values())


SUBSCRIBER = """
import json
got = {{}}
sub = session.declare_subscriber("cpa/**", lambda s: got.__setitem__(str(s.key_expr), (s.payload.to_bytes().decode(),
                                                                                       str(s.encoding))))
token = session.liveliness().declare_token("test/results-subscriber")
print("subscribed", file=sys.stderr, flush=True)
deadline = time.monotonic() + 30
while len(got) < {n} and time.monotonic() < deadline:
    time.sleep(0.05)
print(json.dumps(got))
token.undeclare(); sub.undeclare(); session.close()
"""


PUBLISHER = """
import json
from cpa_stream.bus.results_bus import ResultsBus
deadline = time.monotonic() + 15  # the subscriber's declarations travel ahead of its liveliness token
while not [r for r in session.liveliness().get("test/results-subscriber", timeout=1) if r.ok is not None]:
    if time.monotonic() > deadline:
        raise SystemExit("no subscriber showed up")
with ResultsBus(session) as bus:
    for i in range({n}):
        for index in ("harris", "settling_time", "window"):
            bus.publish(f"L{{i}}", index, {{"i": i, "index": index}})
    print(json.dumps({{k: v.decode() for k, v in bus.latest.items()}}))
    time.sleep(0.5)
session.close()
"""


def test_subscriber_in_another_process_receives_every_document():
    """Every published document reaches a live subscriber in another process, as JSON (BLOCK, reliable)."""
    port, n = free_port(), 600
    pub = spawn(peer_code(listen_port=port) + PUBLISHER.format(n=n))
    sub = spawn(peer_code(connect_ports=[port]) + SUBSCRIBER.format(n=n * 3))
    try:
        src, sout, serr = sub.finish(timeout=60)
        prc, pout, perr = pub.finish(timeout=30)
    finally:
        sub.kill()
        pub.kill()
    assert src == 0 and prc == 0, (serr, perr)
    got, latest = json.loads(sout.strip().splitlines()[-1]), json.loads(pout.strip().splitlines()[-1])
    assert {k: v for k, (v, _) in got.items()} == latest and len(latest) == n * 3
    assert {enc for _, enc in got.values()} == {"application/json"}
