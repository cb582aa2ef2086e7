"""Small shared helpers for tests that use real Zenoh sessions over loopback.

* :func:`free_port` — a TCP port free on 127.0.0.1 right now.
* :func:`loopback_config` — a safe :class:`zenoh.Config` (multicast off, loopback endpoints).
* :func:`spawn` — start ``python -c CODE`` or ``python -m MODULE ARGS`` with the repo
  on ``sys.path`` and one BLAS thread; returns a :class:`Proc` whose stderr lines
  can be awaited with :meth:`Proc.wait_for`.
* :func:`peer_code` — the preamble a spawned script needs to open a session.

Typical use::

    port = free_port()
    rec = spawn(["cpa_stream.cli.main", "record", "--out", str(out), "-l", f"tcp/127.0.0.1:{port}"])
    rec.wait_for("recording", timeout=10)
    pub = spawn(peer_code(connect_ports=[port]) + "...")
"""
from __future__ import annotations

import os
import queue
import re
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PY = sys.executable

__all__ = ["REPO", "free_port", "loopback_config", "peer_code", "spawn", "Proc"]


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nobody listens on right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def loopback_config(listen_port: int | None = None, connect_ports=(), mode: str = "peer"):
    """Zenoh config on loopback only: listen on ``listen_port`` (None: no fixed port), connect to ``connect_ports``."""
    from cpa_stream.bus.zenoh_session import make_config

    if mode == "client" and not connect_ports:
        raise ValueError("loopback_config: a client needs connect_ports (it never listens)")
    # Always name a listen endpoint for peers/routers, so make_config never dials its default :7447
    # (another test run's router could be there).
    listen = [f"tcp/127.0.0.1:{listen_port or 0}"] if mode != "client" else []
    return make_config(mode, connect=[f"tcp/127.0.0.1:{p}" for p in connect_ports], listen=listen)


def peer_code(listen_port: int | None = None, connect_ports=(), mode: str = "peer") -> str:
    """Python source that opens ``session`` with :func:`loopback_config` (for :func:`spawn`)."""
    return (
        "import sys, time, zenoh\n"
        f"sys.path.insert(0, {str(REPO)!r}); sys.path.insert(0, {str(REPO / 'tests')!r})\n"
        "from helpers_zenoh import loopback_config\n"
        f"session = zenoh.open(loopback_config({listen_port!r}, {tuple(connect_ports)!r}, {mode!r}))\n"
    )


class Proc:
    """A child process whose stderr is read line by line in the background."""

    def __init__(self, popen: subprocess.Popen) -> None:
        self.popen = popen
        self.lines: list[str] = []
        self._q: queue.Queue[str | None] = queue.Queue()
        self._out: list[str] = []
        threading.Thread(target=self._pump, daemon=True).start()
        self._out_thread = threading.Thread(target=lambda: self._out.extend(self.popen.stdout), daemon=True)
        self._out_thread.start()

    def _pump(self) -> None:
        for line in self.popen.stderr:
            self._q.put(line)
        self._q.put(None)

    def wait_for(self, pattern: str, timeout: float = 10.0) -> str:
        """Block until a stderr line matches ``pattern``; AssertionError with the output on timeout/exit."""
        rx = re.compile(pattern)
        for line in self.lines:
            if rx.search(line):
                return line
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            try:
                line = self._q.get(timeout=left)
            except queue.Empty:
                break
            if line is None:
                break
            self.lines.append(line)
            if rx.search(line):
                return line
        raise AssertionError(f"no stderr line matching {pattern!r} within {timeout} s; stderr:\n{self.stderr()}")

    def finish(self, timeout: float = 15.0) -> tuple[int, str, str]:
        """Wait for exit (kill after ``timeout``); return (returncode, stdout, stderr)."""
        try:
            self.popen.wait(timeout)
        except subprocess.TimeoutExpired:
            self.popen.kill()
            self.popen.wait()
            raise AssertionError(f"process did not exit within {timeout} s; stderr:\n{self.stderr()}") from None
        self._out_thread.join(5)
        return self.popen.returncode, "".join(self._out), self.stderr()

    def stderr(self) -> str:
        while True:
            try:
                line = self._q.get_nowait()
            except queue.Empty:
                break
            if line is not None:
                self.lines.append(line)
        return "".join(self.lines)

    def kill(self) -> None:
        if self.popen.poll() is None:
            self.popen.kill()
            self.popen.wait()


def spawn(code_or_args: str | list[str], *, cwd: str | Path | None = None) -> Proc:
    """Start ``python -c CODE`` (a str) or ``python -m ARGS[0] ARGS[1:]`` (a list)."""
    argv = [PY, "-c", code_or_args] if isinstance(code_or_args, str) else [PY, "-m", *code_or_args]
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", PYTHONUNBUFFERED="1",
               PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]))
    return Proc(subprocess.Popen(argv, cwd=cwd or REPO, env=env, stdin=subprocess.DEVNULL,
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
