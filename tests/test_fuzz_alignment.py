"""Fuzzing alignment and windowing: garbage is counted, never crashes, never corrupts a later window.

Properties:

* any batch (NaN/inf values, huge / negative / duplicate / out-of-order times, empty,
  wrong types) fed to :class:`LoopAligner` either raises ``PayloadError`` *without
  changing any state*, or is accounted for: every accepted sample ends up in an
  emitted row, or in the late / duplicate counters (no silent loss);
* :meth:`Pipeline.feed` never raises on anything and counts what it rejects;
* after a burst of detectable garbage (malformed payloads, time stamps out of
  range, far in the future or the past, unknown topics), the windows of a clean
  stream equal those of the same clean stream alone.
"""
from __future__ import annotations

import copy
import math
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

#: CPA_FUZZ_SCALE=20 multiplies every example count (the deep run docs/reliability.md reports)
SCALE = int(os.environ.get("CPA_FUZZ_SCALE", "1"))

from cpa_stream.config import load_config
from cpa_stream.errors import PayloadError
from cpa_stream.payload import decode_samples, encode_samples
from cpa_stream.stream import LoopAligner, Pipeline
from cpa_stream.stream.alignment import MISSING

FUZZ = settings(max_examples=80 * SCALE, deadline=None, suppress_health_check=[HealthCheck.too_slow])

times = st.one_of(st.floats(-50, 400), st.integers(-10, 300).map(float),
                  st.sampled_from([1e300, -1e300, 1.7e18, -5e6, 1e7, math.nan, math.inf, -0.0]))
values = st.floats(allow_nan=True, allow_infinity=True)
batches = st.tuples(st.sampled_from(["y", "u"]),
                    st.lists(st.tuples(times, values, st.sampled_from([0, 0, 0, 1, 5])), max_size=12),
                    st.booleans())


@FUZZ
@given(st.lists(batches, max_size=25), st.sampled_from([None, 0.0, 7.5]))
@pytest.mark.slow
def test_every_accepted_sample_is_emitted_or_counted_and_rejections_change_nothing(feed, t0_s):
    al = LoopAligner("L", 1.0, ("y", "u"), t0_s=t0_s, reorder_samples=3, max_skew_samples=40, resync_samples=100)
    rows = {"y": 0, "u": 0}
    for role, rows_in, with_q in feed:
        t = [r[0] for r in rows_in]
        v = [r[1] for r in rows_in]
        q = [r[2] for r in rows_in] if with_q else None
        before = (copy.deepcopy(al.stats), al._next, al._seen.copy(), al.t0_s)
        try:
            blocks = al.add(role, t, v, q)
        except PayloadError:
            after = (al.stats, al._next, al._seen, al.t0_s)
            assert before[0] == after[0] and before[1] == after[1] and (before[2] == after[2]).all()
            assert before[3] == after[3]
            continue
        for b in blocks:
            assert b.values.shape == b.status.shape == (2, len(b)) and len(b) <= 10_000
            assert np.isnan(b.values[b.status != 0]).all() and np.isfinite(b.values[b.status == 0]).all()
            for i, r in enumerate(b.roles):
                rows[r] += int((b.status[i] != MISSING).sum())
    for b in al.flush():
        for i, r in enumerate(b.roles):
            rows[r] += int((b.status[i] != MISSING).sum())
    st_ = al.stats
    for r in ("y", "u"):
        assert rows[r] == st_.samples[r] - st_.late[r] - st_.duplicates[r], (r, rows, st_)
    assert al.pending_rows == 0


garbage_item = st.one_of(
    st.binary(max_size=40).map(lambda b: ("y", b)),
    st.sampled_from([b"[" * 5000, b'{"t": [1e400], "v": [1]}', b'{"t": [1], "v": ["x"]}', b"",
                     b'{"t": [], "v": []}', b'{"t": [1], "v": [1], "extra": 0}', b"\xff\xfe{}"]).map(lambda b: ("u", b)),
    st.tuples(st.sampled_from(["y", "u"]),
              st.sampled_from([1e300, -1e300, 1.7e18, 1e9, 3e9, -1e9, -4e4]),
              st.floats(allow_nan=False, allow_infinity=False, width=32)).map(
        lambda x: (x[0], encode_samples([x[1]], [x[2]]))),
    st.sampled_from(["y", "u"]).map(lambda r: (r, ("not", "numbers"))),
    st.sampled_from(["y", "u"]).map(lambda r: (r, (np.empty(0), np.empty(0)))),
    st.just(("unknown", encode_samples([5.0], [1.0]))),
)

CFG = load_config("""
[defaults]
window = 120
hop = 40
max_order = 4
stationarity = "off"
max_skew_samples = 200
[[loop]]
name = "L"
ts_s = 1.0
delay_samples = 2
y = "plant/a/L/y"
u = "plant/a/L/u"
""")
TOPIC = {"y": "plant/a/L/y", "u": "plant/a/L/u", "unknown": "plant/a/L/yhat"}
N_CLEAN, BATCH = 900, 30
_rng = np.random.default_rng(7)
CLEAN = {"y": _rng.standard_normal(N_CLEAN), "u": _rng.standard_normal(N_CLEAN)}


def _fake_assess(y, **_kw):
    return np.asarray(y).tobytes()


def run(garbage_at: int | None = None, garbage=()) -> tuple[dict, dict]:
    results = []
    with Pipeline(CFG, assess=_fake_assess, on_result=results.append, on_event=lambda e: None, mode="inline") as p:
        for i in range(0, N_CLEAN, BATCH):
            if i == garbage_at:
                for role, item in garbage:
                    p.feed(TOPIC[role], item)
            t = np.arange(i, i + BATCH, dtype=float)
            for role in ("y", "u"):
                p.feed(TOPIC[role], encode_samples(t, CLEAN[role][i : i + BATCH]))
        stats = p.stats()
    return {r.start_index: r for r in results}, stats


CLEAN_RUN, CLEAN_STATS = run()


@settings(max_examples=25 * SCALE, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(garbage_item, min_size=1, max_size=8), st.integers(3, 15))
@pytest.mark.slow
def test_after_a_garbage_burst_the_clean_stream_gives_the_same_windows(garbage, at_batch):
    g = at_batch * BATCH
    got, stats = run(g, garbage)
    cutoff = -(-g // CFG.loops[0].hop) * CFG.loops[0].hop       # first window start after the burst
    later = [s for s in CLEAN_RUN if s >= cutoff]
    assert later, "the scenario must leave windows after the burst"
    for s in later:
        a, b = CLEAN_RUN[s], got.get(s)
        assert b is not None, f"window at {s} missing after garbage; stats {stats}"
        assert b.complete and b.assessment == a.assessment and b.window == a.window
        assert b.point["order"] == a.point["order"] and math.isclose(b.point["xi"], a.point["xi"], rel_tol=1e-9)
    assert stats["bad_messages"] == sum(map(_rejected, garbage))   # each rejection counted, nothing else
    assert stats["samples_in"] == CLEAN_STATS["samples_in"] + sum(map(_accepted_samples, garbage))


def _rejected(item) -> bool:
    role, x = item
    if role == "unknown":
        return False
    if isinstance(x, tuple):
        return isinstance(x[0], str)
    try:
        s = decode_samples(x)
    except PayloadError:
        return True
    return bool(np.abs(s.t).max() >= 2**53)


def _accepted_samples(item) -> int:
    role, x = item
    return 0 if role == "unknown" or isinstance(x, tuple) or _rejected(item) else len(decode_samples(x))


def test_a_far_future_time_stamp_no_longer_poisons_the_loop():
    """Regression: one sample at t=1e9 used to make every later clean sample 'late' forever."""
    got, stats = run(300, [("y", encode_samples([1e9], [0.0]))])
    assert all(s in got and got[s].assessment == CLEAN_RUN[s].assessment for s in CLEAN_RUN if s >= 320)
    assert stats["loops"]["L"]["resyncs"] == 2 and stats["loops"]["L"]["late"] == {}


def test_a_clock_stepping_back_restarts_the_grid_instead_of_dropping_everything():
    al = LoopAligner("L", 1.0, ("y",), reorder_samples=0, max_skew_samples=10, resync_samples=100)
    al.add("y", np.arange(1000.0, 1050.0), np.ones(50))
    blocks = al.add("y", np.arange(0.0, 30.0), np.arange(30.0)) + al.flush()
    assert blocks[-1].resync and blocks[-1].start_index == -1000 and blocks[-1].values[0].tolist() == list(range(30))
    assert al.stats.late == {} and al.stats.resyncs == 1
    assert "the clock stepped back 1050 slot(s)" in al.notes[-1]["message"]


@pytest.mark.parametrize("t, t0_s, match", [
    ([0.0, 1e300], None, r"samples: time stamp 1e\+300 s is 1e\+300 sample times from the grid anchor t0_s=0.0; "
                         r"expected fewer than 2\*\*53 \(wrong unit, or a corrupt clock\?\)"),
    ([1.7e18], 0.0, r"samples: time stamp 1.7e\+18 s is 1.7e\+18 sample times from the grid anchor t0_s=0.0"),
    ([-1e308, 1e308], None, r"samples: time stamp 1e\+308 s is inf sample times from the grid anchor t0_s=-1e\+308"),
])
def test_time_stamps_without_an_exact_grid_slot_are_rejected_before_anything_changes(t, t0_s, match):
    al = LoopAligner("L", 1.0, ("y",), t0_s=t0_s)
    with pytest.raises(PayloadError, match=match):
        al.add("y", t, [1.0] * len(t))
    assert al.t0_s == t0_s and al.stats.samples == {}  # a rejected batch does not even anchor the grid


@pytest.mark.parametrize("samples, match", [
    ((["a"], [1.0]), r"samples: expected numeric t, v \(and q\), got ValueError: could not convert string"),
    (([1.0, 2.0], [[1.0], [2.0, 3.0]]), r"samples: expected numeric t, v \(and q\), got ValueError"),
    (([1.0], [1.0], ["bad"]), r"samples: expected numeric quality q \(0 = good\), got dtype <U3"),
])
def test_wrong_types_are_payload_errors_and_the_pipeline_counts_them(samples, match):
    with pytest.raises(PayloadError, match=match):
        LoopAligner("L", 1.0, ("y",)).add("y", *samples)
    events = []
    with Pipeline(CFG, assess=_fake_assess, on_result=lambda r: None, on_event=events.append, mode="inline") as p:
        p.feed("plant/a/L/y", samples)
        p.feed("plant/a/L/y", 42)
        assert p.stats()["bad_messages"] == 2
    assert [e.kind for e in events][:2] == ["bad_message", "bad_message"]


def test_empty_and_oversized_batches():
    al = LoopAligner("L", 1.0, ("y",))
    assert al.add("y", [], []) == [] and al.stats.samples == {}
    with Pipeline(CFG, assess=_fake_assess, on_result=lambda r: None, on_event=lambda e: None, mode="inline") as p:
        p.feed("plant/a/L/y", b'{"t": [], "v": []}')
        p.feed("plant/a/L/y", b'{"t": [' + b"0," * 1_000_000 + b'0], "v": [0]}')  # 1e6 + 1 samples
        assert p.stats()["bad_messages"] == 2 and p.stats()["samples_in"] == 0
