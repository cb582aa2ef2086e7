"""ResultsBus answers ``get`` from its loop / index dicts exactly as a brute-force intersect over every stored key."""
from __future__ import annotations

import json

import pytest
import zenoh
from hypothesis import given, settings
from hypothesis import strategies as st

from cpa_stream.bus.results_bus import ResultsBus
from helpers_zenoh import START_S, free_port, loopback_config, spawn_program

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
@pytest.mark.slow
def test_random_selectors_answer_as_the_brute_force_scan(bus, chunks):
    try:
        selector = str(zenoh.KeyExpr.autocanonize("/".join(chunks)))
    except zenoh.ZError:  # e.g. '**/@verb' forms zenoh itself refuses
        return
    assert sorted(bus.matching(selector)) == sorted(_brute(bus, selector))


@pytest.mark.slow
def test_end_to_end_gets_over_loopback_match_the_brute_force(tmp_path):
    """Bus and querier in two other processes over tcp/127.0.0.1; every reply set equals the brute force."""
    port, n, stop = free_port(), 300, tmp_path / "stop"
    selectors = ["cpa/L7/harris", "cpa/L7/**", "cpa/L5/*", "cpa/*/window", "cpa/*/harris", "cpa/**",
                 "cpa/L1$*/window", "cpa/@verb/window", "cpa/nobody/*"]
    server = spawn_program("results_bus_server", "--listen", port, "--n", n, "--stop", stop)
    client = None
    try:
        server.wait_for("ready", timeout=START_S)
        client = spawn_program("results_bus_client", "--connect", port, "--", *selectors)
        crc, cout, cerr = client.finish(timeout=START_S + 120)
        stop.touch()
        rc, out, err = server.finish(timeout=60)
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


@pytest.mark.slow
def test_subscriber_in_another_process_receives_every_document():
    """Every published document reaches a live subscriber in another process, as JSON (BLOCK, reliable)."""
    port, n = free_port(), 600
    pub = spawn_program("results_publisher", "--listen", port, "--n", n)
    sub = spawn_program("results_subscriber", "--connect", port, "--n", n * 3)
    try:
        src, sout, serr = sub.finish(timeout=START_S + 300)
        prc, pout, perr = pub.finish(timeout=60)
    finally:
        sub.kill()
        pub.kill()
    assert src == 0 and prc == 0, (serr, perr)
    got, latest = json.loads(sout.strip().splitlines()[-1]), json.loads(pout.strip().splitlines()[-1])
    assert {k: v for k, (v, _) in got.items()} == latest and len(latest) == n * 3
    assert {enc for _, enc in got.values()} == {"application/json"}
