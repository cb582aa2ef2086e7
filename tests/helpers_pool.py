"""Picklable stand-in jobs for scheduler tests on worker processes (a spawned child imports this module by name)."""
from __future__ import annotations

import time


def slow_identity(job):
    """Take a tenth of a second, return the job (so a test can kill a worker while jobs are in flight)."""
    time.sleep(0.1)
    return job
