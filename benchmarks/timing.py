"""The one timing helper the benchmark scripts share (run them from a checkout: ``python benchmarks/X.py``)."""
from __future__ import annotations

import statistics
import time
from collections.abc import Callable


def median_time(fn: Callable[[], object], repeat: int) -> float:
    """Median wall seconds of ``repeat`` calls of ``fn`` (the median resists a shared machine's spikes)."""
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return float(statistics.median(times))


def median_times(fns: dict[str, Callable[[], object]], repeat: int,
                 clock: Callable[[], float] = time.perf_counter) -> dict[str, float]:
    """Median seconds of each of ``fns``, their calls interleaved (a baseline and its rival see the same load).

    ``clock``: wall time by default; ``time.process_time`` gives this process's
    CPU time, which other work on a loaded machine inflates less.
    """
    times: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(repeat):
        for k, fn in fns.items():
            start = clock()
            fn()
            times[k].append(clock() - start)
    return {k: float(statistics.median(v)) for k, v in times.items()}
