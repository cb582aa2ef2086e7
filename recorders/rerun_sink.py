"""Rerun sink: window results, signals, correlations and events into a recording (docs/formats.md#rerun-recording).

Entity paths and timelines are that section's contract:

* timelines ``window`` (sequence) and ``plant_time`` (timestamp, window end);
* ``loops/<loop>/harris/xi`` (+ ``/ci_low``, ``/ci_high``), ``…/harris/eta``,
  ``loops/<loop>/settling_time`` (+ band), ``loops/<loop>/order``,
  ``loops/<loop>/stationary``, ``loops/<loop>/signals/<signal>``,
  ``loops/<loop>/xcorr/<eps>__<dither>`` (+ ``/band``), ``mismatch/...``, ``events``;
* ``loops/<loop>/assessment``: the whole window record as JSON text, so
  that ``cpa-stream inspect`` reads back *every* interval method exactly, not only
  the band drawn in the plot.

History goes through :meth:`RerunSink.log_windows` (``send_columns``), live ticks
through :meth:`RerunSink.log_window` (``log``). Wall-clock ``log_time`` is switched
off so the same data give the same recording.
"""
from __future__ import annotations

import functools
import json
import logging
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from cpa_stream.assess.results import WindowAssessment
from cpa_stream.assess.verdict import BAND_METHOD
from cpa_stream.errors import CpaError
from cpa_stream.stream.shutdown import sigterm_as_interrupt

from recorders.blueprints import log_summary, log_xcorr_envelope
from recorders.blueprints import make_blueprint  # re-exported: the layout lives in recorders/blueprints.py

__all__ = ["RerunSink", "RecordingTarget", "describe_target", "open_recording", "serve_loopback", "make_blueprint"]

log = logging.getLogger(__name__)

INDEX_COLOR, BAND_COLOR, ALARM_COLOR = (31, 119, 180), (150, 180, 210), (214, 39, 40)
LEVELS = {"info": "INFO", "warning": "WARN", "warn": "WARN", "error": "ERROR", "debug": "DEBUG"}


@dataclass(frozen=True)
class RecordingTarget:
    """Where a recording goes: an .rrd file, a running viewer, or a loopback server for viewers.

    ``save`` wins; else ``serve``, else ``connect`` (to ``url``, default Rerun's local viewer);
    with none of them the recording goes to the caller's ``default_save`` file.
    """

    save: str | None = None
    connect: bool = False
    url: str | None = None
    serve: bool = False

    @property
    def wants_viewer(self) -> bool:
        return self.connect or self.serve


def describe_target(target: RecordingTarget, default_save: str | None = None) -> str:
    """Where :func:`open_recording` sends a recording, in words ("demo.rrd", "a viewer at URL", …)."""
    save = target.save or (None if target.wants_viewer else default_save)
    if save:
        return str(save)
    if target.serve:
        return "a loopback gRPC server for viewers"
    return f"the viewer at {target.url}" if target.url else "the local Rerun viewer"


def open_recording(
    target: RecordingTarget,
    application_id: str,
    *,
    recording_id: str | None = None,
    blueprint: rrb.Blueprint | None = None,
    default_save: str | None = None,
) -> rr.RecordingStream:
    """A ``RecordingStream`` wired to the sink the user chose (file, viewer or served)."""
    sigterm_as_interrupt()  # a SIGTERM must still leave a valid .rrd (footer written at exit)
    rec = rr.RecordingStream(application_id, recording_id=recording_id)
    rec.set_log_time_enabled(False)  # wall-clock time would make equal data give unequal files
    save = target.save or (None if target.wants_viewer else default_save)
    if save:
        rec.save(save, default_blueprint=blueprint)
    elif target.serve:
        url = serve_loopback(rec, blueprint=blueprint)
        log.warning("serving the recording at %s (bound to 127.0.0.1)", url)
    elif target.connect:
        rec.connect_grpc(target.url, default_blueprint=blueprint)
    return rec


def serve_loopback(rec: rr.RecordingStream, *, blueprint: rrb.Blueprint | None = None, port: int | None = None,
                   web_viewer: bool = True) -> str:
    """Serve ``rec`` to viewers from a gRPC (+ web viewer) server bound to 127.0.0.1 only.

    ``RecordingStream.serve_grpc`` binds 0.0.0.0 in rerun 0.41 and takes no address,
    so the real ``rerun`` binary is started with ``--bind 127.0.0.1`` and the stream
    connects to it; the server is stopped when this process exits.
    """
    import atexit
    import socket
    import subprocess

    import rerun_cli

    if port is None:
        with socket.socket() as sock:
            sock.bind(("127.0.0.1", 0))
            port = sock.getsockname()[1]
    exe = str(Path(rerun_cli.__file__).with_name("rerun"))
    cmd = [exe, "--serve-web" if web_viewer else "--serve-grpc", "--bind", "127.0.0.1", "--port", str(port)]
    if web_viewer:
        with socket.socket() as sock:
            sock.bind(("127.0.0.1", 0))
            cmd += ["--web-viewer-port", str(sock.getsockname()[1])]
    proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            preexec_fn=_die_with_parent)
    atexit.register(_stop, proc)
    url = f"rerun+http://127.0.0.1:{port}/proxy"
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise OSError(f"rerun server exited with status {proc.returncode}: {' '.join(cmd)}")
        with socket.socket() as sock:
            if sock.connect_ex(("127.0.0.1", port)) == 0:
                break
        time.sleep(0.1)
    rec.connect_grpc(url, default_blueprint=blueprint)
    return url


def _die_with_parent() -> None:
    """In the child: ask Linux to SIGTERM it when its parent dies, even by SIGKILL (no orphaned server)."""
    import ctypes
    import signal
    import sys

    if sys.platform.startswith("linux"):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, int(signal.SIGTERM))  # PR_SET_PDEATHSIG


def _stop(proc) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=5)
        except Exception:
            proc.kill()


def _num(x: Any) -> float:
    return float("nan") if x is None else float(x)


def _typed(window: Mapping[str, Any]) -> WindowAssessment | None:
    """The typed assessment of a window record, or None for a window that was not assessed."""
    if not window.get("harris") or window["harris"].get("xi") is None:
        return None
    try:
        return WindowAssessment.from_dict(dict(window))
    except (CpaError, KeyError, TypeError, ValueError) as exc:   # a live sink must outlive one odd record
        log.warning("window record not drawn (%s): keys %s", exc, sorted(window))
        return None


@functools.lru_cache(maxsize=256)
def _series_style(name: str, color: tuple, width: float) -> rr.SeriesLines:
    """One ``SeriesLines`` per distinct style, shared by every loop's entities.

    Building the archetype (attrs validation, Arrow conversion of the colour)
    was most of the cost of a static log, and a 10 000-loop worker styles 13
    entities per loop (docs/performance-notes.md#rerun-styling).
    """
    return rr.SeriesLines(names=name, colors=[color], widths=width)


class RerunSink:
    """Writes cpa-stream results into one Rerun recording.

    Parameters
    ----------
    rec : rerun.RecordingStream
        An opened stream (see :func:`open_recording`).
    band_method : str
        Which interval draws the band around ξ and τ_s.
    alarm_xi : float, optional
        Draws a constant reference line at this Harris index.
    """

    def __init__(self, rec: rr.RecordingStream, *, band_method: str = BAND_METHOD, alarm_xi: float | None = None,
                 destination: str | None = None):
        self.rec = rec
        self.destination = destination   #: where the recording goes (a file, a viewer), for the user to be told
        self.band_method = band_method
        self.alarm_xi = alarm_xi
        self._styled: set[str] = set()

    # -- styling, once per entity --------------------------------------------------
    def _style(self, path: str, name: str, color, width: float = 2.0) -> None:
        if path not in self._styled:
            self.rec.log(path, _series_style(name, tuple(color), float(width)), static=True)
            self._styled.add(path)

    def _style_loop(self, loop: str) -> None:
        base = f"loops/{loop}"
        for idx, label in (("harris/xi", "ξ"), ("harris/eta", "η"), ("settling_time", "τ_s")):
            self._style(f"{base}/{idx}", label, INDEX_COLOR)
            self._style(f"{base}/{idx}/ci_low", f"{label} {self.band_method} low", BAND_COLOR, 1.0)
            self._style(f"{base}/{idx}/ci_high", f"{label} {self.band_method} high", BAND_COLOR, 1.0)
        self._style(f"{base}/order", "AR order", (44, 160, 44))
        self._style(f"{base}/stationary", "stationary (1/0)", (148, 103, 189))
        if self.alarm_xi is not None:
            self._style(f"{base}/harris/xi/alarm", f"alarm ξ = {self.alarm_xi:g}", ALARM_COLOR, 1.0)

    # -- windows -------------------------------------------------------------------
    def _window_columns(self, windows: Sequence[Mapping[str, Any]]) -> dict[str, np.ndarray]:
        cols: dict[str, list[float]] = {}

        def put(key: str, val: float) -> None:
            cols.setdefault(key, []).append(val)

        for w in windows:
            a = _typed(w)
            xi, eta, tau = (None, None, None) if a is None else (a.harris["xi"], a.harris["eta"], a.settling_time)
            method = ((w.get("harris") or {}).get("method")) or self.band_method
            for key, est in (("harris/xi", xi), ("harris/eta", eta), ("settling_time", tau)):
                lo, hi = (math.nan, math.nan) if est is None else est.ci.get(method, (math.nan, math.nan))
                put(key, math.nan if est is None else float(est.value))
                put(f"{key}/ci_low", float(lo))
                put(f"{key}/ci_high", float(hi))
            put("order", _num(w.get("order")))
            stat = w.get("stationary")
            put("stationary", math.nan if stat is None else float(bool(stat)))
            if self.alarm_xi is not None:
                put("harris/xi/alarm", float(self.alarm_xi))
        return {k: np.asarray(v, dtype=float) for k, v in cols.items()}

    def log_windows(self, loop: str, windows: Sequence[Mapping[str, Any]], *, first_index: int = 0) -> None:
        """Send a loop's window history in bulk (``send_columns``)."""
        if not windows:
            return
        self._style_loop(loop)
        seq = np.arange(first_index, first_index + len(windows))
        stamps = np.array([_num(w.get("end_s")) for w in windows])
        indexes = [rr.TimeColumn("window", sequence=seq), rr.TimeColumn("plant_time", timestamp=stamps)]
        for key, vals in self._window_columns(windows).items():
            self.rec.send_columns(f"loops/{loop}/{key}", indexes=indexes, columns=rr.Scalars.columns(scalars=vals))
        docs = [json.dumps(w, allow_nan=False) for w in windows]
        self.rec.send_columns(
            f"loops/{loop}/assessment",
            indexes=indexes,
            columns=rr.TextDocument.columns(text=docs, media_type=["application/json"] * len(docs)),
        )

    def log_window(self, loop: str, window: Mapping[str, Any], index: int) -> None:
        """Log one live window result (``log``)."""
        self._style_loop(loop)
        self.rec.set_time("window", sequence=int(index))
        self.rec.set_time("plant_time", timestamp=_num(window.get("end_s")))
        for key, vals in self._window_columns([window]).items():
            self.rec.log(f"loops/{loop}/{key}", rr.Scalars(vals))
        self.rec.log(
            f"loops/{loop}/assessment",
            rr.TextDocument(json.dumps(window, allow_nan=False), media_type="application/json"),
        )

    # -- signals, correlations, events ---------------------------------------------
    def log_signal(self, loop: str, signal: str, t_s: np.ndarray, values: np.ndarray, *, max_points: int = 20_000) -> None:
        """Raw signal history, decimated by striding to at most ``max_points`` points."""
        t_s, values = np.asarray(t_s, float), np.asarray(values, float)
        step = max(1, int(math.ceil(len(values) / max_points)))
        path = f"loops/{loop}/signals/{signal}"
        self._style(path, signal, (100, 100, 100), 1.0)
        self.rec.send_columns(
            path,
            indexes=[rr.TimeColumn("plant_time", timestamp=t_s[::step])],
            columns=rr.Scalars.columns(scalars=values[::step]),
        )

    def log_xcorr(self, loop: str, eps: str, dither: str, r: np.ndarray, band: float, index: int | None = None,
                  *, plant_time_s: float | None = None) -> None:
        """ε–dither cross-correlation by lag, drawn over its ±band (a bar past the band is significant)."""
        log_xcorr_envelope(self.rec, loop, eps, dither, r, band, index=index, plant_time_s=plant_time_s)

    def log_event(self, text: str, *, level: str = "info", window: int | None = None,
                  plant_time_s: float | None = None) -> None:
        """One line of the ``events`` TextLog, on the window and plant-time timelines when given."""
        if window is not None:
            self.rec.set_time("window", sequence=int(window))
        if plant_time_s is not None:
            self.rec.set_time("plant_time", timestamp=float(plant_time_s))
        self.rec.log("events", rr.TextLog(text, level=LEVELS.get(level.lower(), "INFO")))

    def log_summary(self, latest: Mapping[str, Mapping[str, Any] | None], *, window: int | None = None,
                    plant_time_s: float | None = None):
        """The plant-summary ranking (worst ξ first) of the latest window of every loop."""
        return log_summary(self.rec, latest, alarm_xi=self.alarm_xi, band_method=self.band_method,
                           window=window, plant_time_s=plant_time_s)

    def close(self) -> None:
        self.rec.flush()
        self.rec.disconnect()
