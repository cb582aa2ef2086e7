"""A burst fed with ``Pipeline.feed_many`` gives what feeding its messages one by one gives.

Per loop: the same window records (byte for byte, receive times included), the same
window values, the same events in the same order, the same counters. The scenario is
a randomised interleaving of several loops' messages with gaps, duplicates,
out-of-order messages (within ``reorder_samples`` and beyond it), bad-quality and
non-finite samples, jittered time stamps, malformed payloads, unknown topics, JSON
and binary payloads, a two-signal loop and a group that shares a loop's topics.
"""
from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from cpa_stream.config import load_config
from cpa_stream.payload import decode_burst, decode_samples, encode_samples
from cpa_stream.stream import Pipeline
from cpa_stream.stream.alignment import LoopAligner
from cpa_stream.stream.records import window_record

CFG = load_config("""
[defaults]
window = 100
hop = 50
max_order = 4
order = 2
stationarity = "off"
[[loop]]
name = "A"
ts_s = 1.0
delay_samples = 2
reorder_samples = 0
y = "p/a/A/y"
[[loop]]
name = "B"
ts_s = 0.5
t0_s = 0.25
delay_samples = 2
reorder_samples = 4
y = "p/a/B/y"
[[loop]]
name = "C"
ts_s = 1.0
delay_samples = 2
reorder_samples = 3
y = "p/a/C/y"
u = "p/a/C/u"
[[loop]]
name = "D"
ts_s = 2.0
t0_s = 1.0
delay_samples = 2
reorder_samples = 0
y = "p/a/D/y"
[[group]]
name = "G"
ts_s = 1.0
reorder_samples = 2
outputs = ["p/a/C/y"]
inputs = ["p/a/C/u"]
dither = ["p/a/G/ud"]
""")


class _Assessed:
    """A stand-in assessment whose record is a digest of the window's values."""

    def __init__(self, y):
        self.digest = hashlib.sha256(np.asarray(y, float).tobytes()).hexdigest()

    def to_dict(self):
        return {"harris": self.digest}


def _assess(y, **_kw):
    return _Assessed(y)


def _messages(topic: str, ts: float, t0: float, rng, n: int = 700) -> list[tuple[str, bytes]]:
    """One signal's messages, in order, then perturbed: gaps, duplicates, swaps, bad samples, garbage."""
    out, k = [], int(rng.integers(0, 30))
    while k < n:
        size = int(rng.choice([5, 5, 5, 1, 3, 6]))
        slots = np.arange(k, k + size)
        k += size
        if rng.random() < 0.04:
            continue                                             # a gap
        t = t0 + slots * ts + rng.uniform(-0.3, 0.3, size) * ts * (rng.random() < 0.3)
        v = rng.standard_normal(size)
        q = None
        if rng.random() < 0.05:
            q = (rng.random(size) < 0.4).astype(np.int64) * 3
            v[q != 0] = np.where(rng.random(int((q != 0).sum())) < 0.5, np.nan, 1e6)
        enc = "binary" if rng.random() < 0.6 else "json"
        out.append((topic, encode_samples(t, v, q, encoding=enc)))
        if rng.random() < 0.03:
            out.append((topic, b'{"t": [1.0], "v": [true]}'))  # malformed
        if rng.random() < 0.02:
            out.append((topic, encode_samples([t0 + 1e300], [1.0], encoding=enc)))  # off the grid
    for i in range(len(out) - 1):
        r = rng.random()
        if r < 0.04:
            out[i], out[i + 1] = out[i + 1], out[i]             # out of order
        elif r < 0.07:
            j = min(len(out) - 1, i + int(rng.integers(1, 4)))
            out.insert(j, out[i])                                # a duplicate, re-sent a little later
    return out


def _scenario(seed: int) -> list[tuple[str, bytes, int | None]]:
    rng = np.random.default_rng(seed)
    streams = [_messages("p/a/A/y", 1.0, 100.0, rng), _messages("p/a/B/y", 0.5, 0.25, rng),
               _messages("p/a/C/y", 1.0, 7.0, rng), _messages("p/a/C/u", 1.0, 7.0, rng),
               _messages("p/a/D/y", 2.0, 1.0, rng), [("p/a/X/y", encode_samples([1.0], [1.0]))] * 5]
    merged, at = [], [0] * len(streams)
    while any(a < len(s) for a, s in zip(at, streams)):
        left = [i for i, s in enumerate(streams) if at[i] < len(s)]
        i = left[int(rng.integers(len(left)))]
        merged.append(streams[i][at[i]])
        at[i] += 1
    return [(topic, data, None if rng.random() < 0.1 else 1_000 * j) for j, (topic, data) in enumerate(merged)]


def _run(messages, bursts=None):
    results, events = [], []
    with Pipeline(CFG, assess=_assess, on_result=results.append, on_event=events.append, mode="inline") as p:
        if bursts is None:
            for m in messages:
                p.feed(*m)
        else:
            at = 0
            for size in bursts:
                p.feed_many(messages[at:at + size])
                at += size
            assert at >= len(messages)
        stats = p.stats()
    per_loop: dict = {}
    for r in results:
        per_loop.setdefault(r.loop, []).append(json.dumps([window_record(r), r.to_dict(), r.receive_time_ns],
                                                          sort_keys=True, default=str))
    ev: dict = {}
    for e in events:
        ev.setdefault(e.loop, []).append(json.dumps([e.kind, e.message, e.data], sort_keys=True, default=str))
    ev[None] = sorted(ev.get(None, []))     # bad messages, unknown topics: no loop, so no order to keep
    return per_loop, ev, stats


@pytest.mark.parametrize("seed", range(4))
def test_a_burst_feed_gives_the_same_records_events_and_counts_as_message_by_message(seed):
    messages = _scenario(seed)
    rng = np.random.default_rng(100 + seed)
    bursts = [int(x) for x in rng.choice([1, 2, 7, 40, 300], size=len(messages))]
    one, one_ev, one_stats = _run(messages)
    many, many_ev, many_stats = _run(messages, bursts)
    assert sum(len(v) for v in one.values()) > 40, "the scenario must cut windows"
    assert any(k in one_ev for k in "ABC") and None in one_ev        # gaps, duplicates, bad messages happened
    assert set(one) == set(many)
    for loop in one:
        assert many[loop] == one[loop], loop
    assert many_ev == one_ev
    assert many_stats == one_stats


def test_a_whole_scenario_as_one_burst_and_a_clean_live_burst(monkeypatch):
    runs = []
    add_run = LoopAligner.add_run
    monkeypatch.setattr(LoopAligner, "add_run", lambda self, k0, v: runs.append(v.size) or add_run(self, k0, v))
    messages = _scenario(9)
    assert _run(messages, [len(messages)]) == _run(messages)
    assert max(runs) > 6, "a one-burst feed must join in-step messages into runs"
    # the live case: every loop's next message in one burst, all in step
    t = np.arange(0.0, 1000.0)
    rng = np.random.default_rng(3)
    y = {k: rng.standard_normal(t.size) for k in "AD"}
    live = [(f"p/a/{k}/y", encode_samples(t0 + ts * t[i:i + 5], y[k][i:i + 5], encoding="binary"), i)
            for i in range(0, 1000, 5) for k, t0, ts in (("A", 100.0, 1.0), ("D", 1.0, 2.0))]
    assert _run(live, [2] * len(live)) == _run(live)
    assert _run(live, [64] * len(live)) == _run(live)


def test_decode_burst_equals_decode_samples_one_by_one():
    rng = np.random.default_rng(0)
    payloads = [encode_samples(np.arange(n, dtype=float), rng.standard_normal(n), encoding=enc)
                for n in (1, 5, 5, 3, 5) for enc in ("binary", "json")]
    payloads += [encode_samples([0.0, 1.0], [np.nan, 1.0], [2, 0], encoding="binary"), b"CPAS\x01", b"{}",
                 b"CPAS\x01\x00\x00\x00\x01\x00\x00\x00\x00\x00\x00\x00" + np.array([0.0, np.inf]).tobytes(),
                 b'{"t": 3, "v": 1.5}', b'{"t": [1, 2], "v": [null, 1.0]}', b'{"t": [1, 2], "v": [true, 1.0]}',
                 b'{"t": [1, 2], "v": [1e999, 1.0]}', b'{"t": [1, 2], "v": [1, 2], "v": [3, 4]}',
                 b'{"t": [1, 2], "v": [1, 2]', b'{"t": [1, ' + b"9" * 400 + b'], "v": [1, 2]}',
                 b'{"t": [1, 2], "v": [NaN, 1.0], "q": [1, 0]}', "{\"t\": [1, 2], \"v\": [3, 4]}"]
    rows, other = decode_burst(payloads)
    got = {i: (r.t[j], r.v[j]) for r in rows for j, i in enumerate(r.index)}
    assert sorted([*got, *other]) == list(range(len(payloads)))
    for i, p in enumerate(payloads):
        try:
            want = decode_samples(p)
        except Exception as exc:
            assert str(other[i]) == str(exc)
            continue
        if want.q is not None or i in other:       # with q, or in a group one of whose rows failed
            assert other[i].t.tobytes() == want.t.tobytes() and other[i].v.tobytes() == want.v.tobytes()
            assert (other[i].q is None) == (want.q is None)
            continue
        t, v = got[i]
        assert t.tobytes() == want.t.tobytes() and v.tobytes() == want.v.tobytes()
        assert not t.flags.writeable and not v.flags.writeable


def test_the_sinks_between_source_and_runner_pass_a_burst_on_as_the_messages_one_by_one():
    from cpa_stream.bus.worker import FirstSampleProbe, TopicFilter, TrimmingSink

    msgs = [("p/a/A/y", encode_samples([float(i), i + 1.0], [1.0, 2.0], encoding="binary"), i) for i in range(6)]
    msgs += [("p/a/B/y", b"{}", 7), ("p/a/X/y", encode_samples([3.0], [1.0]), 8)]

    def chain(record, firsts):
        trim = TrimmingSink(record, {"p/a/A/y": 2.5, "p/a/B/y": 0.0})
        return TopicFilter(FirstSampleProbe(trim, {"p/a/A/y": "A"}, lambda *a: firsts.append(a)),
                           frozenset({"p/a/A/y", "p/a/B/y"})), trim

    class Record(list):
        def __call__(self, *m):
            self.append(m)

        def feed_many(self, messages):
            self.extend(messages)

    one, many, f1, f2 = [], Record(), [], []
    sink1, trim1 = chain(lambda *m: one.append(m), f1)
    sink2, trim2 = chain(many, f2)
    for m in msgs:
        sink1(*m)
    sink2.feed_many(msgs)
    norm = [(t, d if isinstance(d, bytes) else (d.t.tolist(), d.v.tolist()), ns) for t, d, ns in one]
    assert norm == [(t, d if isinstance(d, bytes) else (d.t.tolist(), d.v.tolist()), ns) for t, d, ns in many]
    assert f1 == f2 and trim1.trimmed == trim2.trimmed == 5 and sink1.foreign == sink2.foreign == 1
