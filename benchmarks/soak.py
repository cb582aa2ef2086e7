"""Soak: ≥ 24 h of plant time for 100 loops by accelerated replay, resident memory sampled.

What it does, in order:

1. writes an MCAP log (docs/formats.md#mcap-logs) of ``--loops`` loops × ``--hours`` plant hours
   (``y`` and ``u`` per loop, one message per ``--batch`` samples, AR(2) data
   seeded per loop), streamed hour by hour so generation itself stays small;
2. replays it through :class:`~cpa_stream.stream.Pipeline` (thread mode, every
   window assessed: ``backlog = "keep_all"``, reading paused while windows queue —
   the ``cpa-stream replay`` path, :func:`replay.to_pipeline.replay_to_pipeline`),
   sampling the process's resident memory (psutil, else ``/proc/self/status``
   VmRSS) against plant time;
3. replays the same log again in a *fresh* pipeline and compares every window
   result (a digest of :meth:`WindowResult.to_dict`) with the first run.

It prints one JSON document: counts (samples in, lost = gaps + late + duplicates
+ bad), memory after warm-up / at the end / the slope per plant hour, and whether
the two runs agree. Exit status 1 when memory is not flat, samples were lost or
the runs disagree.

Usage::

    OPENBLAS_NUM_THREADS=1 python benchmarks/soak.py                  # 100 loops, 24 h (minutes)
    OPENBLAS_NUM_THREADS=1 python benchmarks/soak.py --loops 5 --hours 2 --warmup-hours 0.5   # smoke test
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import threading
import time
from pathlib import Path

import numpy as np
from scipy.signal import lfilter

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cpa_stream.config import config_from_dict  # noqa: E402
from cpa_stream.payload import encode_samples  # noqa: E402
from cpa_stream.stream import Pipeline  # noqa: E402
from recorders.mcap_log import McapLogWriter, seconds_to_ns  # noqa: E402
from replay.to_pipeline import replay_to_pipeline  # noqa: E402

try:
    import psutil
except ImportError:  # pragma: no cover - the fallback reads /proc
    psutil = None


def rss_mb() -> float:
    """Resident set size of this process in MB."""
    if psutil is not None:
        return psutil.Process().memory_info().rss / 1e6
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024 / 1e6
    return float("nan")


def topics(loop: int) -> tuple[str, str]:
    return f"plant/soak/L{loop:03d}/y", f"plant/soak/L{loop:03d}/u"


def write_log(path: Path, loops: int, hours: float, ts_s: float, batch: int, seed: int) -> dict:
    """Stream the synthetic plant into an MCAP log, one plant hour at a time."""
    per_hour = int(round(3600 / ts_s))
    n_hours = int(np.ceil(hours))
    total = int(round(hours * 3600 / ts_s))
    rngs = [np.random.default_rng([seed, k]) for k in range(loops)]
    phis = [(0.5 + 0.4 * (k % 10) / 10, -0.2 + 0.03 * (k % 7)) for k in range(loops)]
    state = [np.zeros(2) for _ in range(loops)]
    messages = 0
    with McapLogWriter(path, chunk_size=4 << 20) as w:
        for h in range(n_hours):
            start = h * per_hour
            n = min(per_hour, total - start)
            if n <= 0:
                break
            t = (start + np.arange(n)) * ts_s
            ys, us = [], []
            for k in range(loops):
                a = rngs[k].standard_normal(n)
                y, state[k] = lfilter([1.0], [1.0, -phis[k][0], -phis[k][1]], a, zi=state[k])
                ys.append(y)
                us.append(-0.5 * y + 0.1 * rngs[k].standard_normal(n))
            for i in range(0, n, batch):
                sl = slice(i, i + batch)
                ns = seconds_to_ns(t[i])
                for k in range(loops):
                    ty, tu = topics(k)
                    w.write(ty, encode_samples(t[sl], ys[k][sl]), ns, ns)
                    w.write(tu, encode_samples(t[sl], us[k][sl]), ns, ns)
                    messages += 2
    return {"messages": messages, "samples": 2 * loops * total, "bytes": path.stat().st_size}


def soak_config(loops: int, ts_s: float, window: int, hop: int, reps: int):
    doc = {"defaults": {"window": window, "hop": hop, "reps": reps, "max_order": 10, "backlog": "keep_all",
                        "methods": ["normal", "percentile", "bc_percentile"]},
           "loop": [{"name": f"L{k:03d}", "ts_s": ts_s, "t0_s": 0.0, "delay_samples": 3,
                     "y": topics(k)[0], "u": topics(k)[1]} for k in range(loops)]}
    return config_from_dict(doc)


def digest(result) -> str:
    return hashlib.blake2b(json.dumps(result.to_dict(), sort_keys=True, default=str).encode(), digest_size=12).hexdigest()


def run_once(log: Path, cfg, *, sample_memory: bool, interval_s: float = 0.5) -> dict:
    # One running hash per loop (constant memory, so the benchmark's own bookkeeping cannot look like a leak);
    # results of one loop arrive in window order (one worker, per-loop FIFO, keep_all).
    digests: dict[str, "hashlib._Hash"] = {}
    counts: dict[str, int] = {}
    lock = threading.Lock()
    events: dict[str, int] = {}
    plant = {"t": 0.0}
    memory: list[tuple[float, float]] = []   # (plant hours fed, RSS MB)
    done = threading.Event()

    def on_result(r):
        d = digest(r)
        with lock:
            digests.setdefault(r.loop, hashlib.blake2b(digest_size=16)).update(f"{r.window}:{d};".encode())
            counts[r.loop] = counts.get(r.loop, 0) + 1

    def on_event(e):
        with lock:
            events[e.kind] = events.get(e.kind, 0) + 1

    def sampler():
        while not done.wait(interval_s):
            memory.append((plant["t"] / 3600, rss_mb()))

    pipe = Pipeline(cfg, on_result=on_result, on_event=on_event)

    def feed(topic, data, log_time_ns):
        plant["t"] = log_time_ns / 1e9
        pipe.feed(topic, data, log_time_ns)

    thread = threading.Thread(target=sampler, daemon=True)
    if sample_memory:
        thread.start()
    t0 = time.monotonic()
    last_hour = [-1]

    def progress(n, nbytes):
        h = int(plant["t"] // 3600)
        if h != last_hour[0]:
            last_hour[0] = h
            print(f"soak: plant hour {h}, {n} messages, RSS {rss_mb():.0f} MB, {time.monotonic() - t0:.0f} s",
                  file=sys.stderr, flush=True)

    rep = replay_to_pipeline(log, feed, pending=lambda: pipe.stats()["queue_depth"], max_pending=200,
                             progress=progress)
    pipe.close()
    done.set()
    if sample_memory:
        thread.join()
        memory.append((plant["t"] / 3600, rss_mb()))
    return {"digests": {k: (counts[k], h.hexdigest()) for k, h in digests.items()}, "stats": pipe.stats(), "events": events, "memory": memory,
            "elapsed_s": time.monotonic() - t0, "replay": rep.to_dict()}


def memory_summary(memory: list[tuple[float, float]], warmup_h: float) -> dict:
    after = [(h, m) for h, m in memory if h >= warmup_h]
    if len(after) < 2:
        return {"samples": len(memory), "flat": False, "reason": "too few samples after warm-up"}
    h, m = np.array(after).T
    slope = float(np.polyfit(h, m, 1)[0]) if np.ptp(h) > 0 else 0.0
    growth = float(m[-1] - m[0])
    flat = growth <= max(16.0, 0.05 * m[0]) and slope * max(np.ptp(h), 1.0) <= max(16.0, 0.05 * m[0])
    return {"samples": len(memory), "warmup_hours": warmup_h, "rss_after_warmup_mb": float(m[0]),
            "rss_end_mb": float(m[-1]), "rss_max_mb": float(m.max()), "growth_mb": growth,
            "slope_mb_per_plant_hour": slope, "flat": bool(flat),
            "curve": [[round(float(a), 2), round(float(b), 1)] for a, b in memory[:: max(1, len(memory) // 40)]]}


def lost(stats: dict) -> dict:
    loops = stats["loops"].values()
    total = lambda key: sum(sum(v[key].values()) for v in loops)  # noqa: E731
    return {"gaps": total("gaps"), "late": total("late"), "duplicates": total("duplicates"),
            "bad_quality": total("bad_quality"), "non_finite": total("non_finite"),
            "bad_messages": stats["bad_messages"], "unknown_topics": sum(stats["unknown_topics"].values())}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--loops", type=int, default=100)
    ap.add_argument("--hours", type=float, default=24.0, help="plant hours (default 24)")
    ap.add_argument("--ts", type=float, default=1.0, help="sample time [s] (default 1)")
    ap.add_argument("--batch", type=int, default=60, help="samples per message (default 60)")
    ap.add_argument("--window", type=int, default=1000)
    ap.add_argument("--hop", type=int, default=1000)
    ap.add_argument("--reps", type=int, default=50, help="bootstrap replicates per window (default 50)")
    ap.add_argument("--warmup-hours", type=float, default=2.0)
    ap.add_argument("--seed", type=int, default=20261213)
    ap.add_argument("--dir", default="/tmp/cpa-soak", help="where the log is written")
    ap.add_argument("--keep-log", action="store_true")
    ap.add_argument("--no-fresh-run", action="store_true", help="skip the second (identity) run")
    ap.add_argument("--json", default="-", help="result file ('-' stdout)")
    args = ap.parse_args(argv)

    out_dir = Path(args.dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    log = out_dir / "soak.mcap"
    t0 = time.monotonic()
    written = write_log(log, args.loops, args.hours, args.ts, args.batch, args.seed)
    gen_s = time.monotonic() - t0
    print(f"soak: wrote {written['messages']} messages ({written['bytes'] / 1e6:.0f} MB) in {gen_s:.0f} s",
          file=sys.stderr, flush=True)
    cfg = soak_config(args.loops, args.ts, args.window, args.hop, args.reps)
    first = run_once(log, cfg, sample_memory=True)
    second = None if args.no_fresh_run else run_once(log, cfg, sample_memory=False)
    st = first["stats"]
    expected_windows = args.loops * ((int(round(args.hours * 3600 / args.ts)) - args.window) // args.hop + 1)
    result = {
        "machine_note": "shared 2-core machine: wall times are noisy",
        "plant_hours": args.hours, "loops": args.loops, "ts_s": args.ts, "log": written, "generate_s": gen_s,
        "samples_in": st["samples_in"], "samples_expected": written["samples"],
        "samples_lost": lost(st), "windows": st["windows"], "windows_expected": expected_windows,
        "events": first["events"], "replay_s": first["elapsed_s"],
        "plant_speedup": args.hours * 3600 / first["elapsed_s"],
        "memory": memory_summary(first["memory"], args.warmup_hours),
    }
    if second is not None:
        a, b = first["digests"], second["digests"]
        result["fresh_run"] = {"windows": sum(n for n, _ in b.values()), "identical": a == b,
                               "loops_differing": sum(a.get(k) != b.get(k) for k in set(a) | set(b)),
                               "elapsed_s": second["elapsed_s"]}
    ok = (result["memory"]["flat"] and st["samples_in"] == written["samples"]
          and not any(result["samples_lost"].values()) and st["windows"]["assessed"] == expected_windows
          and (second is None or result["fresh_run"]["identical"]))
    result["ok"] = bool(ok)
    text = json.dumps(result, indent=1)
    if args.json == "-":
        print(text)
    else:
        Path(args.json).write_text(text + "\n")
    if not args.keep_log:
        log.unlink()
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
