"""How long a worker process waits between two windows while the ingest process's GIL is busy.

    OPENBLAS_NUM_THREADS=1 python benchmarks/handoff_gap.py

An :class:`~cpa_stream.stream.scheduler.AssessmentScheduler` with two worker
processes assesses 60 default windows (N = 1000, B = 500, AIC, ADF/KPSS) while a
pure-Python thread of this process holds the GIL, as the ingest thread of a busy
``watch`` does (and once without it, the baseline of the same run). Each window
records when its worker started and finished it; the gap between one window's end
and the next window's start on the same process is time the process waited for
its result to cross back and the next window to cross out. Compared:
one window per process at a time against
:data:`~cpa_stream.stream.scheduler.WINDOWS_PER_PROCESS` (the next one queued in the pool).

The machine is shared: compare the rows of one run (the load average is printed).
"""
from __future__ import annotations

import os
import sys
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))


def timed(job) -> tuple[int, float, float]:
    """Assess one window on a worker process: (pid, start, end) wall-clock seconds."""
    from cpa_stream.stream.jobs import default_assess, run_window

    start = time.time()
    run_window(job, default_assess)
    return os.getpid(), start, time.time()


def gaps(per_process: int, busy_gil: bool, count: int = 60) -> tuple[float, float, float]:
    """(median gap, p90 gap, median window) in ms, two worker processes."""
    from plant_scale import _windows

    from cpa_stream.stream import scheduler

    scheduler.WINDOWS_PER_PROCESS = per_process
    jobs, done = _windows(6), []
    sch = scheduler.AssessmentScheduler(timed, done.append, workers=2, executor="process", backlog="keep_all")
    stop = threading.Event()

    def hold_gil() -> None:          # pure Python, as the ingest thread is
        while not stop.is_set():
            pass

    spin = threading.Thread(target=hold_gil, daemon=True)
    if busy_gil:
        spin.start()
    for i in range(count):
        sch.submit(f"L{i}", jobs[i % len(jobs)])
    sch.flush()
    stop.set()
    sch.close()
    out, spans = [], [b - a for _, a, b in done]
    for pid in {d[0] for d in done}:
        mine = sorted((a, b) for p, a, b in done if p == pid)
        out += [mine[i + 1][0] - mine[i][1] for i in range(len(mine) - 1)]
    return float(np.median(out)) * 1e3, float(np.percentile(out, 90)) * 1e3, float(np.median(spans)) * 1e3


def main() -> int:
    from cpa_stream.stream.scheduler import WINDOWS_PER_PROCESS

    for busy in (True, False):
        for per in (1, WINDOWS_PER_PROCESS):
            g50, g90, span = gaps(per, busy)
            print(f"GIL {'busy' if busy else 'free'}, {per} window(s) per process: idle between windows median "
                  f"{g50:.1f} ms, p90 {g90:.1f} ms (a window: {span:.0f} ms)  [load "
                  f"{' '.join(f'{x:.1f}' for x in os.getloadavg())}]", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
