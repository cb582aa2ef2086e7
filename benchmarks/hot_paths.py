"""Three small hot paths of a 10 000-loop worker, each against a baseline timed in the same run.

    OPENBLAS_NUM_THREADS=1 python benchmarks/hot_paths.py [--loops 10000] [--burst-only] [--reorder-samples 16]

* **Feeding the pipeline** (decode, align, window buffers; no assessment): µs per
  message for 5-sample and 1-sample messages spread over ``--loops`` loops, against
  decoding the same payloads alone (the floor of any consumer), for JSON and for the
  binary payload (docs/formats.md#binary-payload).
* **Feeding the pipeline a burst** (``Pipeline.feed_many``, what a ``ZenohSource`` pump
  hands over: whatever waits in its FIFO, up to ``BURST_MAX`` messages) against the same
  messages fed one by one (``Pipeline.feed``), on two pipelines with the same state, the
  two timed alternately on the same messages: µs of CPU per 5-sample message over
  3 000 and 10 000 loops, JSON and binary, with the plant's stagger (loops' window ends
  spread over a hop, so windows fall due at the live rate and the ingest side of their
  per-window work, the snapshot and the incremental AR, is in both figures; the windows
  are counted, not assessed: a ``watch`` assesses them in other processes).
* **Styling a loop's entities in a recording**: a static ``SeriesLines`` log with a
  fresh archetype object per entity (what ``RerunSink`` did) against one cached
  object per style (what it does now, :func:`recorders.rerun_sink._series_style`).
* **The resume log's delivery barrier** (:func:`cpa_stream.bus.worker.delivery_barrier`):
  one ``get`` round trip through a router process over loopback, against a ``put``.

These back numbers quoted in ``docs/scaling.md`` and the modules' docstrings. The
machine is shared: compare the ratios of one run.
"""
from __future__ import annotations

import sys as _sys
from pathlib import Path as _Path

# run from a checkout without installing; CPA_BENCH_TREE: another checkout's library (--compare-with)
_sys.path.insert(0, __import__("os").environ.get("CPA_BENCH_TREE") or str(_Path(__file__).resolve().parents[1]))
_sys.path.insert(0, str(_Path(__file__).resolve().parent))
_sys.path.insert(0, str(_Path(__file__).resolve().parents[1] / "tests"))

import argparse  # noqa: E402
import os  # noqa: E402
import subprocess  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
from timing import median_time  # noqa: E402

os.environ.setdefault("RERUN_ANALYTICS", "0")


def feed(loops: int, per_message: int, encoding: str = "json") -> tuple[float, float]:
    """(µs per message fed, µs per message decoded alone) for ``per_message``-sample messages."""
    from cpa_stream.config import load_config
    from cpa_stream.payload import decode_samples, encode_samples
    from cpa_stream.stream import Pipeline

    body = "".join(f'[[loop]]\nname = "L{k:05d}"\nts_s = 1.0\ndelay_samples = 3\ny = "plant/s/L{k:05d}/y"\n'
                   for k in range(loops))
    cfg = load_config('[defaults]\nwindow = 1000\nhop = 500\nreps = 100\norder = 2\nstationarity = "off"\n'
                      'reorder_samples = 0\n' + body)
    pipe = Pipeline(cfg, assess=lambda y, **kw: None, on_result=lambda r: None, mode="inline")
    rng = np.random.default_rng(0)
    keys = [f"plant/s/L{k:05d}/y" for k in range(loops)]
    for k in keys:                                # 500 samples of history: no window falls due below
        pipe.feed(k, encode_samples(np.arange(500.0), rng.standard_normal(500), encoding=encoding))
    rounds = max(1, 30_000 // (loops * per_message)) if per_message > 1 else 3
    msgs = [(k, encode_samples(500.0 + per_message * j + np.arange(per_message, dtype=float),
                               rng.standard_normal(per_message), encoding=encoding))
            for j in range(rounds) for k in keys]
    start = time.perf_counter()
    for k, m in msgs:
        pipe.feed(k, m)
    fed = (time.perf_counter() - start) / len(msgs)
    decoded = median_time(lambda: [decode_samples(m) for _, m in msgs[:5000]], 3) / min(5000, len(msgs))
    pipe.close()
    return fed * 1e6, decoded * 1e6


def burst(loops: int, encoding: str, rounds: int = 0, size: int = 0, reorder: int = 0,
          one_only: bool = False) -> tuple[float, float, int]:
    """(µs CPU per message fed one by one, µs CPU per message fed in bursts of ``size``, windows cut).

    ``one_only``: time the message-by-message feed alone (a checkout without ``feed_many``).
    """
    from cpa_stream.config import load_config
    from cpa_stream.payload import encode_samples
    from cpa_stream.stream import Pipeline

    if not one_only:
        from cpa_stream.bus.zenoh_source import BURST_MAX
        size = size or BURST_MAX
    rounds = rounds or max(4, 60_000 // loops)
    window, hop = 1000, 500
    body = "".join(f'[[loop]]\nname = "L{k:05d}"\nts_s = 1.0\ndelay_samples = 3\ny = "plant/s/L{k:05d}/y"\n'
                   for k in range(loops))
    cfg = load_config(f'[defaults]\nwindow = {window}\nhop = {hop}\nreps = 100\norder = "aic"\nmax_order = 20\n'
                      f'stationarity = "off"\nreorder_samples = {reorder}\n' + body)
    cut: list[list] = [[], []]
    pipes = [Pipeline(cfg, assess=lambda y, **kw: None, on_result=lambda r: None, mode="inline") for _ in range(2)]
    for p, jobs in zip(pipes, cut):     # the ingest side only: a watch assesses in other processes
        p._scheduler.submit = lambda loop, job, jobs=jobs: jobs.append((loop, job.window, job.seed))
    rng = np.random.default_rng(0)
    keys = [f"plant/s/L{k:05d}/y" for k in range(loops)]
    off = (np.arange(loops) * hop) // loops        # the plant's stagger (benchmarks/plant_scale.py)
    for k, key in enumerate(keys):                 # history up to a window end minus the stagger
        m = encode_samples(np.arange(window - hop + off[k], dtype=float), rng.standard_normal(window - hop + off[k]),
                           encoding=encoding)
        for p in pipes:
            p.feed(key, m)
    one = many = 0.0
    for j in range(rounds):
        msgs = [(key, encode_samples(window - hop + off[k] + 5.0 * j + np.arange(5.0), rng.standard_normal(5),
                                     encoding=encoding), 10**9 * j) for k, key in enumerate(keys)]
        start = time.process_time()
        for m in msgs:
            pipes[0].feed(*m)
        one += time.process_time() - start
        if one_only:
            continue
        start = time.process_time()
        for lo in range(0, len(msgs), size):
            pipes[1].feed_many(msgs[lo:lo + size])
        many += time.process_time() - start
    for p in pipes:
        p.close()
    assert one_only or cut[0] == cut[1], "a burst feed must cut the windows a message-by-message feed cuts"
    n = rounds * loops
    return one / n * 1e6, many / n * 1e6, len(cut[0])


def styles(entities: int = 2000) -> tuple[float, float]:
    """(µs per static style log with a fresh object, µs with the cached one)."""
    import rerun as rr

    from recorders.rerun_sink import INDEX_COLOR, _series_style

    with tempfile.TemporaryDirectory() as tmp:
        rec = rr.RecordingStream("cpa-bench", recording_id="styles")
        rec.save(os.path.join(tmp, "styles.rrd"))
        start = time.perf_counter()
        for i in range(entities):
            rec.log(f"loops/F{i}/harris/xi", rr.SeriesLines(names="ξ", colors=[INDEX_COLOR], widths=2.0), static=True)
        fresh = (time.perf_counter() - start) / entities
        start = time.perf_counter()
        for i in range(entities):
            rec.log(f"loops/C{i}/harris/xi", _series_style("ξ", INDEX_COLOR, 2.0), static=True)
        cached = (time.perf_counter() - start) / entities
        rec.flush()
    return fresh * 1e6, cached * 1e6


ROUTER = """
import sys, time
sys.path.insert(0, {repo!r}); sys.path.insert(0, {tests!r})
import zenoh
from helpers_zenoh import loopback_config
session = zenoh.open(loopback_config({port}, mode="router"))
print("up", flush=True)
time.sleep(120)
"""


def barrier(count: int = 200) -> tuple[float, float]:
    """(ms per delivery barrier, ms per put) from a client session through a router process."""
    import zenoh
    from helpers_zenoh import free_port, loopback_config

    from cpa_stream.bus.worker import delivery_barrier

    port = free_port()
    repo = str(_Path(__file__).resolve().parents[1])
    router = subprocess.Popen([_sys.executable, "-c", ROUTER.format(repo=repo, tests=repo + "/tests", port=port)],
                              stdout=subprocess.PIPE, text=True)
    try:
        router.stdout.readline()
        with zenoh.open(loopback_config(None, (port,), "client")) as s:
            time.sleep(0.5)
            delivery_barrier(s)
            start = time.perf_counter()
            for i in range(count):
                s.put("cpa/bench/window", b"{}", congestion_control=zenoh.CongestionControl.BLOCK)
            put = (time.perf_counter() - start) / count
            start = time.perf_counter()
            for _ in range(count):
                assert delivery_barrier(s)
            got = (time.perf_counter() - start) / count
    finally:
        router.kill()
    return got * 1e3, put * 1e3


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--loops", type=int, default=10_000)
    p.add_argument("--burst-only", action="store_true", help="only the burst feed against message by message")
    p.add_argument("--compare-with", metavar="CHECKOUT",
                   help="also time CHECKOUT's message-by-message feed on the same messages (its library, this "
                        "script; run just before this checkout's, per level)")
    p.add_argument("--one-by-one", nargs=2, metavar=("LOOPS", "ENCODING"), help=argparse.SUPPRESS)
    p.add_argument("--reorder-samples", type=int, default=0,
                   help="the burst section's reorder_samples (0 as in plant_scale.py; the configuration default is 16)")
    args = p.parse_args()
    if args.one_by_one:
        print(burst(int(args.one_by_one[0]), args.one_by_one[1], reorder=args.reorder_samples, one_only=True)[0])
        return 0
    print(f"load {' '.join(f'{x:.1f}' for x in os.getloadavg())} (a shared machine: compare ratios of one run)")
    for loops in (3000, 10_000):
        for enc in ("binary", "json"):
            if args.compare_with:
                out = subprocess.run([_sys.executable, __file__, "--one-by-one", str(loops), enc, "--reorder-samples",
                                      str(args.reorder_samples)], capture_output=True, text=True, check=True,
                                     env={**os.environ, "CPA_BENCH_TREE": str(_Path(args.compare_with).resolve())})
                print(f"pipeline feed, 5-sample {enc} messages over {loops} loops, {args.compare_with}: one by one "
                      f"{float(out.stdout.split()[-1]):.1f} µs CPU per message", flush=True)
            one, many, cut = burst(loops, enc, reorder=args.reorder_samples)
            print(f"pipeline feed, 5-sample {enc} messages over {loops} loops ({cut} windows due, reorder_samples "
                  f"{args.reorder_samples}): one by one "
                  f"{one:.1f} µs CPU per message, in bursts {many:.1f} µs ({one / many:.1f}x less)", flush=True)
    if args.burst_only:
        return 0
    for n in (5, 1):
        for enc in ("json", "binary"):
            fed, dec = feed(args.loops, n, enc)
            print(f"pipeline feed, {n}-sample {enc} messages over {args.loops} loops: {fed:.1f} µs per message, "
                  f"decode alone {dec:.1f} µs ({fed / dec:.1f}x the decode)")
    fresh, cached = styles()
    print(f"static style log: fresh SeriesLines {fresh:.0f} µs, cached {cached:.0f} µs ({fresh / cached:.1f}x faster)")
    got, put = barrier()
    print(f"delivery barrier through a router over loopback: {got:.2f} ms per round trip ({put * 1e3:.1f} µs per put)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
