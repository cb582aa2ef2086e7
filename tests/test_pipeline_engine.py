"""Pipeline end to end at the core level: no sample dropped under a slow assess, incomplete windows
marked, live vs replay (different batchings) identical, bus-level counting, ε–dither correlation."""
from __future__ import annotations

import threading

import numpy as np
import pytest
from scipy.signal import lfilter

from cpa_stream.config import load_config
from cpa_stream.payload import encode_samples
from cpa_stream.stream import Pipeline, window_seed

LOOP = '''
[defaults]
window = 200
hop = 100
max_order = 5
order = 3
stationarity = "{stat}"
backlog = "{backlog}"
max_backlog = 2
reorder_samples = 4
[[loop]]
name = "L1"
ts_s = 0.5
t0_s = 0.0
delay_samples = 2
y = "plant/a/L1/y"
u = "plant/a/L1/u"
'''


def _cfg(stat="off", backlog="coalesce", extra=""):
    return load_config(LOOP.format(stat=stat, backlog=backlog) + extra)


def _data(n, seed=0):
    rng = np.random.default_rng(seed)
    return (np.arange(n) * 0.5, lfilter([1], [1, -0.6], rng.standard_normal(n)), rng.standard_normal(n))


def fake_assess(y, *, loop, seed, start_s, end_s, difference, stationary):
    """Deterministic in (y, seed): what a bootstrap would be, without its cost."""
    return (round(float(np.var(np.diff(y, difference))), 12), float(np.random.default_rng(seed).standard_normal()),
            start_s, end_s, difference)


def _feed(p, t, y, u, by, bu=None):
    bu = bu or by
    iy = iu = 0
    while iy < t.size or iu < t.size:
        if iy < t.size:
            p.feed("plant/a/L1/y", (t[iy : iy + by], y[iy : iy + by])); iy += by
        if iu < t.size:
            p.feed("plant/a/L1/u", (t[iu : iu + bu], u[iu : iu + bu])); iu += bu


def _summary(results):
    return [(r.window, r.start_index, r.seed, r.complete, r.assessment) for r in results]


def test_live_and_replay_batchings_give_identical_results():
    t, y, u = _data(2000)
    runs = []
    for mode, by, bu in [("inline", 1, 1), ("thread", 250, 250), ("thread", 7, 333), ("inline", 2000, 2000)]:
        res = []
        with Pipeline(_cfg(backlog="keep_all"), assess=fake_assess, on_result=res.append, mode=mode) as p:
            _feed(p, t, y, u, by, bu)
        runs.append(_summary(res))
    assert len(runs[0]) == (2000 - 200) // 100 + 1
    assert all(r == runs[0] for r in runs[1:])
    assert [s[2] for s in runs[0]] == [window_seed(0, "L1", 100 * w) for w in range(len(runs[0]))]


@pytest.mark.parametrize("late", [345, 12_345], ids=["within-resync", "beyond-resync"])
def test_a_stream_joined_late_cuts_the_same_windows_without_placeholders(late):
    # a worker started (or resumed) `late` samples after t0_s: no gap rows from t0_s, absolute window indices
    n = late + 1000
    t, y, u = _data(n, seed=4)

    def run(lo):
        res, events = [], []
        with Pipeline(_cfg(backlog="keep_all"), assess=lambda y, **kw: y.copy(), on_result=res.append,
                      on_event=events.append, mode="inline") as p:
            _feed(p, t[lo:], y[lo:], u[lo:], 500)
        return {r.window: r for r in res}, events

    full, _ = run(0)
    joined, events = run(late)
    first = -(-late // 100)
    assert sorted(joined) == list(range(first, (n - 200) // 100 + 1)) and first == {345: 4, 12_345: 124}[late]
    kinds = {e.kind for e in events}
    assert not kinds & {"gap", "incomplete_window", "resync", "window_dropped", "late"}, kinds
    for w, r in joined.items():
        ref = full[w]
        assert r.complete and (r.start_index, r.seed, r.start_s, r.end_s) == (ref.start_index, ref.seed, ref.start_s,
                                                                              ref.end_s)
        assert np.array_equal(r.assessment, ref.assessment)                        # the same samples
        assert r.point["order"] == ref.point["order"] and r.point["xi"] == pytest.approx(ref.point["xi"], rel=1e-9)


def test_real_assessment_is_identical_across_batchings():
    pytest.importorskip("cpa_stream.assess.assessment")
    t, y, u = _data(500, seed=3)
    out = []
    for by in (500, 17):
        res = []
        with Pipeline(_cfg(extra="reps = 49\nlevel = 0.9\n", backlog="keep_all"), on_result=res.append) as p:
            _feed(p, t, y, u, by)
        out.append([r.to_dict() for r in res])
    assert len(out[0]) == 4 and out[0] == out[1]
    a = out[0][0]["assessment"]
    assert a["n"] == 200 and a["harris"]["xi"] == pytest.approx(out[0][0]["point"]["xi"], rel=1e-9)


def test_slow_assess_never_drops_samples_and_reports_coalescing():
    started, release = threading.Event(), threading.Event()
    calls = []

    def slow(y, **kw):
        calls.append(kw["start_s"])
        started.set()
        assert release.wait(10)
        return fake_assess(y, **kw)

    res, events = [], []
    t, y, u = _data(5000)
    p = Pipeline(_cfg(), assess=slow, on_result=res.append, on_event=events.append)
    _feed(p, t[:300], y[:300], u[:300], 100)
    assert started.wait(5)                                   # the worker is stuck in window 0
    done = threading.Event()

    def ingest():
        _feed(p, t[300:], y[300:], u[300:], 100)
        done.set()

    threading.Thread(target=ingest).start()
    assert done.wait(10), "ingest blocked behind the assessment"
    s = p.stats()
    assert s["loops"]["L1"]["samples_in"] == {"y": 5000, "u": 5000}
    assert s["loops"]["L1"]["rows"] + s["loops"]["L1"]["pending_rows"] == 5000
    release.set()
    p.close()
    s = p.stats()
    w = s["windows"]
    assert w["submitted"] == 49 and w["skipped"] > 0 and w["assessed"] + w["skipped"] == w["submitted"]
    coalesced = [e for e in events if e.kind == "coalesced"]
    assert sum(e.data["count"] for e in coalesced) == w["skipped"]
    assert res[-1].window == 48                              # caught up with the newest window
    assert s["loops"]["L1"]["rows"] == 5000 and s["loops"]["L1"]["gaps"] == {}


def test_gappy_and_bad_windows_are_marked_not_assessed():
    t, y, u = _data(600)
    q = np.zeros(600, int)
    q[250] = 1                                               # bad quality in windows 1, 2
    keep = np.ones(600, bool)
    keep[450:455] = False                                    # a gap in windows 3, 4 (y only)
    res, events, calls = [], [], []

    def assess(yw, **kw):
        calls.append(kw["start_s"])
        assert np.isfinite(yw).all()
        return 0.0

    with Pipeline(_cfg(), assess=assess, on_result=res.append, on_event=events.append, mode="inline") as p:
        p.feed("plant/a/L1/y", (t[keep], y[keep], q[keep]))
        p.feed("plant/a/L1/u", (t, u))
    by_w = {r.window: r for r in res}
    assert sorted(by_w) == [0, 1, 2, 3, 4]
    assert [w for w, r in by_w.items() if not r.complete] == [1, 2, 3, 4]
    assert by_w[1].invalid == {"y": {"bad_quality": 1}} and by_w[3].invalid == {"y": {"gap": 5}}
    assert all(r.assessment is None and r.stationary is None for r in res if not r.complete)
    assert "incomplete window" in by_w[3].flags[0] and by_w[3].to_dict()["complete"] is False
    assert calls == [0.0]                                    # only window 0 was assessed
    kinds = [e.kind for e in events]
    assert kinds.count("incomplete_window") == 4 and "gap" in kinds and "bad_samples" in kinds
    s = p.stats()
    assert s["loops"]["L1"]["gaps"] == {"y": 5} and s["loops"]["L1"]["bad_quality"] == {"y": 1}
    assert s["windows"]["incomplete"] == 4


def test_unknown_topics_bad_messages_late_and_duplicates_are_counted():
    events = []
    t, y, u = _data(300)
    with Pipeline(_cfg(), assess=fake_assess, on_event=events.append, mode="inline") as p:
        p.feed("plant/a/L1/y", encode_samples(t[:250], y[:250]))            # raw payload bytes
        p.feed("plant/a/L1/u", (t[:250], u[:250]))
        p.feed("plant/a/L9/y", (t, y))
        p.feed("plant/a/L9/y", (t, y))
        p.feed("plant/a/L1/y", b'{"t": [1.0], "val": [2.0]}')
        p.feed("plant/a/L1/y", object())
        p.feed("plant/a/L1/y", (t[10:12], y[10:12]))                      # late
        p.feed("plant/a/L1/u", (t[249:251], u[249:251]))                   # one duplicate, one new
    s = p.stats()
    assert s["unknown_topics"] == {"plant/a/L9/y": 2} and s["bad_messages"] == 2
    assert s["loops"]["L1"]["late"] == {"y": 2} and s["loops"]["L1"]["duplicates"] == {"u": 1}
    kinds = [e.kind for e in events]
    assert kinds.count("unknown_topic") == 1 and kinds.count("bad_message") == 2
    msg = [e.message for e in events if e.kind == "bad_message"]
    assert "samples: expected Samples, (t, v[, q]) or payload bytes, got object" in msg[1]
    assert p.results.empty() is False                                      # no callback: results queued


def test_difference_auto_differences_unit_root_windows():
    rng = np.random.default_rng(5)
    n = 400
    t, y, u = np.arange(n) * 0.5, np.cumsum(rng.standard_normal(n)), rng.standard_normal(n)
    res = []
    with Pipeline(_cfg(stat="adf_kpss", extra='difference = "auto"\n'), assess=fake_assess,
                  on_result=res.append, mode="inline") as p:
        _feed(p, t, y, u, 400)
    assert len(res) == 3 and sum(r.stationarity.verdict == "unit_root" for r in res) >= 2
    for r in res:
        assert r.differenced == r.assessment[4] == int(r.stationarity.verdict == "unit_root")
        assert any(f.startswith("differenced once before assessment") for f in r.flags) == bool(r.differenced)


XC = '''
[defaults]
window = 1000
hop = 1000
max_order = 5
order = 3
stationarity = "off"
xcorr_lags = 5
[[loop]]
name = "L"
ts_s = 1.0
delay_samples = 1
y = "p/a/L/y"
eps = "p/a/L/eps"
ud = "p/a/L/ud"
[[group]]
name = "G"
ts_s = 1.0
outputs = ["p/a/L/y"]
inputs = ["p/a/L/u"]
dither = ["p/a/L/ud"]
eps = ["p/a/L/eps"]
'''


@pytest.mark.parametrize("gain, flagged", [(0.5, True), (0.0, False)])
def test_eps_dither_xcorr_per_window(gain, flagged):
    rng = np.random.default_rng(7)
    n = 1000
    ud = rng.standard_normal(n)
    eps = gain * np.r_[0.0, 0.0, ud[:-2]] + rng.standard_normal(n)
    t = np.arange(float(n))
    res = []
    with Pipeline(load_config(XC), assess=fake_assess, on_result=res.append, mode="inline") as p:
        for topic, x in (("y", rng.standard_normal(n)), ("u", rng.standard_normal(n)), ("eps", eps), ("ud", ud)):
            p.feed(f"p/a/L/{topic}", (t, x))
    by = {r.loop: r for r in res}
    assert set(by) == {"L", "G"} and by["G"].kind == "group"
    for r in res:
        assert r.xcorr.r.shape == (1, 1, 6) and bool(r.xcorr.flagged[0, 0]) is flagged
        assert r.xcorr.band == pytest.approx(1.96 / np.sqrt(n), rel=1e-3)
    if flagged:
        assert int(np.argmax(np.abs(by["L"].xcorr.r[0, 0]))) == 2
    d = by["L"].to_dict()
    assert d["xcorr"]["inputs"] == ["ud"] and len(d["xcorr"]["r"][0][0]) == 6


def test_online_point_fit_is_the_bootstraps_point_fit_with_aic_order():
    """One point estimate per window: the incremental AR (AIC on the common hold-back) equals the assessment's ξ."""
    t, y, u = _data(500, seed=5)
    res = []
    with Pipeline(_cfg(extra='reps = 49\nlevel = 0.9\norder = "aic"\nmax_order = 8\n', backlog="keep_all"),
                  on_result=res.append) as p:
        _feed(p, t, y, u, 37)
    assert res and all(r.assessment is not None for r in res)
    for r in res:
        assert r.point["order"] == r.assessment.order
        assert r.point["xi"] == pytest.approx(r.assessment.harris["xi"].value, rel=1e-9)
    from cpa_stream.stream.records import window_record
    rec = window_record(res[0])
    assert "xi" not in rec["point"] and rec["point"]["order"] == rec["order"]       # the record carries one ξ
