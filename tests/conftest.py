"""Test-wide settings: no analytics, one BLAS thread, loopback-only helpers."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

# tests/programs/ holds the child programs system tests start (python tests/programs/NAME.py ...):
# scripts, not test modules; --doctest-modules must not import them.
collect_ignore_glob = ["programs/*"]


def _disable_rerun_analytics() -> None:
    """Rerun's CLI turns analytics on at first run; switch it off before anything starts it."""
    exe = shutil.which("rerun")
    cmd = [exe, "analytics", "disable"] if exe else [sys.executable, "-m", "rerun", "analytics", "disable"]
    try:
        subprocess.run(cmd, check=False, capture_output=True, timeout=60)
    except (OSError, subprocess.TimeoutExpired):
        pass


_disable_rerun_analytics()
