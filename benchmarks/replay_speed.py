"""Replay speed: a day-long MCAP log of many loops through the full pipeline, × real time.

    OPENBLAS_NUM_THREADS=1 python benchmarks/replay_speed.py                 # 100 loops x 1 day at 1 Hz
    OPENBLAS_NUM_THREADS=1 python benchmarks/replay_speed.py --loops 10 --hours 6 --workers 2

The log (``--loops`` loops × ``--hours`` at 1 Hz, batches of ``--batch`` samples,
one topic per loop) is generated once into ``--dir`` and reused. It is replayed
with :func:`replay.to_pipeline.replay_to_pipeline` through
:class:`cpa_stream.stream.runner.StreamRunner` (windows of 1000, hop 500,
B = 500, AIC order, ADF/KPSS stationarity, every window assessed); ``--workers K``
splits the loops over K processes (each reads the log with its own topic filter).

Baseline, timed in the same run: :func:`cpa_stream.stream.jobs.run_window`'s
work — stationarity + ``assess_window`` — called directly on ``--sample``
windows of the same data, extrapolated to every window. The printed ratio
replay / baseline is the cost of reading, decoding, aligning, windowing,
scheduling and recording on top of the assessments themselves.
Target: ≥ 100× real time. Timings on a shared machine are noisy.
"""
from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from cpa_stream.config import load_config  # noqa: E402

WINDOW, HOP, REPS = 1000, 500, 500


def config_text(loops: int) -> str:
    body = "".join(f'[[loop]]\nname = "L{k:03d}"\nts_s = 1.0\ndelay_samples = 3\ny = "plant/bench/L{k:03d}/y"\n'
                   for k in range(loops))
    return (f'[defaults]\nwindow = {WINDOW}\nhop = {HOP}\nreps = {REPS}\nmax_order = 20\nseed = 1\n'
            f'backlog = "keep_all"\n{body}')


def signal(k: int, n: int) -> np.ndarray:
    from scipy.signal import lfilter

    rng = np.random.default_rng(k)
    phi = 0.3 + 0.6 * rng.random()
    return lfilter([1.0, -0.3], [1.0, -phi], rng.standard_normal(n))


def make_log(path: Path, loops: int, n: int, batch: int) -> int:
    from cpa_stream.payload import encode_samples
    from recorders.mcap_log import McapLogWriter

    t = np.arange(n, dtype=float)
    ys = [signal(k, n) for k in range(loops)]
    msgs = 0
    with McapLogWriter(path, log_time="plant") as w:
        for s in range(0, n, batch):
            for k in range(loops):
                payload = encode_samples(t[s:s + batch], ys[k][s:s + batch])
                ns = int((s + batch - 1) * 1e9)
                w.write(f"plant/bench/L{k:03d}/y", payload, ns, int(s * 1e9))
                msgs += 1
    return msgs


def replay_part(args: tuple) -> tuple[int, int, float]:
    """Replay the loops in ``names`` (a worker); returns (windows, samples, wall s)."""
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    from dataclasses import replace

    from cpa_stream.stream.runner import StreamRunner
    from replay.to_pipeline import replay_config, replay_to_pipeline

    path, text, names, rrd = args
    cfg = load_config(text)
    cfg = replace(cfg, loops=[u for u in cfg.loops if u.name in names])
    sink = None
    if rrd:
        from recorders.rerun_sink import RerunSink, RecordingTarget, open_recording

        sink = RerunSink(open_recording(RecordingTarget(save=rrd), "replay-bench"))
    t0 = time.perf_counter()
    runner = StreamRunner(replay_config(cfg), sink=sink)
    replay_to_pipeline(path, runner.feed, topics=[u.signals["y"] for u in cfg.loops],
                       pending=lambda: runner.pipeline.stats()["queue_depth"])
    res = runner.close()
    wall = time.perf_counter() - t0
    return sum(len(v) for v in res.windows.values()), res.stats["samples_in"], wall


def baseline(loops: int, n: int, sample: int) -> float:
    """Seconds per window of stationarity + assess_window, called directly (same settings)."""
    from cpa_stream.assess.assessment import AssessmentConfig, assess_window
    from cpa_stream.assess.stationarity import check_stationarity

    cfg = load_config(config_text(1)).loops[0]
    acfg = AssessmentConfig(reps=cfg.reps, order=cfg.order, max_order=cfg.max_order, methods=tuple(cfg.methods))
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    for i in range(sample):
        y = signal(int(rng.integers(loops)), n)
        s = int(rng.integers(0, (n - WINDOW) // HOP + 1)) * HOP
        w = y[s:s + WINDOW]
        stat = check_stationarity(w)
        assess_window(w, delay_samples=cfg.delay_samples, config=acfg, seed=i, stationary=stat.stationary)
    return (time.perf_counter() - t0) / sample


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--loops", type=int, default=100)
    ap.add_argument("--hours", type=float, default=24.0)
    ap.add_argument("--batch", type=int, default=600, help="samples per message")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--sample", type=int, default=40, help="windows timed for the baseline")
    ap.add_argument("--rrd", action="store_true", help="also write the recording(s) (per worker)")
    ap.add_argument("--dir", default=os.path.join(os.environ.get("TMPDIR", "/tmp"), "cpa_replay_bench"))
    a = ap.parse_args()
    n = int(a.hours * 3600)
    d = Path(a.dir)
    d.mkdir(parents=True, exist_ok=True)
    path = d / f"log_{a.loops}x{n}_b{a.batch}.mcap"
    if not path.exists():
        t0 = time.perf_counter()
        msgs = make_log(path.with_suffix(".tmp"), a.loops, n, a.batch)
        path.with_suffix(".tmp").rename(path)
        print(f"generated {path} ({msgs} messages, {a.loops * n / 1e6:.2f} M samples, "
              f"{path.stat().st_size / 1e6:.1f} MB) in {time.perf_counter() - t0:.1f} s")
    text = config_text(a.loops)
    names = [f"L{k:03d}" for k in range(a.loops)]
    parts = [(str(path), text, names[i::a.workers], str(d / f"bench-{i}.rrd") if a.rrd else None)
             for i in range(a.workers)]
    t0, c0 = time.perf_counter(), time.process_time()
    if a.workers == 1:
        out = [replay_part(parts[0])]
    else:
        with mp.get_context("spawn").Pool(a.workers) as pool:
            out = pool.map(replay_part, parts)
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0 if a.workers == 1 else float("nan")
    windows, samples = sum(o[0] for o in out), sum(o[1] for o in out)
    per_window = baseline(a.loops, n, a.sample)
    base = per_window * windows / a.workers
    print(f"replay: {a.loops} loops x {n} s at 1 Hz = {samples / 1e6:.2f} M samples, {windows} windows "
          f"(N={WINDOW}, hop={HOP}, B={REPS}), {a.workers} worker(s): {wall:.1f} s wall")
    print(f"  {n / wall:.0f}x real time (target >= 100x), {samples / wall / 1e3:.0f} k samples/s, "
          f"{wall / windows * 1e3 * a.workers:.1f} ms per window per worker")
    if a.workers == 1:  # on a shared machine the CPU time says what an idle core would do
        print(f"  process CPU {cpu:.1f} s ({cpu / wall:.0%} of wall): {n / cpu:.0f}x real time per busy core")
    print(f"  baseline (stationarity + assess_window direct, {a.sample} windows): {per_window * 1e3:.1f} ms/window "
          f"-> {base:.1f} s for all windows / {a.workers} worker(s); replay / baseline = {wall / base:.2f}")


if __name__ == "__main__":
    main()
