"""What every test program shares: loopback session options, readiness lines, condition waits, hold.

A test program is started by :func:`helpers_zenoh.spawn_program` as
``python tests/programs/NAME.py ARGS``. It

* opens its session with :func:`open_session` from ``--listen`` / ``--connect`` / ``--mode``
  (loopback only, multicast scouting off: ``helpers_zenoh.loopback_config``);
* prints short readiness lines on stderr (:func:`say`) that the test waits for, each
  printed only once the thing it names is true (session open, subscriber matched, ...);
* waits on conditions (:func:`wait_until`), never for a fixed time, with a deadline whose
  failure (exit status 3) names what was awaited;
* may :func:`hold` its session open until the test closes its stdin (``Proc.release``).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

TESTS = Path(__file__).resolve().parents[1]
if str(TESTS) not in sys.path:
    sys.path.insert(0, str(TESTS))
if str(TESTS.parent) not in sys.path:
    sys.path.insert(0, str(TESTS.parent))

#: a deadline for conditions that need another process to start (import, open a session): generous
START_S = 180.0


def parser(description: str) -> argparse.ArgumentParser:
    """An argument parser with the session options ``--listen PORT``, ``--connect PORT ...``, ``--mode``."""
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--listen", type=int, default=None, metavar="PORT", help="listen on tcp/127.0.0.1:PORT")
    p.add_argument("--connect", type=int, nargs="*", default=[], metavar="PORT", help="connect to tcp/127.0.0.1:PORT")
    p.add_argument("--mode", choices=("peer", "client", "router"), default="peer")
    return p


def open_session(args: argparse.Namespace):
    """A Zenoh session on loopback from the parsed session options."""
    import zenoh
    from helpers_zenoh import loopback_config

    return zenoh.open(loopback_config(args.listen, tuple(args.connect), args.mode))


def say(*words) -> None:
    """One line on stderr, flushed (the test waits for these)."""
    print(*words, file=sys.stderr, flush=True)


def wait_until(pred, timeout: float, what: str, poll_s: float = 0.01):
    """Poll ``pred()`` until truthy (returned); exit with status 3 naming ``what`` after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while True:
        got = pred()
        if got:
            return got
        if time.monotonic() >= deadline:
            say(f"{Path(sys.argv[0]).name}: timed out after {timeout:g} s waiting for {what}")
            raise SystemExit(3)
        time.sleep(poll_s)


def hold() -> None:
    """Block until stdin closes: the test called ``Proc.release()`` (or died)."""
    sys.stdin.read()
