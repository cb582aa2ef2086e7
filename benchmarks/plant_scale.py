"""Plant scale: how many 1 Hz loops one ``cpa-stream watch`` keeps in real time on this machine.

    OPENBLAS_NUM_THREADS=1 python benchmarks/plant_scale.py                        # ramp 1000 … 15000 loops
    OPENBLAS_NUM_THREADS=1 python benchmarks/plant_scale.py --levels 10000 --measure-s 60
    OPENBLAS_NUM_THREADS=1 python benchmarks/plant_scale.py --executors-only        # threads vs processes
    OPENBLAS_NUM_THREADS=1 python benchmarks/plant_scale.py --levels 25000 --encoding binary

Set-up per level (all over loopback, nothing else reachable):

* this process opens a **router**-mode Zenoh session and collects every
  ``cpa/<loop>/window`` result;
* one **fleet** process (a child of this script) is the plant: ``N`` loops, each
  tag on its own key (docs/formats.md#signals-and-topics), emitted in batched messages (one message per
  tag every ``--batch-s`` seconds, plant time = wall time, 1 Hz), JSON or, with ``--encoding binary``,
  the binary payload (docs/formats.md#binary-payload). Loops start
  staggered, so their window ends are spread uniformly over a hop, as in a
  plant whose loops came up at different times; each loop first gets the history
  it needs for its first window in one message (a historian catch-up);
* one ``cpa-stream watch --workers P`` process assesses every loop (window 1000,
  hop 500, B = 500, AR order by AIC, ADF/KPSS on, the Rerun recording written),
  publishing on ``cpa/**``.

Measured over ``--measure-s`` seconds after ``--warm-s`` of warm-up: windows due
(known exactly from the stagger), windows arrived, latency from the window's end
(its last sample's plant time + ts) to the result's arrival on the bus — both the
end-to-end figure and the part after the batch that closed the window was
published (the batching delay itself is the plant's choice) — and the worker's
queue depth (``cpa/@workers/**`` queries, the same ones ``cpa-stream status`` uses), and the CPU
the ``watch`` process itself (ingest: receive, align, dispatch, publish, record) spent per message received
and per loop (µs of CPU per plant second per loop, a figure that does not depend on the machine's load the
way latency does), with the cores the plant side (fleet and router) took from the same machine.
A level is **kept in real time** when ≥ 99 % of the due windows arrived assessed
(complete, no error, ξ present), the p95
of the post-batch latency is under ``--max-latency-s`` and the queue at the end
is not growing.

Baseline, timed in the same run and process: the assessment alone
(:func:`cpa_stream.stream.jobs.run_window`) on windows of the same kind, one
core; "predicted" capacity = P cores × hop / (seconds per window). The printed
ratio measured / predicted is what ingest, alignment, scheduling, IPC, the bus
and the recording leave of the raw assessment capacity. ``--executors`` also
times the same windows on one thread, P threads and P processes (the measurement
behind ``cpa_stream.stream.workers``' choice of processes).

Timings on a shared machine are noisy: the load average is printed with every
number; compare ratios from the same run only.
"""
from __future__ import annotations

import argparse
import concurrent.futures as cf
import json
import multiprocessing as mp
import os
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

WINDOW, HOP, REPS = 1000, 500, 500


def load() -> str:
    return " ".join(f"{x:.1f}" for x in os.getloadavg())


def config_text(n: int) -> str:
    body = "".join(f'[[loop]]\nname = "L{k:05d}"\nts_s = 1.0\ndelay_samples = 3\ny = "plant/scale/L{k:05d}/y"\n'
                   for k in range(n))
    return (f'[defaults]\nwindow = {WINDOW}\nhop = {HOP}\nreps = {REPS}\norder = "aic"\nmax_order = 20\n'
            f'seed = 1\nreorder_samples = 0\n{body}')


def offsets(n: int) -> np.ndarray:
    """Window-end offset of each loop within a hop (uniform stagger)."""
    return (np.arange(n) * HOP) // n


# ---------------------------------------------------------------- the fleet (child process)

def fleet(port: int, n: int, t0: float, batch_s: int, duration_s: float, encoding: str = "json") -> None:
    """Publish ``n`` loops: history up to ``t0``, then real-time batches until ``t0 + duration_s``."""
    import zenoh
    from helpers_zenoh import loopback_config
    from scipy.signal import lfilter

    from cpa_stream.payload import ZENOH_ENCODINGS, encode_samples

    rng = np.random.default_rng(7)
    length = WINDOW + int(duration_s) + 2 * batch_s
    phi = 0.3 + 0.6 * rng.random(n)
    e = rng.standard_normal((n, length))
    y = np.empty_like(e)
    for k in range(n):           # one lfilter per loop: AR(1) with the loop's own pole
        y[k] = lfilter([1.0], [1.0, -phi[k]], e[k])
    off = offsets(n)
    start = t0 - WINDOW + off                     # loop k's first sample (its grid anchor)
    with zenoh.open(loopback_config(None, (port,), "client")) as session:
        keys = [f"plant/scale/L{k:05d}/y" for k in range(n)]
        # session.put, not a publisher declared per key: declaring slows with every key declared, and
        # 25 000 of them kept the fleet 100 s behind its own schedule
        # (docs/performance-notes.md#zenoh-publishing-and-subscribing)
        label = zenoh.Encoding(ZENOH_ENCODINGS[encoding])

        class _Put:
            def __init__(self, key):
                self.key = key

            def put(self, data):
                session.put(self.key, data, encoding=label, congestion_control=zenoh.CongestionControl.BLOCK)

        pubs = [_Put(key) for key in keys]
        time.sleep(1.0)
        sent = 0
        for k in range(n):                        # history catch-up: WINDOW - off_k samples each
            m = WINDOW - off[k]
            pubs[k].put(encode_samples(start[k] + np.arange(m, dtype=float), y[k, :m], encoding=encoding))
            sent += 1
        print(f"fleet: history sent ({sent} messages) {time.time() - t0:+.1f} s from t0", file=sys.stderr, flush=True)
        j = 1
        while t0 + j * batch_s <= t0 + duration_s:
            due = t0 + j * batch_s
            time.sleep(max(0.0, due - time.time()))
            lo = WINDOW - off + (j - 1) * batch_s  # column of plant time t0 + (j-1)·batch_s for each loop
            ts = t0 + (j - 1) * batch_s + np.arange(batch_s, dtype=float)
            for k in range(n):
                pubs[k].put(encode_samples(ts, y[k, lo[k]:lo[k] + batch_s], encoding=encoding))
            lag = time.time() - due
            if lag > batch_s:
                print(f"fleet: batch {j} sent {lag:.1f} s late", file=sys.stderr, flush=True)
            j += 1
        print("fleet: done", file=sys.stderr, flush=True)
        time.sleep(2.0)


# ---------------------------------------------------------------- baseline and executors

def _windows(count: int):
    from scipy.signal import lfilter

    from cpa_stream.config import load_config
    from cpa_stream.stream.alignment import AlignedBlock
    from cpa_stream.stream.jobs import WindowJob
    from cpa_stream.stream.window import SlidingWindows

    cfg = load_config(config_text(1))
    n = WINDOW + HOP * (count - 1)
    y = lfilter([1.0], [1.0, -0.7], np.random.default_rng(3).standard_normal(n))
    sw = SlidingWindows("L00000", ("y",), window=WINDOW, hop=HOP)
    snaps = sw.push(AlignedBlock("L00000", ("y",), 0, 0.0, 1.0, y[None], np.zeros((1, n), np.int8)))
    return [WindowJob(cfg.loops[0], s, 1) for s in snaps]


def _one(job):
    from cpa_stream.stream.jobs import default_assess, run_window

    return run_window(job, default_assess)


def baseline_s(count: int = 8) -> tuple[float, float]:
    """(wall, CPU) seconds per window on one thread; CPU time does not count the other jobs' share."""
    jobs = _windows(count)
    _one(jobs[0])
    t, c = time.perf_counter(), time.thread_time()
    for j in jobs:
        _one(j)
    return (time.perf_counter() - t) / len(jobs), (time.thread_time() - c) / len(jobs)


def gil_probe(count: int = 8) -> dict[str, float]:
    """Assessments beside a pure-Python thread (what ingest is): their slow-down, and the thread's speed."""
    jobs = _windows(count)
    _one(jobs[0])

    def spin(stop, out):
        n = 0
        while not stop.is_set():
            n += 1
        out.append(n)

    t = time.perf_counter()
    for j in jobs:
        _one(j)
    alone = time.perf_counter() - t
    stop, out = threading.Event(), []
    th = threading.Thread(target=spin, args=(stop, out))
    t = time.perf_counter()
    th.start()
    for j in jobs:
        _one(j)
    beside = time.perf_counter() - t
    stop.set()
    th.join()
    rate_beside = out[0] / (time.perf_counter() - t)
    stop, out = threading.Event(), []
    th = threading.Thread(target=spin, args=(stop, out))
    t = time.perf_counter()
    th.start()
    time.sleep(min(beside, 3.0))
    stop.set()
    th.join()
    rate_alone = out[0] / (time.perf_counter() - t)
    return {"assessment_slowdown": beside / alone, "python_thread_speed": rate_beside / rate_alone}


def executors(workers: int, count: int = 16) -> dict[str, float]:
    jobs = _windows(count)
    _one(jobs[0])
    out = {}
    t = time.perf_counter()
    for j in jobs:
        _one(j)
    out["one thread"] = time.perf_counter() - t
    with cf.ThreadPoolExecutor(workers) as ex:
        t = time.perf_counter()
        list(ex.map(_one, jobs))
        out[f"{workers} threads"] = time.perf_counter() - t
    with cf.ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as ex:
        list(ex.map(_one, jobs[:workers]))
        t = time.perf_counter()
        list(ex.map(_one, jobs))
        out[f"{workers} processes"] = time.perf_counter() - t
    return {k: v / len(jobs) for k, v in out.items()}


# ---------------------------------------------------------------- one level

class Collector:
    def __init__(self, session):
        self.lock = threading.Lock()
        self.arrived: dict[tuple[str, int], float] = {}
        self.end_s: dict[tuple[str, int], float] = {}
        self.duplicates = 0
        self.assessed: set[tuple[str, int]] = set()      # complete, no error, ξ present
        self.reasons: dict[str, int] = {}                 # why the others were not assessed
        self.sub = session.declare_subscriber("cpa/*/window", self._on)

    def _on(self, sample) -> None:
        now = time.time()
        doc = json.loads(sample.payload.to_bytes())
        key = (doc["loop"], int(doc["window"]))
        with self.lock:
            if key in self.arrived:
                self.duplicates += 1
            else:
                self.arrived[key] = now
                self.end_s[key] = float(doc["end_s"])
                a = doc.get("assessment") or {}
                if doc.get("complete") and not doc.get("error") and (a.get("harris") or {}).get("xi") is not None:
                    self.assessed.add(key)
                else:
                    why = doc.get("error") or "; ".join(doc.get("flags") or []) or "no assessment"
                    self.reasons[why[:120]] = self.reasons.get(why[:120], 0) + 1


def _presence(session) -> dict:
    for reply in session.get("cpa/@workers/**", timeout=10):
        if reply.ok is not None:
            doc = json.loads(reply.ok.payload.to_bytes())
            return doc.get("stats") or {}
    return {}


def cpu_seconds(pid: int, plant: tuple[int, ...] = ()) -> dict[str, float]:
    """CPU seconds so far of the ``watch`` process itself, of its worker processes, and of the ``plant``
    processes (the fleet child and this router process: they share the machine's cores with the worker)."""
    import psutil

    spent = 0.0
    for p in plant:
        try:
            t = psutil.Process(p).cpu_times()
            spent += t.user + t.system
        except psutil.Error:
            pass
    me = psutil.Process(pid)
    kids = 0.0
    for c in me.children(recursive=True):
        try:
            t = c.cpu_times()
            kids += t.user + t.system
        except psutil.Error:
            pass
    t = me.cpu_times()
    return {"ingest": t.user + t.system, "assessment": kids, "plant": spent}


def watch_evidence(path: Path, log_lines: list[str]) -> dict:
    """What the worker itself saw: gap / resync counts from its ``--json`` and its transport warnings."""
    out: dict = {"watch_events": {}, "watch_gaps": None, "watch_log": []}
    try:
        doc = json.loads(path.read_text())
        out["watch_events"] = doc.get("events", {})
        out["watch_gaps"] = sum(sum((lp.get("gaps") or {}).values()) for lp in doc["stats"]["loops"].values())
    except (OSError, ValueError, KeyError) as exc:
        out["watch_events"] = {"unreadable": f"{type(exc).__name__}: {exc}"}
    keep = [x.strip() for x in log_lines if any(w in x for w in ("WARN", "ERROR", "close", "Close", "lease"))]
    out["watch_log"] = keep[:20]
    return out


def run_level(n: int, args, tmp: Path, tree: Path = REPO, encoding: str | None = None) -> dict:
    """One level; ``tree``: the checkout whose ``watch`` runs (``--compare-with``), ``encoding`` the fleet's."""
    encoding = encoding or args.encoding
    import zenoh
    from helpers_zenoh import free_port, loopback_config

    cfg = tmp / f"loops{n}.toml"
    cfg.write_text(config_text(n))
    port = free_port()
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", PYTHONPATH=str(REPO))
    watch_env = dict(env, RUST_LOG="zenoh=warn", PYTHONPATH=str(tree))        # the worker's transport warnings go to its stderr
    res: dict = {"loops": n, "load_start": load(), "encoding": encoding, "messages_per_s": n / args.batch_s,
                 "watch_tree": str(tree)}
    with zenoh.open(loopback_config(port, mode="router")) as router:
        col = Collector(router)
        watch = subprocess.Popen(
            [sys.executable, "-m", "cpa_stream.cli.main", "watch", "--config", str(cfg), "-m", "client", "-e",
             f"tcp/127.0.0.1:{port}", "--workers", str(args.workers), "--save", str(tmp / f"w{n}.rrd"),
             "--worker-id", "bench", "--json", str(tmp / f"w{n}.json")], cwd=tree, env=watch_env, stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE, text=True)
        ready = time.time()
        watch_log: list[str] = []
        for line in watch.stderr:
            watch_log.append(line)
            if "cpa-stream watch: watching" in line:
                break
        res["watch_start_s"] = time.time() - ready
        threading.Thread(target=lambda: watch_log.extend(watch.stderr), daemon=True).start()
        t0 = float(int(time.time() + args.lead_s + n * args.lead_per_loop_s))
        horizon = args.warm_s + args.measure_s
        fl = subprocess.Popen([sys.executable, __file__, "--fleet-child", json.dumps([port, n, t0, args.batch_s,
                                                                                      horizon + args.batch_s,
                                                                                      encoding])],
                              cwd=REPO, env=env, stderr=subprocess.PIPE, text=True)
        fleet_log: list[str] = []
        threading.Thread(target=lambda: fleet_log.extend(fl.stderr), daemon=True).start()
        lo, hi = t0 + args.warm_s, t0 + horizon
        depth, cpu = [], {}
        while time.time() < hi + args.grace_s:
            time.sleep(5)
            if time.time() > lo:
                if "start" not in cpu:
                    cpu["start"] = (time.time(), cpu_seconds(watch.pid, (fl.pid, os.getpid())),
                                    _presence(router).get("samples_in"))
                st = _presence(router)
                depth.append((time.time() - t0, st.get("queue_depth"), st.get("in_flight")))
            if time.time() > hi and "end" not in cpu:
                cpu["end"] = (time.time(), cpu_seconds(watch.pid, (fl.pid, os.getpid())),
                              _presence(router).get("samples_in"))
        final = _presence(router)
        try:
            fl.wait(60)
        except subprocess.TimeoutExpired:         # a fleet that fell behind its own schedule: say so, go on
            fleet_log.append("fleet: late (still sending 60 s after the last batch was due), stopped")
            fl.kill()
        watch.terminate()
        try:
            watch.wait(120)
        except subprocess.TimeoutExpired:
            watch.kill()
        col.sub.undeclare()
    res.update(watch_evidence(tmp / f"w{n}.json", watch_log))
    if "start" in cpu and "end" in cpu:       # cores used: the ingest process vs its assessment processes
        wall = cpu["end"][0] - cpu["start"][0]
        res["cores_used"] = {k: (cpu["end"][1][k] - cpu["start"][1][k]) / wall for k in ("ingest", "assessment", "plant")}
        # per message the watch actually took in (a starved worker falls behind the fleet's n / batch_s)
        if cpu["start"][2] is not None and cpu["end"][2] is not None and cpu["end"][2] > cpu["start"][2]:
            taken = (cpu["end"][2] - cpu["start"][2]) / args.batch_s
            res["messages_in_per_s"] = taken / wall
            res["ingest_us_per_message"] = (cpu["end"][1]["ingest"] - cpu["start"][1]["ingest"]) / taken * 1e6
            # per sample taken in = per loop per plant second at 1 Hz (a starved worker takes in fewer)
            res["ingest_us_per_loop_s"] = res["ingest_us_per_message"] / args.batch_s
    off = offsets(n)
    due = [(f"L{k:05d}", w) for k in range(n) for w in range(0, 3)
           if lo <= t0 + off[k] + w * HOP < hi]
    got = [col.arrived[d] - col.end_s[d] for d in due if d in col.arrived]
    closing = [col.arrived[d] - (t0 + args.batch_s * np.ceil((col.end_s[d] - t0) / args.batch_s))
               for d in due if d in col.arrived]
    pct = lambda xs, q: float(np.percentile(xs, q)) if xs else float("nan")  # noqa: E731
    res.update(due=len(due), arrived=len(got), assessed=sum(d in col.assessed for d in due),
               duplicates=col.duplicates, not_assessed=dict(col.reasons), windows_per_s=len(got) / args.measure_s,
               loops_per_s=len(got) * HOP / args.measure_s,
               latency_s={q: pct(got, q) for q in (50, 95, 99, 100)},
               after_batch_s={q: pct(closing, q) for q in (50, 95, 99, 100)},
               queue_depth=[d[1] for d in depth], final_queue_depth=final.get("queue_depth"),
               load_end=load(), fleet=[x.strip() for x in fleet_log if "late" in x][:3])
    qd = [d for d in res["queue_depth"] if d is not None]
    growing = len(qd) >= 2 and qd[-1] > max(4 * args.workers, 0.05 * len(due)) and qd[-1] >= qd[0]
    res["kept"] = bool(due) and res["assessed"] >= 0.99 * len(due) and res["after_batch_s"][95] <= args.max_latency_s \
        and not growing
    return res


def report(r: dict) -> str:
    lat, ab = r["latency_s"], r["after_batch_s"]
    return (f"{r['loops']:6d} loops: {'KEPT' if r['kept'] else 'behind'}  due {r['due']}, arrived {r['arrived']} "
            f"({r['assessed']} assessed), "
            f"dup {r['duplicates']}; {r['windows_per_s']:.1f} windows/s = {r['loops_per_s']:.0f} loops/s; "
            f"latency p50/p95/p99/max {lat[50]:.1f}/{lat[95]:.1f}/{lat[99]:.1f}/{lat[100]:.1f} s "
            f"(after the closing batch {ab[50]:.1f}/{ab[95]:.1f}/{ab[99]:.1f}/{ab[100]:.1f} s); "
            f"queue {r['queue_depth']}; load {r['load_start']} -> {r['load_end']}"
            + (f"\n        cores used: {r.get('cores_used')}; ingest {r.get('ingest_us_per_loop_s', float('nan')):.1f} µs CPU "
               f"per loop per plant second, {r.get('ingest_us_per_message', float('nan')):.0f} µs "
               f"CPU per message ({r.get('encoding')} payloads; {r.get('messages_in_per_s', 0):.0f} of "
               f"{r.get('messages_per_s', 0):.0f} messages/s taken in)"
               f"\n        worker saw: {r.get('watch_gaps')} gap samples, events {r.get('watch_events')}"
               + "".join(f"\n        {x}" for x in r.get("fleet", []))
               + "".join(f"\n        worker log: {x[:200]}" for x in r.get("watch_log", [])[:8])))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--levels", default="1000,2500,5000,10000,15000", help="loop counts to ramp through")
    p.add_argument("--bisect", type=int, default=2, help="extra levels between the last kept and the first behind")
    p.add_argument("--workers", type=int, default=2, help="watch --workers (default 2)")
    p.add_argument("--batch-s", type=int, default=5, help="seconds of samples per message per tag (default 5)")
    p.add_argument("--warm-s", type=float, default=20.0)
    p.add_argument("--measure-s", type=float, default=45.0)
    p.add_argument("--grace-s", type=float, default=20.0)
    p.add_argument("--lead-s", type=float, default=8.0, help="seconds before t0 for the history catch-up")
    p.add_argument("--lead-per-loop-s", type=float, default=0.002)
    p.add_argument("--max-latency-s", type=float, default=30.0)
    p.add_argument("--encoding", choices=("json", "binary"), default="json", help="the fleet's payload encoding")
    p.add_argument("--compare-with", default=None, metavar="CHECKOUT",
                   help="before each level, run it with the watch of this other checkout (same payloads): a "
                        "before/after in the same run")
    p.add_argument("--budget-s", type=float, default=900.0, help="stop starting levels after this long")
    p.add_argument("--executors", action="store_true", help="also time one thread vs threads vs processes")
    p.add_argument("--executors-only", action="store_true")
    p.add_argument("--json", default=None, help="write all numbers here")
    p.add_argument("--fleet-child", default=None, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.fleet_child:
        fleet(*json.loads(args.fleet_child))
        return 0
    out: dict = {"cores": len(os.sched_getaffinity(0)), "load": load()}
    if args.executors or args.executors_only:
        ex = executors(args.workers)
        out["executors_ms"] = {k: v * 1e3 for k, v in ex.items()}
        one = ex["one thread"]
        print("executors, ms per window: " + ", ".join(f"{k} {v * 1e3:.1f} ({one / v:.2f}x)" for k, v in ex.items())
              + f"  [load {load()}]", flush=True)
        g = out["gil"] = gil_probe()
        print(f"GIL: assessments beside a pure-Python thread take {g['assessment_slowdown']:.1f}x as long, the "
              f"thread runs at {g['python_thread_speed']:.2f} of its speed alone  [load {load()}]", flush=True)
        if args.executors_only:
            return 0
    cost, cpu = baseline_s()
    predicted = args.workers * HOP / cost
    out.update(baseline_ms=cost * 1e3, baseline_cpu_ms=cpu * 1e3, predicted_loops=predicted,
               predicted_idle_loops=args.workers * HOP / cpu)
    print(f"baseline: {cost * 1e3:.1f} ms wall, {cpu * 1e3:.1f} ms CPU per window (one thread) -> predicted "
          f"{predicted:.0f} loops on {args.workers} cores at this load, {args.workers * HOP / cpu:.0f} on idle cores  "
          f"[load {load()}]", flush=True)
    levels = [int(x) for x in args.levels.split(",")]
    start, results = time.time(), []
    with tempfile.TemporaryDirectory(prefix="plant_scale_") as tmp:
        queue = list(levels)
        while queue and time.time() - start < args.budget_s:
            n = queue.pop(0)
            if args.compare_with:               # the same level with the other checkout's watch first
                b = run_level(n, args, Path(tmp), Path(args.compare_with).resolve())
                out.setdefault("compared", []).append(b)
                print(f"[watch of {args.compare_with}] " + report(b), flush=True)
            r = run_level(n, args, Path(tmp))
            results.append(r)
            print(report(r), flush=True)
            lo = max((x["loops"] for x in results if x["kept"]), default=0)
            hi = min((x["loops"] for x in results if not x["kept"]), default=0)
            if hi:                                  # bisect between the largest kept and the smallest behind
                queue = []
                if args.bisect > 0 and lo and hi - lo > 0.1 * hi:
                    args.bisect -= 1
                    queue = [(lo + hi) // 2]
    best = max((r["loops"] for r in results if r["kept"]), default=0)
    out.update(levels=results, largest_kept=best)
    behind = min((r["loops"] for r in results if not r["kept"]), default=None)
    bound = (f"first level behind: {behind}; measured/predicted {best / predicted:.2f}" if behind is not None
             else "no level fell behind: the capacity is above this")
    out["first_behind"] = behind
    print(f"largest number of loops kept in real time: {best} (window {WINDOW}, hop {HOP}, B = {REPS}, AIC, "
          f"{args.workers} workers; {bound})", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
