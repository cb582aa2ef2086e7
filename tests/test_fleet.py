"""``watch --fleet``: workers that share the loops by live membership and take over for each other.

One scripted run (module fixture), all over loopback with a router-mode session in its own process
(``tests/programs/zenoh_router.py``) and this test process as one more client (the observer):

* a publisher process is the plant historian (:class:`HistoryServer`): it puts 24
  loops' ``y`` in batches at a plant pace and stops at two gates the test opens;
* three ``cpa-stream watch --fleet`` workers (w1, w2, w3) start and agree on the
  split by rendezvous hashing of the live members;
* mid-stream w2 is **SIGKILLed**: w1 and w3 take its loops over from the last
  published windows and the historian; ``cpa-stream status`` then shows every loop
  owned (none ``unassessed``) and the handover;
* at the first gate a fourth worker **joins** (w4) and takes about a quarter of the loops;
* at the second gate w2 is **restarted** with the same id and takes its share back;
* after the third gate, with windows in flight, the **router is SIGKILLed** and the plant goes
  on publishing (its historian keeps the samples, the live ones reach nobody); at the fourth gate the
  router is restarted on the same endpoint and every client (workers, publisher,
  this test's observer session) reconnects by itself.

Then: every loop's windows 0..W-1 arrived (none lost); a window published twice was
published by two owners across a handover and carries the same assessment; every
published window equals the window the pipeline computes directly on the same data;
each membership change moved exactly the loops rendezvous hashing moves (about L/N);
the first window of a taken-over loop came within one hop plus 10 s of the kill; across the router
outage every window still arrived, its duplicates are identical, the members converged on the same
split with no two owners of a loop after the return, and ``status`` shows the reconnection.
"""
from __future__ import annotations

import json
import signal
import textwrap
import threading
import time

import numpy as np
import pytest
import zenoh
from helpers_zenoh import START_S, free_port, loopback_config, spawn, spawn_program, wait_until
from scipy.signal import lfilter

from cpa_stream.bus.worker import workers_key
from cpa_stream.config import load_config
from cpa_stream.stream import Pipeline
from cpa_stream.stream.records import window_record
from cpa_stream.stream.sharding import moved, owner_of

pytestmark = pytest.mark.slow   # system test: four watch workers, a publisher and status in their own processes

LOOPS = [f"L{i}" for i in range(24)]
N, BATCH, PAUSE_S = 2400, 20, 0.1
WINDOW, HOP = 40, 20
WINDOWS = (N - WINDOW) // HOP + 1
GATE_JOIN, GATE_RESTART = 50, 85          # batches before which w4 joins / w2 comes back
GATE_OUT, GATE_BACK = 96, 106             # batches after which the router is killed / before which restarted
#: the last window the plant could fill before the router's restart (those after have one owner and one epoch)
BACK_WINDOW = GATE_BACK * BATCH // HOP
#: a worker publishes again the windows it put within fleet.REPUBLISH_S (0.5 s) of losing its router, and those
#: not confirmed; their first copies arrived at most this long before the kill (REPUBLISH_S + confirmation lag)
BEFORE_KILL_S = 1.5
CONFIG = textwrap.dedent(f"""\
    [defaults]
    window = {WINDOW}
    hop = {HOP}
    reps = 49
    max_order = 4
    seed = 3
    stationarity = "off"
    reorder_samples = 0
    backlog = "keep_all"
    methods = ["percentile"]
    """) + "".join(f'[[loop]]\nname = "{k}"\nts_s = 1.0\nt0_s = 0.0\ndelay_samples = 2\ny = "plant/s/{k}/y"\n'
                   for k in LOOPS)


def _signal(i: int) -> np.ndarray:
    return lfilter([1.0], [1.0, -0.5], np.random.default_rng(100 + i).standard_normal(N))


class Collector:
    """Every ``cpa/*/window`` put the observer receives, with its arrival time."""

    def __init__(self, session):
        self.lock = threading.Lock()
        self.got: dict[str, list[dict]] = {k: [] for k in LOOPS}
        self.sub = session.declare_subscriber("cpa/*/window", self._on)

    def _on(self, sample) -> None:
        doc = json.loads(sample.payload.to_bytes())
        doc["_at"] = time.time()
        with self.lock:
            self.got.setdefault(doc["loop"], []).append(doc)

    def docs(self, loop: str) -> list[dict]:
        with self.lock:
            return list(self.got[loop])


def document(session, wid: str) -> dict | None:
    for r in session.get(workers_key("cpa", wid), timeout=5):
        if r.ok is not None:
            return json.loads(r.ok.payload.to_bytes())
    return None


def settled(session, members: list[str]) -> bool:
    """Every member's document lists exactly ``members`` and together they hold each loop once."""
    docs = [document(session, m) for m in members]
    if any(d is None or sorted(d.get("members") or []) != sorted(members) for d in docs):
        return False
    held = [loop for d in docs for loop in d["loops"]]
    return sorted(held) == sorted(LOOPS)


def stacks(proc) -> str:
    """A stuck worker's stderr with every thread's stack (SIGABRT under PYTHONFAULTHANDLER, set by spawn)."""
    proc.popen.send_signal(signal.SIGABRT)
    proc.popen.wait(30)
    return proc.stderr()[-20000:]


def missing(col: Collector) -> str:
    """The windows that never arrived, per loop, with the owners of those around them (a failure's detail)."""
    out = []
    for k in LOOPS:
        docs = col.docs(k)
        gone = sorted(set(range(WINDOWS)) - {d["window"] for d in docs})
        if gone:
            near = sorted((d["window"], d["owner"], d["epoch"]) for d in docs if abs(d["window"] - gone[0]) <= 3)
            out.append(f"{k}: missing {gone[:10]}{'...' if len(gone) > 10 else ''}; around: {near}")
    return "\n".join(out) or "none missing"


def outage_state(session, col: Collector, members: list[str], since_s: float) -> str:
    """What each member holds and which loops had no window from their owner since ``since_s`` (a failure's detail)."""
    docs = {m: document(session, m) for m in members}
    held = {m: (sorted(d.get("members") or []), len(d["loops"])) if d else None for m, d in docs.items()}
    stale = [k for k in LOOPS if not any(d["_at"] > since_s and d["owner"] == owner_of(k, members) for d in col.docs(k))]
    last = {k: [(d["window"], d["owner"], d["epoch"]) for d in col.docs(k)][-3:] for k in stale[:4]}
    return f"members/held per worker: {held}\nloops with no window from their owner since: {stale}\nlast: {last}"


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("fleet")
    (tmp / "loops.toml").write_text(CONFIG)
    port = free_port()
    procs = []

    def start_worker(wid: str, run_no: int):
        p = spawn(["cpa_stream.cli.main", "watch", "--config", str(tmp / "loops.toml"), "-m", "client", "-e",
                   f"tcp/127.0.0.1:{port}", "--fleet", "--worker-id", wid, "--fleet-settle", "1",
                   "--save", str(tmp / f"{wid}-{run_no}.rrd"), "--json", str(tmp / f"{wid}-{run_no}.json")])
        procs.append(p)
        return p

    def worker(wid: str, run_no: int):
        p = start_worker(wid, run_no)
        p.wait_for("cpa-stream watch: watching", timeout=START_S)
        return p

    def start_router():
        r = spawn_program("zenoh_router", "--listen", port)
        procs.append(r)
        r.wait_for("router up", timeout=START_S)
        return r

    def status_json():
        st = spawn(["cpa_stream.cli.main", "status", "-m", "client", "-e", f"tcp/127.0.0.1:{port}",
                    "--config", str(tmp / "loops.toml"), "--timeout", "30", "--json", "-"])
        procs.append(st)
        rc, sout, serr = st.finish(timeout=START_S)
        assert rc == 0, serr
        return json.loads(sout)

    rtr = start_router()
    # The observer stands for the plant's recorder: pub/sub has no replay, so a subscriber that must see every
    # window reconnects before the workers publish again (docs/scaling.md#fleet): Zenoh's default back-off
    # (1 s doubling to 4 s) could leave it out for seconds after the workers are back.
    conf = loopback_config(connect_ports=(port,), mode="client")
    conf.insert_json5("connect/retry", json.dumps({"period_init_ms": 100, "period_max_ms": 200,
                                                   "period_increase_factor": 2}))
    with zenoh.open(conf) as obs:   # the observer
        col = Collector(obs)
        try:
            pub = spawn_program("history_publisher", "--mode", "client", "--connect", port, "--loops", *LOOPS,
                                "--n", N, "--batch", BATCH, "--pause", PAUSE_S, "--go", tmp / "go",
                                "--gate", f"{GATE_JOIN}:{tmp / 'join'}", "--gate", f"{GATE_RESTART}:{tmp / 'restart'}",
                                "--gate", f"{GATE_OUT}:{tmp / 'out'}", "--gate", f"{GATE_BACK}:{tmp / 'back'}")
            procs.append(pub)
            w = {k: start_worker(k, 1) for k in ("w1", "w2", "w3")}   # their imports overlap
            for p in w.values():
                p.wait_for("cpa-stream watch: watching", timeout=START_S)
            wait_until(lambda: settled(obs, ["w1", "w2", "w3"]), 120, "three members agreeing on the split",
                       poll_s=0.2)
            (tmp / "go").touch()
            pub.wait_for("publishing", timeout=START_S)
            victim = [k for k in LOOPS if owner_of(k, ["w1", "w2", "w3"]) == "w2"]
            wait_until(lambda: all(len(col.docs(k)) >= 5 for k in victim), 120, "w2's first windows", poll_s=0.05,
                       detail=lambda: stacks(w["w2"]))
            w["w2"].popen.send_signal(signal.SIGKILL)
            killed_s = time.time()
            w["w2"].popen.wait(10)
            taken = lambda: [d for k in victim for d in col.docs(k) if d["owner"] != "w2"]  # noqa: E731
            wait_until(taken, 60, "a window of w2's loops from another owner", poll_s=0.02)
            first_after_kill_s = min(d["_at"] for d in taken()) - killed_s
            wait_until(lambda: settled(obs, ["w1", "w3"]), 60, "w1 and w3 holding every loop", poll_s=0.2)
            status = status_json()
            pub.wait_for(f"gate {GATE_JOIN}", timeout=300)
            w["w4"] = worker("w4", 1)
            wait_until(lambda: settled(obs, ["w1", "w3", "w4"]), 120, "w4 joining", poll_s=0.2)
            (tmp / "join").touch()
            pub.wait_for(f"gate {GATE_RESTART}", timeout=300)
            w["w2b"] = worker("w2", 2)
            everyone = ["w1", "w2", "w3", "w4"]
            wait_until(lambda: settled(obs, everyone), 120, "w2 back", poll_s=0.2)
            (tmp / "restart").touch()
            # the router outage: killed with the plant publishing, restarted on the same endpoint
            pub.wait_for(f"gate {GATE_OUT}", timeout=300)
            phase_s = time.time()
            (tmp / "out").touch()
            # mid-stream: once the plant's batches after the gate are being assessed, windows are in flight
            wait_until(lambda: any(d["end_s"] >= GATE_OUT * BATCH + HOP for d in col.docs(LOOPS[0])), 60,
                       "a window after the outage gate", poll_s=0.01)
            rtr.popen.send_signal(signal.SIGKILL)
            rtr.popen.wait(10)
            out_s = time.time()
            pub.wait_for(f"gate {GATE_BACK}", timeout=300)
            rtr = start_router()
            back_s = time.time()
            (tmp / "back").touch()
            # converged: the four agree on the split and every loop has a window from its owner since the return
            fresh = lambda: all(any(d["_at"] > back_s and d["owner"] == owner_of(k, everyone)  # noqa: E731
                                    for d in col.docs(k)) for k in LOOPS)
            wait_until(lambda: fresh() and settled(obs, everyone), 120,
                       "the four members agreeing again after the outage, a window of every loop since", poll_s=0.05,
                       detail=lambda: outage_state(obs, col, everyone, back_s))
            converged_s = time.time() - back_s
            status_after = status_json()
            phase_s = time.time() - phase_s
            pub.wait_for("published", timeout=300)
            done = wait_until(lambda: all({d["window"] for d in col.docs(k)} >= set(range(WINDOWS)) for k in LOOPS),
                              180, "every window of every loop", poll_s=0.1, detail=lambda: missing(col))
            for k in ("w1", "w3", "w4", "w2b"):
                w[k].popen.send_signal(signal.SIGTERM)
            outs = {}
            for k in ("w1", "w3", "w4", "w2b"):
                wrc, _, werr = w[k].finish(timeout=120)
                assert wrc == 0, werr
                outs[k] = json.loads((tmp / (f"{k}-1.json" if k != "w2b" else "w2-2.json")).read_text())
            pub.release()
        finally:
            for p in procs:
                p.kill()
        col.sub.undeclare()
    return {"got": col.got, "done": done, "status": status, "victim": victim, "outs": outs,
            "first_after_kill_s": first_after_kill_s, "status_after": status_after,
            "outage": {"out_s": out_s, "back_s": back_s, "converged_s": converged_s, "phase_s": phase_s}}


def _by_window(docs: list[dict]) -> dict[int, list[dict]]:
    out: dict[int, list[dict]] = {}
    for d in docs:
        out.setdefault(d["window"], []).append(d)
    return out


def _outage_copies(same: list[dict], outage: dict) -> bool:
    """One window's copies are the outage's: the first put shortly before the router's kill, the others after its return."""
    first, *rest = sorted(same, key=lambda d: d["_at"])
    return first["_at"] >= outage["out_s"] - BEFORE_KILL_S and all(d["_at"] >= outage["back_s"] for d in rest)


def test_every_window_arrives_and_duplicates_only_across_a_handover_or_the_outage(run):
    dup_windows = 0
    for loop, docs in run["got"].items():
        by_window = _by_window(docs)
        assert set(by_window) == set(range(WINDOWS)), loop                     # nothing lost
        handover = 0
        for w, same in by_window.items():
            if len(same) > 1:
                # each copy under its own (owner, epoch), with the same assessment
                assert len({(d["owner"], d["epoch"]) for d in same}) == len(same), (loop, w, same)
                assert all(d["assessment"]["harris"] == same[0]["assessment"]["harris"] for d in same)
                assert all(d["seed"] == same[0]["seed"] for d in same)
                if not _outage_copies(same, run["outage"]):    # else: two owners across a handover
                    dup_windows += 1
                    handover += len(same) - 1
                    assert len({d["owner"] for d in same}) == len(same), (loop, w, [d["owner"] for d in same])
        # never two owners for more than one window at a handover: this loop changed owner at most 3 times
        assert handover <= 3, loop
    assert dup_windows <= 3 * len(LOOPS)


def test_each_window_carries_its_owner_and_epochs_increase_at_each_handover(run):
    for loop, docs in run["got"].items():
        by_window = _by_window(docs)
        epochs = [max(d["epoch"] for d in by_window[w]) for w in sorted(by_window)]
        assert epochs == sorted(epochs), loop               # a later window never under an older epoch
        owners = {d["epoch"]: d["owner"] for d in docs}
        assert len(owners) == len({d["epoch"] for d in docs})   # one owner per epoch


def test_takeover_after_a_kill_is_fast(run):
    # target: under one hop plus 10 s (a hop is HOP samples, PAUSE_S s of wall time per BATCH samples)
    hop_s = HOP / BATCH * PAUSE_S
    assert 0 < run["first_after_kill_s"] < hop_s + 10.0, run["first_after_kill_s"]


def test_each_membership_change_moves_only_what_rendezvous_hashing_moves(run):
    changes = {(("w1", "w2", "w3"), ("w1", "w3")), (("w1", "w3"), ("w1", "w3", "w4")),
               (("w1", "w3", "w4"), ("w1", "w2", "w3", "w4"))}
    gained = {}
    for k, out in run["outs"].items():
        for h in out["worker"]["handovers"]:
            if h["reason"] == "membership" and (h["joined"] or h["left"]):
                gained.setdefault(tuple(h["members"]), 0)
                gained[tuple(h["members"])] += h["gained"]
    for before, after in changes:
        expect = len(moved(LOOPS, before, after))
        # each change's new owners report it; the worker that left or joined is counted by the others too
        newcomer = set(after) - set(before)
        got = gained.get(tuple(sorted(after)), 0)
        if newcomer:   # the newcomer's own "start" takes its share: the others only give
            start = next(h["gained"] for k, out in run["outs"].items() for h in out["worker"]["handovers"]
                         if h["reason"] == "start" and tuple(h["members"]) == tuple(sorted(after)))
            assert start == expect, (before, after)
        else:
            assert got == expect, (before, after, gained)
        assert abs(expect - len(LOOPS) / max(len(before), len(after))) <= len(LOOPS) / 3


def test_status_shows_every_loop_owned_after_the_kill_and_the_handover(run):
    st = run["status"]
    rows = {r["loop"]: r for r in st["loops"]}
    assert set(rows) == set(LOOPS)
    assert all(r["state"] != "unassessed" for r in rows.values()), st["counts"]
    assert {r["worker"] for r in rows.values()} <= {"w1", "w3"}
    fleet = {w["worker"]: w for w in st["workers"]}
    assert sorted(fleet) == ["w1", "w3"] and all(w["shard"] == "fleet" for w in fleet.values())
    for w in fleet.values():
        assert sorted(w["members"]) == ["w1", "w3"]
        kill = [h for h in w["handovers"] if "w2" in h["left"]]
        assert kill and kill[-1]["at_s"] > 0 and kill[-1]["gained"] > 0


def test_published_windows_equal_the_pipeline_on_the_same_data(run):
    # every loop that changed owner (w2's, w4's, and those that went back to w2) plus two that never did
    moved_loops = {k for k in LOOPS if len({d["owner"] for d in run["got"][k]}) > 1}
    steady = [k for k in LOOPS if k not in moved_loops][:2]
    check = sorted(moved_loops) + steady
    assert set(run["victim"]) <= moved_loops and len(steady) == 2
    cfg = load_config(CONFIG)
    direct = {}
    with Pipeline(cfg, mode="inline", on_result=lambda r: direct.__setitem__((r.loop, r.window), r)) as p:
        for i, k in enumerate(LOOPS):
            if k in check:
                p.feed(f"plant/s/{k}/y", (np.arange(N, dtype=float), _signal(i)))
    for loop in check:
        for d in run["got"][loop]:
            ref = window_record(direct[(loop, d["window"])])
            assert d["seed"] == ref["seed"]
            point, ref_point = d["assessment"].pop("point"), ref.pop("point")
            assert d["assessment"] == ref, (loop, d["window"], d["owner"])
            assert point["order"] == ref_point["order"]


def test_no_window_was_lost_and_workers_report_their_moves(run):
    for k, out in run["outs"].items():
        wk = out["worker"]
        assert wk["lost_windows"] == {}, k
        assert wk["shard"] == "fleet"
    assert sum(out["worker"]["history_samples"] for out in run["outs"].values()) > 0


def test_after_the_router_returns_the_members_split_again_with_one_owner_per_loop(run):
    everyone = ["w1", "w2", "w3", "w4"]
    back_s = run["outage"]["back_s"]
    for loop, docs in run["got"].items():
        after = [d for d in docs if d["_at"] > back_s]
        assert after, loop
        # two workers never both publish a loop for more than one window after the return (the fencing epoch)
        two = [w for w, same in _by_window(after).items() if len({d["owner"] for d in same}) > 1]
        assert len(two) <= 1, (loop, two)
        last = max(after, key=lambda d: (d["window"], d["epoch"]))
        assert last["owner"] == owner_of(loop, everyone), (loop, last["owner"])   # converged on the hash's split
        tail = [d for d in after if d["window"] > BACK_WINDOW]
        assert {d["owner"] for d in tail} == {last["owner"]}, loop
        assert len({d["epoch"] for d in tail}) == 1, loop                         # and on one epoch


def test_the_fleet_reconverges_soon_after_the_router_returns(run):
    # Zenoh's client reconnects with a back-off of at most 4 s (connect/retry/period_max_ms), then the settle
    # time and one history fetch
    assert 0 < run["outage"]["converged_s"] < 4.0 + 1.0 + 10.0, run["outage"]


def test_status_after_the_outage_shows_every_loop_owned_and_the_reconnection(run):
    st = run["status_after"]
    rows = {r["loop"]: r for r in st["loops"]}
    assert set(rows) == set(LOOPS) and all(r["state"] != "unassessed" for r in rows.values()), st["counts"]
    assert all(rows[k]["worker"] == owner_of(k, ["w1", "w2", "w3", "w4"]) for k in LOOPS)
    fleet = {w["worker"]: w for w in st["workers"]}
    assert sorted(fleet) == ["w1", "w2", "w3", "w4"]
    for w in fleet.values():
        assert sorted(w["members"]) == ["w1", "w2", "w3", "w4"]
        back = [h for h in w["handovers"] if h["reason"] == "reconnect" and h["at_s"] >= run["outage"]["back_s"]]
        assert back, w["handovers"]


def test_report(run, capsys):
    """Not a check: the numbers docs/scaling.md#fleet quotes (``pytest tests/test_fleet.py -s -k report``)."""
    dups = sum(len(v) - len({d["window"] for d in v}) for v in run["got"].values())
    moves = {k: [(h["reason"], h["members"], h["gained"], h["lost"], h["first_window_s"])
                 for h in out["worker"]["handovers"]] for k, out in run["outs"].items()}
    with capsys.disabled():
        print(f"\nfleet: kill -> first window by the new owner {run['first_after_kill_s']:.2f} s; "
              f"duplicate windows {dups} over {len(LOOPS)} loops x {WINDOWS} windows")
        o = run["outage"]
        out_dups = [sum(len(v) - 1 for v in _by_window(docs).values() if len(v) > 1 and _outage_copies(v, o))
                    for docs in run["got"].values()]
        print(f"router outage: down {o['back_s'] - o['out_s']:.2f} s; restart -> every loop's owner publishing "
              f"again {o['converged_s']:.2f} s; duplicate windows around the outage per loop: "
              f"{min(out_dups)}..{max(out_dups)} (total {sum(out_dups)}); the outage's part of the run "
              f"{o['phase_s']:.1f} s")
        for k, m in moves.items():
            print(f"  {k}: {m}")
