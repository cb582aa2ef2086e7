"""A SIGKILLed parent leaves no assessment process behind (``follow_parent``, the pool's initializer)."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from helpers_zenoh import wait_until

pytestmark = pytest.mark.slow   # real processes: a parent with a spawned pool, killed

ROOT = Path(__file__).resolve().parents[1]


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:                                     # a zombie (exited, not yet reaped by its new parent) is gone
        return Path(f"/proc/{pid}/stat").read_text().split(") ", 1)[1][0] != "Z"
    except (FileNotFoundError, IndexError):
        return False


def test_the_pool_processes_leave_when_their_parent_is_killed(tmp_path):
    script = tmp_path / "parent.py"
    script.write_text(
        "import concurrent.futures as cf, multiprocessing as mp, os, sys, time\n"
        "from cpa_stream.stream.workers import follow_parent\n"
        "def pid(_):\n    return os.getpid()\n"
        "if __name__ == '__main__':\n"
        "    pool = cf.ProcessPoolExecutor(2, mp_context=mp.get_context('spawn'),\n"
        "                                  initializer=follow_parent, initargs=(os.getpid(),))\n"
        "    print(*sorted(set(pool.map(pid, range(8)))), flush=True)\n"
        "    time.sleep(600)\n")
    proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True,
                            stderr=subprocess.DEVNULL,   # the killed parent's resource tracker reports its semaphores
                            env={**os.environ, "PYTHONPATH": str(ROOT)})
    try:
        children = [int(p) for p in proc.stdout.readline().split()]
        assert children and all(_alive(p) for p in children)
        proc.send_signal(signal.SIGKILL)
        proc.wait(30)
        wait_until(lambda: not any(_alive(p) for p in children), 60, "the orphaned pool processes to exit")
    finally:
        proc.kill()
