"""The parts of ``watch --fleet`` that need no bus: ownership, loops added at run time, the router, the fence."""
from __future__ import annotations

import json
import textwrap
from collections import deque

import numpy as np
import pytest
from scipy.signal import lfilter

from cpa_stream.bus.fleet import FleetRouter, _after, _claim, _Guard, _newer, check_fleet_config
from cpa_stream.bus.worker_document import WorkerDocumentError, parse_worker_document
from cpa_stream.cli.status import _handover_lines
from cpa_stream.config import load_config
from cpa_stream.errors import ConfigError
from cpa_stream.payload import Samples, encode_samples
from cpa_stream.stream import Pipeline
from cpa_stream.stream.records import window_record
from cpa_stream.stream.sharding import assign, moved, owner_of

CONFIG = textwrap.dedent("""\
    [defaults]
    window = 40
    hop = 20
    reps = 39
    max_order = 3
    seed = 1
    stationarity = "off"
    reorder_samples = 0
    backlog = "keep_all"
    methods = ["percentile"]
    [[loop]]
    name = "A"
    ts_s = 1.0
    t0_s = 0.0
    delay_samples = 2
    y = "plant/a/A/y"
    [[loop]]
    name = "B"
    ts_s = 1.0
    t0_s = 0.0
    delay_samples = 2
    y = "plant/a/A/y"
    r = "plant/a/B/r"
    """)


@pytest.mark.parametrize("n_members", [2, 3, 5, 8])
def test_a_join_moves_only_the_newcomers_loops_and_a_leave_only_the_leavers(n_members):
    loops = [f"area{i % 7}/FIC{i}" for i in range(4000)]
    members = [f"host{i}-{1000 + i}" for i in range(n_members)]
    before = {n: owner_of(n, members) for n in loops}
    joined = {n: owner_of(n, [*members, "new"]) for n in loops}
    assert all(joined[n] in (before[n], "new") for n in loops)           # nobody else's loops move
    share = sum(joined[n] == "new" for n in loops) / len(loops)
    assert abs(share - 1 / (n_members + 1)) < 4 * np.sqrt(share * (1 - share) / len(loops)) + 1e-9
    gone = members[0]
    left = {n: owner_of(n, members[1:]) for n in loops}
    assert all(left[n] == before[n] for n in loops if before[n] != gone)  # only the leaver's loops move
    assert len(moved(loops, members, members[1:])) == sum(before[n] == gone for n in loops)
    sizes = [len(v) for v in assign(loops, members).values()]
    assert sum(sizes) == len(loops) and max(sizes) - min(sizes) < 6 * np.sqrt(len(loops) / n_members)


def _data(n=400):
    y = lfilter([1.0], [1.0, -0.6], np.random.default_rng(5).standard_normal(n))
    r = np.zeros(n)
    return np.arange(n, dtype=float), y, r


def _run(cfg, feed):
    got = {}
    with Pipeline(cfg, mode="inline", on_result=lambda r: got.__setitem__((r.loop, r.window), r)) as p:
        feed(p)
    return got


def test_a_loop_added_mid_stream_from_its_history_gives_the_windows_of_a_full_run():
    cfg = load_config(CONFIG)
    t, y, r = _data()
    full = _run(cfg, lambda p: (p.feed("plant/a/A/y", (t, y)), p.feed("plant/a/B/r", (t, r))))
    only_a = cfg.__class__(**{**cfg.__dict__, "loops": [u for u in cfg.loops if u.name == "A"]})

    def takeover(p):
        p.feed("plant/a/A/y", (t[:200], y[:200]))            # A alone; B's r arrives but nobody reads it yet
        p.feed("plant/a/B/r", (t[:200], r[:200]))
        p.add_units([u for u in cfg.loops if u.name == "B"], routed=False)
        start = 100                                           # B resumes after window 3: its history from t=100
        p.feed_units(["B"], "plant/a/A/y", (t[start:200], y[start:200]))
        p.feed_units(["B"], "plant/a/B/r", (t[start:200], r[start:200]))
        p.route(["B"])
        p.feed("plant/a/A/y", (t[200:], y[200:]))             # live: to A and B, each sample once
        p.feed("plant/a/B/r", (t[200:], r[200:]))

    got = _run(only_a, takeover)
    assert {w for (loop, w) in got if loop == "A"} == {w for (loop, w) in full if loop == "A"}
    b = sorted(w for (loop, w) in got if loop == "B")
    assert b == [w for w in sorted(w for (loop, w) in full if loop == "B") if w >= 5]
    for key, res in got.items():
        assert res.seed == full[key].seed
        a, b_ = window_record(res), window_record(full[key])
        a.pop("point"), b_.pop("point")        # the incremental AR point fit restarts its sums: equal to rounding
        assert a == b_, key


def test_removed_units_stop_and_their_topic_counts_as_unknown():
    cfg = load_config(CONFIG)
    t, y, r = _data()
    with Pipeline(cfg, mode="inline", on_result=lambda r: None) as p:
        p.feed("plant/a/A/y", (t[:100], y[:100]))
        assert p.remove_units(["B"]) == {"B": 0} and not p.has_unit("B") and p.has_unit("A")
        p.feed("plant/a/B/r", (t[:100], r[:100]))
        assert p.unknown_topics["plant/a/B/r"] == 1
        p.feed("plant/a/A/y", (t[100:], y[100:]))
        assert set(p.stats()["loops"]) == {"A"}


class _Bus:
    def __init__(self):
        self.sent = []

    def publish_record(self, record):
        self.sent.append(record)
        return ["k"]


class _Fleet:
    def __init__(self):
        import threading

        self._lock = threading.RLock()
        self.worker_id, self.epochs, self.done = "w1", {"A": 3}, {"A": 5}
        self._links, self._link_gen, self.put = {"router"}, 0, []

    def _sent(self, loop, window, epoch, gen):
        self.put.append((loop, window, epoch, gen))


def test_the_fence_publishes_only_held_loops_after_their_resume_point_stamped_with_owner_and_epoch():
    bus, fleet = _Bus(), _Fleet()
    guard = _Guard(bus, fleet)
    assert guard.publish_record({"loop": "A", "window": 5}) == []          # the old owner published it
    assert guard.publish_record({"loop": "B", "window": 9}) == []          # not held: fenced
    assert guard.publish_record({"loop": "A", "window": 6}) == ["k"]
    assert bus.sent == [{"loop": "A", "window": 6, "owner": "w1", "epoch": 3}]
    assert (guard.fenced, guard.suppressed) == (1, 1)
    assert fleet.put == [("A", 6, 3, 0)]                                   # handed to the confirmer


@pytest.mark.parametrize("burst", [False, True])
def test_the_router_buffers_a_loop_being_taken_and_hands_it_over_trimmed_with_nothing_in_between(burst):
    fed, handed = [], []
    router = FleetRouter(lambda topic, data, ns=None: fed.append(topic))
    send = (lambda t, d: router.feed_many([(t, d, None), ("plant/other", b"0", None)])) if burst else router
    send("plant/x", b"1")
    assert router.foreign == 1 + burst and fed == []
    router.start_buffering("A", ["plant/x"])
    send("plant/x", encode_samples(np.array([1.0, 2.0, 3.0]), np.array([1.0, 2.0, 3.0])))
    assert fed == []
    router.go_live({"A": ["plant/x"]},
                   lambda loop, topic, buf: handed.extend(_after(d, 2.0) for d, _ in buf), lambda names: None)
    assert [s.t.tolist() for s in handed] == [[3.0]]                        # history gave up to t = 2
    send("plant/x", b"2")
    assert fed == ["plant/x"]
    router.drop("A", ["plant/x"], held=True)
    send("plant/x", b"3")
    assert fed == ["plant/x"] and router.foreign == 2 + 4 * burst


def test_claims_order_by_window_then_epoch_and_junk_is_not_a_claim():
    assert _claim({"loop": "A", "window": 4, "epoch": 2, "owner": "w1"}) == ("A", (4, 2, "w1"))
    assert _claim({"loop": "A", "window": 4}) == ("A", (4, 0, ""))
    for junk in ({"loop": 1, "window": 4}, {"loop": "A", "window": -1}, {"loop": "A", "window": True}, [1], None):
        assert _claim(junk) is None
    assert _newer(None, (0, 0, "")) and _newer((4, 1, "w1"), (4, 2, "w0")) and not _newer((5, 1, "a"), (4, 9, "z"))
    assert _after(Samples(np.array([1.0]), np.array([2.0])), 1.0) is None


def test_a_loop_without_t0_cannot_join_a_fleet():
    cfg = load_config(CONFIG.replace('t0_s = 0.0\ndelay_samples = 2\ny = "plant/a/A/y"\n[[loop]]',
                                     'delay_samples = 2\ny = "plant/a/A/y"\n[[loop]]', 1))
    with pytest.raises(ConfigError, match="t0_s"):
        check_fleet_config(cfg)


def test_status_reads_and_shows_a_fleet_workers_handovers():
    doc = {"worker": "w1", "shard": "fleet", "members": ["w1", "w3"], "loops": {"A": {"window": 3, "epoch": 2}},
           "handovers": [{"at_s": 0.0, "reason": "membership", "members": ["w1", "w3"], "joined": [],
                          "left": ["w2"], "gained": 4, "lost": 0, "held": 9, "first_window_s": 0.4}]}
    parsed = parse_worker_document(json.dumps(doc).encode())
    assert parsed["loops"]["A"]["epoch"] == 2 and parsed["handovers"][0]["left"] == ["w2"]
    lines = _handover_lines([{"worker": "w1", "members": parsed["members"], "handovers": parsed["handovers"]}])
    assert lines == ["fleet w1: 2 member(s); handovers 00:00:00 membership +4/-0 (first window 0.4 s later)"]
    two = [{"worker": w, "members": ["w1", "w2"], "handovers": [], "loops_digest": d} for w, d in (("w1", "a"), ("w2", "b"))]
    assert "different loop configurations" in _handover_lines(two)[0]
    with pytest.raises(WorkerDocumentError, match="handover"):
        parse_worker_document(json.dumps({**doc, "handovers": [{"left": "w2"}]}).encode())
    with pytest.raises(WorkerDocumentError, match="members"):
        parse_worker_document(json.dumps({**doc, "members": [1]}).encode())


@pytest.mark.parametrize("argv, message", [
    (["--fleet", "--key", "plant/**", "--ts", "1", "--delay", "2"], "--fleet: needs --config"),
    (["--fleet", "--config", "LOOPS", "--shard", "2/3"], "--fleet / --shard: choose one"),
    (["--fleet", "--config", "LOOPS", "--resume-from-bus"], "--fleet / --resume-from-bus"),
    (["--fleet", "--config", "LOOPS", "--fleet-settle", "-1"], "--fleet-settle: expected seconds >= 0"),
])
def test_watch_refuses_fleet_options_that_do_not_go_together(argv, message, tmp_path, capsys):
    from cpa_stream.cli.main import main

    (tmp_path / "loops.toml").write_text(CONFIG)
    argv = [str(tmp_path / "loops.toml") if a == "LOOPS" else a for a in argv]
    assert main(["watch", *argv, "-m", "client", "-e", "tcp/127.0.0.1:9"]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1, err


def test_watch_fleet_refuses_a_loop_without_t0(tmp_path, capsys):
    from cpa_stream.cli.main import main

    (tmp_path / "loops.toml").write_text(CONFIG.replace("t0_s = 0.0\n", "", 1))
    assert main(["watch", "--fleet", "--config", str(tmp_path / "loops.toml"), "-m", "peer", "-l",
                 "tcp/127.0.0.1:0", "--no-results", "--save", str(tmp_path / "w.rrd")]) == 2
    assert "no t0_s" in capsys.readouterr().err


def test_a_second_member_with_a_live_id_is_refused():
    from cpa_stream.bus.fleet import FleetWorker
    from cpa_stream.bus.worker import workers_key
    from cpa_stream.bus.zenoh_session import make_config, open_session
    from cpa_stream.errors import InvalidParameterError

    with open_session(make_config("peer", listen=["tcp/127.0.0.1:0"], connect=[])) as s:
        token = s.liveliness().declare_token(workers_key("cpa", "w1"))
        with pytest.raises(InvalidParameterError, match="already a live member"):
            FleetWorker(s, load_config(CONFIG), worker_id="w1", settle_s=0)
        token.undeclare()
        fw = FleetWorker(s, load_config(CONFIG), worker_id="w1", settle_s=0)
        fw.close()


def test_windows_count_as_published_only_once_a_barrier_confirms_them_with_no_link_lost_between(tmp_path):
    """The router-loss rules of docs/scaling.md#fleet on two in-process peers (the fleet test kills a real router)."""
    from cpa_stream.bus.fleet import FleetWorker
    from cpa_stream.bus.worker import ResumeLog, delivery_barrier
    from cpa_stream.bus.zenoh_session import make_config, open_session
    from helpers_zenoh import free_port, wait_until

    port = free_port()
    with open_session(make_config("peer", listen=[f"tcp/127.0.0.1:{port}"], connect=[])) as other, \
            open_session(make_config("peer", listen=["tcp/127.0.0.1:0"], connect=[f"tcp/127.0.0.1:{port}"])) as s:
        fw = FleetWorker(s, load_config(CONFIG), worker_id="w1", settle_s=0, state_path=tmp_path / "w1.state")
        try:
            wait_until(lambda: not fw.isolated(), 10, "the link to the other peer")
            fw._sent("A", 3, 2)
            assert fw.confirm() == 1 and fw.ledger["A"] == (3, 2, "w1")
            with fw._lock:                         # a window put, then the link lost before the barrier
                fw._unconfirmed.append(("A", 4, 2, fw._link_gen))
                fw._link_gen += 1
            assert fw.confirm() == 0 and fw.unconfirmed_windows == 1 and fw.ledger["A"] == (3, 2, "w1")
            guard = fw.guard(_Bus())
            bus = guard.bus
            fw.epochs["A"] = 2
            with fw._lock:
                links, fw._links = fw._links, set()  # no transport open: nothing would get out
            assert guard.publish_record({"loop": "A", "window": 5}) == [] and guard.held_back == 1
            with fw._lock:
                fw._links = links
            assert guard.publish_record({"loop": "A", "window": 5}) == ["k"] and fw.confirm() == 1
            assert bus.sent[-1]["epoch"] == 2 and fw.report()["confirmed_windows"] == 2
            # a router link lost just after: the windows confirmed within REPUBLISH_S may have died in the
            # router, so our ledger claim goes back before them (the retake publishes them again)
            with fw._lock:
                seen = list(fw._confirmed_at["A"])
                fw._lost_at = seen[-1][1] + 60
                assert fw._rewind(["A"]) == 0 and fw.ledger["A"] == (5, 2, "w1")      # long ago: kept
                fw._confirmed_at["A"] = deque(seen)
                fw._lost_at = seen[-1][1]
                assert fw._rewind(["A"]) == 1 and fw.ledger["A"] == (2, 2, "w1")      # just before: rewound
        finally:
            fw.close()
        assert ResumeLog(tmp_path / "w1.state").load() == {"A": 5}
    with open_session(make_config("peer", listen=["tcp/127.0.0.1:0"], connect=[])) as alone:
        assert not delivery_barrier(alone, timeout_s=1)   # no transport: nothing was delivered, it says so
