"""Fleet at plant scale: ``--fleet`` workers on one machine, one SIGKILLed mid-run; what is lost, how late.

    OPENBLAS_NUM_THREADS=1 python benchmarks/fleet_scale.py --loops 10000 --fleet 3 --kill-at-s 40
    OPENBLAS_NUM_THREADS=1 python benchmarks/fleet_scale.py --loops 1000 --measure-s 60     # a quick run

Set-up (all over loopback, like ``benchmarks/plant_scale.py``, whose plant and collector it reuses):

* this process is the **router** and collects every ``cpa/<loop>/window``;
* a child process is the plant *and* its historian: ``--loops`` 1 Hz loops in
  batched messages (plant time = wall time), each loop first given the history
  its first window needs, every sample also kept in a
  :class:`~cpa_stream.bus.history.HistoryServer` that answers ``_time`` queries;
  loop ``k``'s grid anchor ``t0_s`` is its first sample, so window ends are
  spread over a hop;
* ``--fleet`` ``cpa-stream watch --fleet`` workers (window 1000, hop 500, B = 500,
  AIC, the defaults of a plant) share the loops; the run starts once their
  documents agree on the members and together hold every loop once;
* at ``t0 + --kill-at-s`` one worker is SIGKILLed; the others take its loops over.

Reported: windows due in the measured span and how many arrived (none may be
missing), duplicates (allowed: the window in flight at the kill), latency from a
window's end to its arrival for all windows and for the killed worker's loops
after the kill, the time from the kill to the first window of a taken loop by its
new owner, and the loops each survivor took. Timings on a shared machine are
noisy: the load average is printed with them.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tests"))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from plant_scale import HOP, REPS, WINDOW, load, offsets  # noqa: E402  (benchmarks/plant_scale.py, beside this)


def config_text(n: int, t0: float) -> str:
    start = t0 - WINDOW + offsets(n)
    body = "".join(f'[[loop]]\nname = "L{k:05d}"\nts_s = 1.0\nt0_s = {start[k]:.1f}\ndelay_samples = 3\n'
                   f'y = "plant/scale/L{k:05d}/y"\n' for k in range(n))
    return (f'[defaults]\nwindow = {WINDOW}\nhop = {HOP}\nreps = {REPS}\norder = "aic"\nmax_order = 20\n'
            f'seed = 1\nreorder_samples = 0\nbacklog = "keep_all"\n{body}')


def plant(port: int, n: int, t0: float, batch_s: int, duration_s: float, go: str) -> None:
    """Publish ``n`` loops (history to ``t0``, then real-time batches) and answer history queries."""
    import zenoh
    from helpers_zenoh import loopback_config
    from scipy.signal import lfilter

    from cpa_stream.bus.history import HistoryServer
    from cpa_stream.payload import encode_samples

    rng = np.random.default_rng(7)
    length = WINDOW + int(duration_s) + 2 * batch_s
    phi = 0.3 + 0.6 * rng.random(n)
    e = rng.standard_normal((n, length))
    y = np.empty_like(e)
    for k in range(n):
        y[k] = lfilter([1.0], [1.0, -phi[k]], e[k])
    off = offsets(n)
    start = t0 - WINDOW + off
    with zenoh.open(loopback_config(None, (port,), "client")) as session:
        hist = HistoryServer(session, "plant/scale/**", capacity=length)
        keys = [f"plant/scale/L{k:05d}/y" for k in range(n)]
        pubs = [session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK) for key in keys]
        while not Path(go).exists():
            time.sleep(0.05)
        for k in range(n):
            m = WINDOW - off[k]
            t = start[k] + np.arange(m, dtype=float)
            hist.add(keys[k], t, y[k, :m])
            pubs[k].put(encode_samples(t, y[k, :m]))
        print(f"plant: history sent {time.time() - t0:+.1f} s from t0", file=sys.stderr, flush=True)
        j = 1
        while t0 + j * batch_s <= t0 + duration_s:
            due = t0 + j * batch_s
            time.sleep(max(0.0, due - time.time()))
            lo = WINDOW - off + (j - 1) * batch_s
            ts = t0 + (j - 1) * batch_s + np.arange(batch_s, dtype=float)
            for k in range(n):
                hist.add(keys[k], ts, y[k, lo[k]:lo[k] + batch_s])
                pubs[k].put(encode_samples(ts, y[k, lo[k]:lo[k] + batch_s]))
            j += 1
        print("plant: done", file=sys.stderr, flush=True)
        while True:                       # keep answering history queries until killed
            time.sleep(1.0)


class Collector:
    def __init__(self, session):
        self.lock = threading.Lock()
        self.docs: dict[tuple[str, int], list[tuple[float, str, float]]] = {}
        self.sub = session.declare_subscriber("cpa/*/window", self._on)

    def _on(self, sample) -> None:
        now = time.time()
        doc = json.loads(sample.payload.to_bytes())
        with self.lock:
            self.docs.setdefault((doc["loop"], int(doc["window"])), []).append(
                (now, doc.get("owner", ""), float(doc["end_s"])))


def documents(router) -> dict[str, dict]:
    out = {}
    for r in router.get("cpa/@workers/**", timeout=20):
        if r.ok is not None:
            d = json.loads(r.ok.payload.to_bytes())
            out[d["worker"]] = d
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--loops", type=int, default=10000)
    p.add_argument("--fleet", type=int, default=3, help="watch --fleet workers (default 3)")
    p.add_argument("--workers", type=int, default=1, help="watch --workers of each fleet worker (default 1)")
    p.add_argument("--batch-s", type=int, default=5)
    p.add_argument("--kill-at-s", type=float, default=40.0, help="seconds after t0 to SIGKILL one worker")
    p.add_argument("--measure-s", type=float, default=120.0, help="seconds after t0 whose due windows are counted")
    p.add_argument("--grace-s", type=float, default=60.0, help="seconds after that for late windows")
    p.add_argument("--lead-s", type=float, default=10.0)
    p.add_argument("--drain-s", type=float, default=600.0,
                   help="seconds a stopped worker gets to assess and publish what it still holds (default 600)")
    p.add_argument("--json", default=None)
    p.add_argument("--plant-child", default=None, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.plant_child:
        plant(*json.loads(args.plant_child))
        return 0
    import zenoh
    from helpers_zenoh import free_port, loopback_config

    n = args.loops
    port = free_port()
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", PYTHONPATH=str(REPO), RUST_LOG="zenoh=warn")
    res: dict = {"loops": n, "fleet": args.fleet, "load_start": load()}
    with tempfile.TemporaryDirectory(prefix="fleet_scale_") as tmp, \
            zenoh.open(loopback_config(port, mode="router")) as router:
        tmp = Path(tmp)
        col = Collector(router)
        ids = [f"f{i + 1}" for i in range(args.fleet)]
        procs: dict[str, subprocess.Popen] = {}
        try:
            # the grid anchors are in the config the workers read: t0 far enough ahead for them to start and settle
            t0 = float(int(time.time() + args.lead_s + 60 + 0.004 * n))
            (tmp / "loops.toml").write_text(config_text(n, t0))
            horizon = args.measure_s + args.grace_s
            plant_p = subprocess.Popen([sys.executable, __file__, "--plant-child",
                                        json.dumps([port, n, t0, args.batch_s, horizon, str(tmp / "go")])],
                                       cwd=REPO, env=env, stderr=subprocess.PIPE, text=True)
            procs["plant"] = plant_p
            for wid in ids:
                procs[wid] = subprocess.Popen(
                    [sys.executable, "-m", "cpa_stream.cli.main", "watch", "--config", str(tmp / "loops.toml"),
                     "-m", "client", "-e", f"tcp/127.0.0.1:{port}", "--fleet", "--worker-id", wid,
                     "--fleet-settle", "5", "--workers", str(args.workers), "--save", str(tmp / f"{wid}.rrd"),
                     "--json", str(tmp / f"{wid}.json"), "--history-timeout", "60"],
                    cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            settle = time.time()
            while True:
                docs = documents(router)
                held = sorted(loop for d in docs.values() for loop in d.get("loops", {}))
                if len(docs) == args.fleet and all(len(d.get("members") or []) == args.fleet for d in docs.values()) \
                        and len(held) == n and len(set(held)) == n:
                    break
                if time.time() > t0 - args.lead_s:
                    raise SystemExit(f"the fleet did not settle before t0 (held {len(held)} of {n} loops)")
                time.sleep(1.0)
            res["settle_s"] = time.time() - settle
            (tmp / "go").touch()
            victim_id = ids[1]
            victims = set(docs[victim_id]["loops"])
            time.sleep(max(0.0, t0 + args.kill_at_s - time.time()))
            procs[victim_id].send_signal(signal.SIGKILL)
            killed = time.time()
            procs[victim_id].wait(30)
            time.sleep(max(0.0, t0 + horizon - time.time()))
            after = documents(router)
            cut = time.time()                 # windows arriving later are late, not lost: the workers' flush follows
        finally:
            for name, proc in procs.items():
                if name != "plant" and proc.poll() is None:
                    proc.send_signal(signal.SIGTERM)
            for name, proc in procs.items():
                if name != "plant":
                    try:
                        proc.wait(args.drain_s)
                    except subprocess.TimeoutExpired:
                        proc.kill()
            procs["plant"].kill()
        col.sub.undeclare()
        outs = {}
        for wid in ids:
            try:
                outs[wid] = json.loads((tmp / f"{wid}.json").read_text())["worker"]
            except (OSError, ValueError, KeyError):
                pass
    off = offsets(n)
    lo, hi = t0, t0 + args.measure_s
    due = [(f"L{k:05d}", w) for k in range(n) for w in range(0, 4) if lo <= t0 + off[k] + w * HOP < hi]
    got = {d: col.docs[d] for d in due if d in col.docs}
    missing = [d for d in due if d not in got]
    late = sum(v[0][0] > cut for v in got.values())
    lat = [v[0][0] - v[0][2] for v in got.values()]
    taken = [(d, v) for d, v in got.items() if d[0] in victims and v[0][0] > killed]
    lat_taken = [v[0][0] - max(v[0][2], killed) for _, v in taken]
    first_new = min((v[0][0] for (loop, _), v in col.docs.items() if loop in victims and v[0][0] > killed
                     and v[0][1] != victim_id), default=float("nan"))
    pct = lambda xs, q: float(np.percentile(xs, q)) if xs else float("nan")  # noqa: E731
    res.update(due=len(due), arrived=len(got), late=late, missing=len(missing), missing_examples=missing[:5],
               duplicates=sum(len(v) - 1 for v in col.docs.values()), victims=len(victims),
               latency_s={q: pct(lat, q) for q in (50, 95, 99, 100)},
               taken_latency_s={q: pct(lat_taken, q) for q in (50, 95, 100)}, taken_windows=len(taken),
               kill_to_first_new_owner_window_s=first_new - killed,
               moves={w: [(h["reason"], h["gained"], h["lost"], h.get("first_window_s")) for h in o["handovers"]]
                      for w, o in outs.items()},
               lost_windows={w: o.get("lost_windows") for w, o in outs.items()},
               survivors=sorted(after), load_end=load())
    print(f"{n} loops on {args.fleet} fleet workers ({args.workers} assessment process(es) each), one killed at "
          f"t0+{args.kill_at_s:g} s: due {res['due']}, arrived {res['arrived']} ({late} only after the measured span + "
          f"grace, in the workers' final flush), missing {res['missing']}, "
          f"duplicates {res['duplicates']}; latency p50/p95/max {res['latency_s'][50]:.1f}/{res['latency_s'][95]:.1f}/"
          f"{res['latency_s'][100]:.1f} s; the killed worker's {len(victims)} loops: {len(taken)} windows after the "
          f"kill, latency p50/p95/max {res['taken_latency_s'][50]:.1f}/{res['taken_latency_s'][95]:.1f}/"
          f"{res['taken_latency_s'][100]:.1f} s; kill -> first window by a new owner "
          f"{res['kill_to_first_new_owner_window_s']:.1f} s; load {res['load_start']} -> {res['load_end']}", flush=True)
    for w, m in res["moves"].items():
        print(f"  {w}: {m}; lost {res['lost_windows'][w] or 'none'}", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=2, default=str))
    return 0 if not missing else 3


if __name__ == "__main__":
    sys.exit(main())
