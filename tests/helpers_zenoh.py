"""Small shared helpers for tests that use real Zenoh sessions over loopback.

* :func:`free_port` — a TCP port free on 127.0.0.1 right now.
* :func:`loopback_config` — a safe :class:`zenoh.Config` (multicast off, loopback endpoints).
* :func:`spawn` — start ``python -m MODULE ARGS`` (a list) with the repo on
  ``sys.path`` and one BLAS thread; returns a :class:`Proc` whose stderr lines
  can be awaited with :meth:`Proc.wait_for`.
* :func:`spawn_program` — start ``python tests/programs/NAME.py ARGS``: the child
  programs the system tests run are files there, taking their parameters on the
  command line (see ``tests/programs/_common.py`` for the shared session options,
  the readiness lines and :meth:`Proc.release`).
* :func:`wait_until` — poll a condition with a deadline; the failure names what was awaited.
* :func:`peer_code` — the old ``python -c`` preamble (kept for tests not yet moved to programs).

Deadlines are generous (:data:`START_S` for a child to import and open its session):
a run on a machine with load 6–10 must not fail because a child is still importing.

Typical use::

    port = free_port()
    rec = spawn(["cpa_stream.cli.main", "record", "--out", str(out), "-l", f"tcp/127.0.0.1:{port}"])
    rec.wait_for("recording", timeout=START_S)
    pub = spawn_program("recorder_publisher", "--connect", port, "--n", 60)
"""
from __future__ import annotations

import os
import queue
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PROGRAMS = REPO / "tests" / "programs"
PY = sys.executable
#: seconds a child gets to import numpy/zenoh/rerun and open its session (a loaded machine took > 15 s)
START_S = 180.0

__all__ = ["REPO", "PROGRAMS", "START_S", "free_port", "loopback_config", "peer_code", "spawn", "spawn_program",
           "wait_until", "Proc"]


def wait_until(pred, timeout: float, what: str, *, poll_s: float = 0.02, detail=None):
    """Poll ``pred()`` until it is truthy (returned); AssertionError naming ``what`` after ``timeout`` s.

    ``detail``: a callable whose text is appended to the failure (e.g. a child's stderr).
    """
    deadline = time.monotonic() + timeout
    while True:
        got = pred()
        if got:
            return got
        if time.monotonic() >= deadline:
            extra = f"\n{detail()}" if detail is not None else ""
            raise AssertionError(f"timed out after {timeout:g} s waiting for {what}{extra}")
        time.sleep(poll_s)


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
        self._err_thread = threading.Thread(target=self._pump, daemon=True)
        self._err_thread.start()
        self._out_thread = threading.Thread(target=lambda: self._out.extend(self.popen.stdout), daemon=True)
        self._out_thread.start()

    def _pump(self) -> None:
        for line in self.popen.stderr:
            self._q.put(line)
        self._q.put(None)

    def wait_for(self, pattern: str, timeout: float = START_S) -> str:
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

    def finish(self, timeout: float = 60.0) -> tuple[int, str, str]:
        """Wait for exit (kill after ``timeout``); return (returncode, stdout, stderr)."""
        try:
            self.popen.wait(timeout)
        except subprocess.TimeoutExpired:
            self.popen.send_signal(signal.SIGABRT)     # under PYTHONFAULTHANDLER (spawn): every thread's stack
            try:
                self.popen.wait(15)
            except subprocess.TimeoutExpired:
                self.popen.kill()
                self.popen.wait()
            self._err_thread.join(5)                    # the dump, read to the end of the pipe
            raise AssertionError(f"process did not exit within {timeout} s; stderr (with the stacks at the "
                                 f"timeout):\n{self.stderr()[-20000:]}") from None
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

    def release(self) -> None:
        """Close the child's stdin: a program holding its session open (``_common.hold``) closes it and exits."""
        if self.popen.stdin is not None and not self.popen.stdin.closed:
            try:
                self.popen.stdin.close()
            except OSError:
                pass


def _start(argv: list[str], cwd, stdin) -> Proc:
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", PYTHONUNBUFFERED="1", PYTHONFAULTHANDLER="1",
               PYTHONPATH=os.pathsep.join([str(REPO), str(REPO / "tests"), os.environ.get("PYTHONPATH", "")]))
    return Proc(subprocess.Popen(argv, cwd=cwd or REPO, env=env, stdin=stdin,
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))


def spawn(code_or_args: str | list[str], *, cwd: str | Path | None = None) -> Proc:
    """Start ``python -m ARGS[0] ARGS[1:]`` (a list) or ``python -c CODE`` (a str, the old way)."""
    argv = [PY, "-c", code_or_args] if isinstance(code_or_args, str) else [PY, "-m", *code_or_args]
    return _start(argv, cwd, subprocess.DEVNULL)


def spawn_program(name: str, *args, cwd: str | Path | None = None) -> Proc:
    """Start ``tests/programs/<name>.py`` with ``args`` (str() of each) under this interpreter.

    Its stdin is a pipe the program may block on (``_common.hold``) until :meth:`Proc.release`
    closes it, or until this test process dies.
    """
    path = PROGRAMS / f"{name}.py"
    if not path.is_file():
        raise FileNotFoundError(f"no test program {path}")
    return _start([PY, str(path), *map(str, args)], cwd, subprocess.PIPE)
