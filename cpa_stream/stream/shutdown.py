"""Graceful termination: SIGTERM unwinds like Ctrl-C so files are closed validly.

A historian is stopped by service managers with SIGTERM. Python's default is to
die on the spot, leaving an .rrd without its footer or an MCAP without its
summary; raising ``KeyboardInterrupt`` instead runs every ``finally``/``with``
block and the exit hooks (Rerun flushes its file sink at exit).
"""
from __future__ import annotations

import signal
import threading

__all__ = ["sigterm_as_interrupt"]


def _interrupt(signum, frame) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


def sigterm_as_interrupt() -> bool:
    """Install the handler if SIGTERM still has its default action and we are on the main thread.

    Returns whether it was installed; a handler the program set itself is left alone.
    """
    if threading.current_thread() is not threading.main_thread():
        return False
    if signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL:
        return False
    signal.signal(signal.SIGTERM, _interrupt)
    return True
