"""Where assessments run: the ``executor`` choice of :class:`~cpa_stream.pipeline.scheduler.AssessmentScheduler`.

``Pipeline(config, workers=P, executor="process")`` (``watch --workers P``)
assesses ``P`` windows at a time on spawned worker processes; the default,
``workers=1, executor="thread"``, is one assessment thread in this process.

Why worker *processes* for more than one core (measured, see ``docs/scaling.md``
and ``benchmarks/plant_scale.py --executors``): an assessment at N = 1000,
B = 500 with AIC order selection spends a large share of its time in
Python-level bookkeeping and small-array numpy calls that hold the GIL (order
search, interval methods, stationarity tests); two threads gained far less than
the second core could give, and every GIL-held millisecond of assessment is a
millisecond the ingest path (JSON decoding and alignment of ~10 000 samples/s,
which is pure GIL work) waits. Processes put ingest and assessments on separate
interpreters. Their cost is small and bounded: a window crosses as one pickle
(~9 kB for N = 1000: the arrays, the loop's frozen config, the incremental AR
point estimate), a result comes back as ~1.3 kB, a round trip costs tens of
microseconds against tens of milliseconds of work. The ``assess`` callable must
then be picklable (a module-level function;
:func:`~cpa_stream.pipeline.jobs.default_assess` is).
``executor="thread"`` keeps everything in-process (tests with closures; one
thread, where the big ``(B, N)`` numpy calls release the GIL while ingest runs).

Examples
--------
>>> default_workers() >= 1
True
"""
from __future__ import annotations

import os
from typing import Literal

__all__ = ["Executor", "default_workers", "warm_worker"]

Executor = Literal["thread", "process"]


def default_workers() -> int:
    """Cores this process may use (``os.sched_getaffinity``), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover (not Linux)
        return max(1, os.cpu_count() or 1)


def warm_worker(_: int = 0) -> int:
    """Start-up work of a worker process: import the assessment code and load the compiled
    replicate and ARMA-refit kernels (numba's on-disk cache; seconds when they must compile) before
    the first window (``model = "auto"`` runs the ARMA kernel on every window)."""
    from .. import assessment  # noqa: F401
    from ..arma_css import warm_up as warm_up_arma
    from ..replicates import warm_up

    warm_up()
    warm_up_arma()

    return os.getpid()
