"""Three ``watch --shard K/3`` workers and a router-mode session over loopback; one worker killed and restarted.

One scripted run (module fixture):

* this test process opens a Zenoh session in **router** mode and collects
  every ``cpa/<loop>/window`` put;
* a publisher process (client) is the plant historian: it puts batches of 9
  loops' ``y`` and answers ``_time`` history queries (:class:`HistoryServer`);
* three ``cpa-stream watch --shard K/3 --state FILE`` workers (clients) split
  the loops by hash;
* once worker 2/3 has published some windows it is **SIGKILLed**; while it is
  down ``cpa-stream status --config`` must show its loops as ``unassessed``;
  then it is started again with the same arguments and resumes.

Then: every loop's windows 0..W-1 arrived (no loss), each once except at most the
one window whose put was in flight at the SIGKILL (republished, identical), the
restarted worker says it resumed from history, and every published
window equals the same window computed directly by the pipeline on the same
data (the recomputed windows are the ones the dead worker would have sent).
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

from cpa_stream.stream.records import window_record
from cpa_stream.config import load_config
from cpa_stream.stream import Pipeline
from cpa_stream.stream.sharding import parse_shard
from cpa_stream.bus.worker import workers_key

pytestmark = pytest.mark.slow   # system test: three watch workers, a publisher and status in their own processes

LOOPS = [f"L{i}" for i in range(9)]
N, BATCH, PAUSE_S = 1200, 20, 0.12
WINDOW, HOP = 40, 20
WINDOWS = (N - WINDOW) // HOP + 1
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


def _worker(tmp, port: int, k: int, run: int):
    # worker 3 subscribes plant/s/** and filters (the large-shard path), the others their own tags
    extra = ["--max-subscriptions", "1"] if k == 3 else []
    return spawn(["cpa_stream.cli.main", "watch", "--config", str(tmp / "loops.toml"), "-m", "client", "-e",
                  f"tcp/127.0.0.1:{port}", "--shard", f"{k}/3", "--worker-id", f"w{k}", "--state",
                  str(tmp / f"w{k}.state"), "--save", str(tmp / f"w{k}-{run}.rrd"), "--json",
                  str(tmp / f"w{k}-{run}.json"), *extra])


class Collector:
    def __init__(self, session):
        self.lock = threading.Lock()
        self.got: dict[str, list[dict]] = {k: [] for k in LOOPS}
        self.sub = session.declare_subscriber("cpa/*/window", self._on)

    def _on(self, sample) -> None:
        doc = json.loads(sample.payload.to_bytes())
        with self.lock:
            self.got.setdefault(doc["loop"], []).append(doc)

    def count(self, loops) -> int:
        with self.lock:
            return sum(len(self.got[k]) for k in loops)

    def wait(self, pred, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if pred():
                return True
            time.sleep(0.1)
        return pred()


def subscribed(router, worker_id: str) -> bool:
    """A round trip router → worker → router on the worker's presence queryable.

    The worker declares its presence, then its subscribers, then prints its ready line; a reply
    that comes back after that line travels behind those declarations, so the router (this process)
    then knows every subscriber of the worker and routes the first batch to it.
    """
    return any(r.ok is not None for r in router.get(workers_key("cpa", worker_id), timeout=5))


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("scale")
    (tmp / "loops.toml").write_text(CONFIG)
    port = free_port()
    victim = [k for k in LOOPS if parse_shard("2/3").owns(k)]
    procs = []
    with zenoh.open(loopback_config(port, mode="router")) as router:
        col = Collector(router)
        try:
            pub = spawn_program("history_publisher", "--mode", "client", "--connect", port, "--loops", *LOOPS,
                                "--n", N, "--batch", BATCH, "--pause", PAUSE_S, "--go", tmp / "go")
            workers = {k: _worker(tmp, port, k, 1) for k in (1, 2, 3)}
            procs += [pub, *workers.values()]
            for k, w in workers.items():
                w.wait_for("cpa-stream watch: watching", timeout=START_S)
                wait_until(lambda k=k: subscribed(router, f"w{k}"), 60, f"worker w{k}'s presence to answer the router",
                           poll_s=0.05)
            (tmp / "go").touch()
            pub.wait_for("publishing", timeout=START_S)
            assert col.wait(lambda: col.count(victim) >= 6 * len(victim), 120), "worker 2/3 published nothing"
            workers[2].popen.send_signal(signal.SIGKILL)
            workers[2].popen.wait(10)
            killed_at = {k: len(col.got[k]) for k in victim}
            status = spawn(["cpa_stream.cli.main", "status", "-m", "client", "-e", f"tcp/127.0.0.1:{port}",
                            "--config", str(tmp / "loops.toml"), "--timeout", "30", "--json", "-"])
            procs.append(status)
            rc, sout, serr = status.finish(timeout=START_S)
            assert rc == 0, serr
            restarted = _worker(tmp, port, 2, 2)
            procs.append(restarted)
            restarted.wait_for("cpa-stream watch: watching", timeout=START_S)
            pub.wait_for("published", timeout=300)
            done = col.wait(lambda: all(len(col.got[k]) >= WINDOWS for k in LOOPS), 180)
            for w in (workers[1], workers[3], restarted):
                w.popen.send_signal(signal.SIGTERM)
            # A duplicate put would be on its way now: once the workers have exited their puts have all
            # reached this router (a session's data goes before its close), so col.got is complete.
            for name, w in (("w1", workers[1]), ("w3", workers[3]), ("w2b", restarted)):
                wrc, _, werr = w.finish(timeout=120)
                assert wrc == 0, werr
            pub.release()
            outs = {name: json.loads((tmp / f"{name[:2]}-{1 if name != 'w2b' else 2}.json").read_text())
                    for name in ("w1", "w3", "w2b")}
        finally:
            for p in procs:
                p.kill()
        col.sub.undeclare()
    return {"got": col.got, "done": done, "status": json.loads(sout), "victim": victim, "killed_at": killed_at,
            "outs": outs, "tmp": tmp}


def test_every_window_arrives_and_only_an_in_flight_one_twice(run):
    missing = {k: sorted(set(range(WINDOWS)) - {d["window"] for d in v}) for k, v in run["got"].items()}
    assert run["done"], {"missing": {k: m for k, m in missing.items() if m}, "victim": run["victim"],
                         "killed_at": run["killed_at"], "restarted": run["outs"]["w2b"].get("worker"),
                         "events": run["outs"]["w2b"].get("events")}
    resumed = run["outs"]["w2b"]["worker"]["resumed"]
    dups = []
    for loop, docs in run["got"].items():
        wins = [d["window"] for d in docs]
        assert sorted(set(wins)) == list(range(WINDOWS)), loop                  # no loss
        dups += [(loop, w) for w in sorted(set(wins)) if wins.count(w) > 1]
    # A put has no acknowledgement: a window whose put was in flight when SIGKILL hit is not in the resume log
    # and is republished after the restart (at-least-once). The worker assesses one window at a time and logs it
    # only after a round trip through the router, so at most that one window, the first after the resume point.
    assert len(dups) <= 1, dups
    for loop, w in dups:
        assert loop in run["victim"] and w == resumed[loop] + 1, (loop, w, resumed)
        first, again = [d for d in run["got"][loop] if d["window"] == w][:2]
        assert first["seed"] == again["seed"] and first["start_s"] == again["start_s"]
        assert first["assessment"]["harris"] == again["assessment"]["harris"]


def test_the_killed_worker_was_restarted_mid_stream_and_resumed_from_history(run):
    w2 = run["outs"]["w2b"]["worker"]
    assert set(w2["resumed"]) == set(run["victim"])
    # the log may lag the bus by the one window in flight (delivered, its round trip cut by the kill)
    assert all(0 <= run["killed_at"][k] - 2 <= w2["resumed"][k] < WINDOWS - 1 for k in run["victim"])
    assert w2["history_samples"] > 0 and w2["lost_windows"] == {}
    assert run["outs"]["w1"]["worker"]["resumed"] == {} == run["outs"]["w3"]["worker"]["resumed"]


def test_a_wildcard_worker_drops_other_shards_tags_and_counts_them(run):
    w3, w1 = run["outs"]["w3"], run["outs"]["w1"]
    mine = [k for k in LOOPS if parse_shard("3/3").owns(k)]
    assert w3["source"]["messages"] == len(LOOPS) * (N // BATCH)               # it received every tag
    assert w3["worker"]["foreign_messages"] == (len(LOOPS) - len(mine)) * (N // BATCH)
    assert w3["stats"]["samples_in"] == len(mine) * N and w3["stats"]["unknown_topics"] == {}
    assert w1["worker"]["foreign_messages"] == 0 and w1["source"]["messages"] == N // BATCH


def test_status_shows_the_dead_workers_loops_as_unassessed(run):
    st = run["status"]
    rows = {r["loop"]: r for r in st["loops"]}
    assert set(rows) == set(LOOPS)
    assert sorted(w["worker"] for w in st["workers"]) == ["w1", "w3"]
    for loop, row in rows.items():
        if loop in run["victim"]:
            assert row["state"] == "unassessed" and row["worker"] is None, row
        else:
            assert row["state"] == "ok" and row["worker"] in ("w1", "w3") and row["window"] >= 0, row
    assert st["counts"]["unassessed"] == len(run["victim"])


def test_published_windows_equal_the_pipeline_on_the_same_data(run):
    cfg = load_config(CONFIG)
    direct = {}
    with Pipeline(cfg, mode="inline", on_result=lambda r: direct.__setitem__((r.loop, r.window), r)) as p:
        for i, k in enumerate(LOOPS):
            p.feed(f"plant/s/{k}/y", (np.arange(N, dtype=float), _signal(i)))
    assert len(direct) == len(LOOPS) * WINDOWS
    for loop, docs in run["got"].items():
        for d in docs:
            ref = direct[(loop, d["window"])]
            assert d["seed"] == ref.seed
            rec = window_record(ref)
            # the bootstrap assessment is bit for bit the same; the incremental AR point estimate restarts its
            # running sums at the resume point, so it agrees to rounding only
            point, ref_point = d["assessment"].pop("point"), rec.pop("point")
            assert d["assessment"] == rec, (loop, d["window"])
            assert point["order"] == ref_point["order"]
            assert point["sigma2"] == pytest.approx(ref_point["sigma2"], rel=1e-9)   # the record keeps one ξ


def test_each_worker_wrote_its_own_recording_and_they_merge_by_loop(run):
    from replay.rrd import merge_recordings

    tmp, resumed = run["tmp"], run["outs"]["w2b"]["worker"]["resumed"]
    merged = merge_recordings([tmp / "w1-1.rrd", tmp / "w3-1.rrd", tmp / "w2-2.rrd"])
    assert set(merged) == set(LOOPS)
    for loop, wins in merged.items():
        got = [w["window"] for w in wins]
        if loop in run["victim"]:
            # The restarted worker's grid starts at its first (history) sample, the start of the window after the
            # resume point: its recording holds exactly the windows it assessed, with no incomplete placeholders
            # for windows 0..resume point. (The killed worker's own .rrd, cut by SIGKILL, is not merged.)
            assert got == list(range(resumed[loop] + 1, WINDOWS)), loop
        else:
            assert got == list(range(WINDOWS)), loop
        assert all(w["complete"] for w in wins), loop
    restarted = run["outs"]["w2b"]
    assert restarted["stats"]["windows"]["incomplete"] == 0 and restarted["events"].get("gap", 0) == 0
