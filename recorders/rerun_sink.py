"""Rerun sink: window results, signals, correlations and events into a recording (docs/formats.md#rerun-recording).

Entity paths and timelines are that section's contract:

* timelines ``window`` (sequence), ``plant_time`` (duration: plant seconds, window end)
  and, where the caller passes it, ``wall_time`` (timestamp: real wall-clock time, e.g. the
  MCAP log time); see :mod:`recorders.timelines`;
* ``loops/<loop>/harris/xi`` (+ ``/ci_low``, ``/ci_high``, and ``/band``: the same interval as a
  shaded ``Measurements`` band), ``…/harris/eta``, ``loops/<loop>/settling_time`` (+ band),
  ``loops/<loop>/order``,
  ``loops/<loop>/stationary``, ``loops/<loop>/signals/<signal>``,
  ``loops/<loop>/xcorr/<eps>__<dither>`` (+ ``/band``), ``mismatch/...``, ``events``;
* ``loops/<loop>/assessment``: the whole window record as JSON text, so
  that ``cpa-stream inspect`` reads back *every* interval method exactly, not only
  the band drawn in the plot.

History goes through :meth:`RerunSink.log_windows` (``send_columns``), live ticks
through :meth:`RerunSink.log_window` (``log``). Rerun's own wall-clock ``log_time`` is
switched off so the same data give the same recording; real time of the plant comes
only from the source (``wall_time_ns`` arguments). Window flags and pipeline events go
to ``events`` at their plant time, so the event log shows them on the timeline the views use.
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

from recorders.area_records import AreaRecords, area_of_loops
from recorders.areas import NO_AREA
from recorders.blueprints import LAYOUT, MAX_LOOP_TABS, TREND_LOOPS, log_summary, log_xcorr_envelope, opens_on_overview
from recorders.blueprints import make_blueprint  # re-exported: the layout lives in recorders/blueprints.py
from recorders.timelines import set_times, time_columns

__all__ = ["RerunSink", "RecordingTarget", "describe_target", "open_recording", "open_loop_sink", "serve_loopback", "make_blueprint"]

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
    write_footer: bool = True,
) -> rr.RecordingStream:
    """A ``RecordingStream`` wired to the sink the user chose (file, viewer or served).

    ``write_footer=False`` writes a file without Rerun's chunk manifest: at 170 000 chunks
    (10 000 loops) Rerun 0.41's own reader refuses a file *with* one ("TooManyTables").
    """
    sigterm_as_interrupt()  # a SIGTERM must still leave a valid .rrd (footer written at exit)
    rec = rr.RecordingStream(application_id, recording_id=recording_id)
    rec.set_log_time_enabled(False)  # wall-clock time would make equal data give unequal files
    save = target.save or (None if target.wants_viewer else default_save)
    if save:
        rec.save(save, default_blueprint=blueprint, write_footer=write_footer)
    elif target.serve:
        url = serve_loopback(rec, blueprint=blueprint)
        log.warning("serving the recording at %s (bound to 127.0.0.1)", url)
    elif target.connect:
        rec.connect_grpc(target.url, default_blueprint=blueprint)
    return rec


def open_loop_sink(target: RecordingTarget, application_id: str, loops: Sequence[str], *,
                   alarm_xi: float | None = None, signals: Mapping[str, Any] | None = None,
                   recording_id: str | None = None, default_save: str | None = None,
                   areas: Mapping[str, Sequence[str]] | None = None) -> RerunSink:
    """A :class:`RerunSink` on a new recording of ``loops`` laid out by :func:`make_blueprint`.

    ``signals`` (``{loop: signal roles}``) hides the dither views of loops without dither;
    the sink keeps the layout so its final :meth:`RerunSink.log_summary` (``reopen=True``)
    opens the recording on the worst loop's tab. ``areas`` (``{area: loops}``,
    :func:`recorders.areas.plant_areas`): a recording of more than
    :data:`~recorders.blueprints.MAX_LOOP_TABS` loops then opens on the plant overview with a
    per-area table, its blueprint sent as the default only (never re-sent active), its window
    records go to one entity per area (:mod:`recorders.area_records`), and ``cpa-stream area``
    writes one area's recording. A file of more loops than that *without* areas keeps an entity
    set per loop and is written without a footer (see :func:`open_recording`).
    """
    layout = {"loops": list(loops), "alarm_xi": alarm_xi,
              "signals": None if signals is None else {k: sorted(v) for k, v in signals.items()}}
    if areas is not None:
        layout["areas"] = {a: list(lps) for a, lps in areas.items()}
    rec = open_recording(target, application_id, recording_id=recording_id, blueprint=make_blueprint(**layout),
                         default_save=default_save,
                         write_footer=len(layout["loops"]) <= MAX_LOOP_TABS or opens_on_overview(layout["loops"], areas))
    rec.log(LAYOUT, rr.TextDocument(json.dumps(layout), media_type="application/json"), static=True)
    return RerunSink(rec, alarm_xi=alarm_xi, layout=layout, destination=describe_target(target, default_save))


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
    layout : dict, optional
        The :func:`~recorders.blueprints.make_blueprint` arguments of this recording; with them
        :meth:`log_summary` re-sends the blueprint so the recording opens on the worst loop's tab.
    log_window_flags : bool
        Write each window's flags to ``events`` (default); a caller that logs them itself turns it off.
    max_flag_events : int
        Flag lines written before the rest are left to the window records (one line says so), so a
        long live run's event log stays bounded.

    Attributes
    ----------
    plant_now_s : float or None
        The latest plant time logged: events that carry none are placed there.
    window_now : int or None
        The highest window index logged: a summary that names none is placed there.
    """

    def __init__(self, rec: rr.RecordingStream, *, band_method: str = BAND_METHOD, alarm_xi: float | None = None,
                 layout: Mapping[str, Any] | None = None, log_window_flags: bool = True,
                 max_flag_events: int = 100_000, destination: str | None = None):
        self.rec = rec
        self.destination = destination   #: where the recording goes (a file, a viewer), for the user to be told
        self.band_method = band_method
        self.alarm_xi = alarm_xi
        self.layout = None if layout is None else dict(layout)
        self.log_window_flags = log_window_flags
        self.max_flag_events, self._flag_events = int(max_flag_events), 0
        self.plant_now_s: float | None = None
        self.window_now: int | None = None
        self._opened_on: str | None = None
        self._overview = self.layout is not None and opens_on_overview(
            self.layout.get("loops", ()), self.layout.get("areas"), self.layout.get("max_loop_tabs", MAX_LOOP_TABS))
        self._styled: set[str] = set()
        # the overview's records go one entity per area (recorders.area_records); ξ per loop only for its trend view
        self._area_of = area_of_loops(self.layout["areas"]) if self._overview else {}
        self._trend = set(list(self.layout.get("loops", ()))[:TREND_LOOPS]) if self._overview else set()
        self._records = AreaRecords(rec) if self._overview else None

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

    @staticmethod
    def _bands(cols: Mapping[str, np.ndarray]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """``key/band`` → (centre, variance) of a ``Measurements`` whose ±σ band is exactly [low, high]."""
        out = {}
        for key in ("harris/xi", "harris/eta", "settling_time"):
            lo, hi = cols[f"{key}/ci_low"], cols[f"{key}/ci_high"]
            ok = np.isfinite(lo) & np.isfinite(hi)
            mid = np.where(ok, (lo + hi) / 2, np.nan)
            out[f"{key}/band"] = (mid, np.where(ok, ((hi - lo) / 2) ** 2, 0.0))
        return out

    def _seen(self, end_s: np.ndarray) -> None:
        finite = end_s[np.isfinite(end_s)]
        if finite.size:
            self.plant_now_s = max(self.plant_now_s or -math.inf, float(finite.max()))

    def log_windows(self, loop: str, windows: Sequence[Mapping[str, Any]], *, first_index: int = 0,
                    wall_times_ns: Sequence[int] | None = None) -> None:
        """Send a loop's window history in bulk (``send_columns``), flags as events at each window's end.

        ``wall_times_ns`` (one per window, optional) puts the windows on the ``wall_time``
        timeline too. A single window is drawn as a point at its end with its value and
        interval band spanning the window's data, ``[start_s, end_s]`` (a line through one
        point draws nothing); the extra row at ``start_s`` has no ``window`` time, so
        readers by window index still see one window.
        """
        if not windows:
            return
        if self._overview:
            return self._log_area_windows(loop, windows, first_index, wall_times_ns, bulk=True)
        self._style_loop(loop)
        seq = np.arange(first_index, first_index + len(windows))
        self.window_now = max(self.window_now if self.window_now is not None else -1, int(seq[-1]))
        stamps = np.array([_num(w.get("end_s")) for w in windows])
        self._seen(stamps)
        wall = None if wall_times_ns is None else np.asarray(wall_times_ns, dtype=np.int64)
        indexes = time_columns(window=seq, plant_time_s=stamps, wall_time_ns=wall)
        cols = self._window_columns(windows)
        for key, vals in cols.items():
            self.rec.send_columns(f"loops/{loop}/{key}", indexes=indexes, columns=rr.Scalars.columns(scalars=vals))
        band_idx, span = indexes, len(windows) == 1 and math.isfinite(_num(windows[0].get("start_s")))
        if span:   # one window: its values and band are drawn across the data it was assessed on
            start = [_num(windows[0]["start_s"])]
            for key, vals in cols.items():   # plant time only: readers by window index see the one window
                self.rec.send_columns(f"loops/{loop}/{key}", indexes=time_columns(plant_time_s=start),
                                      columns=rr.Scalars.columns(scalars=vals))
            band_idx = time_columns(window=[seq[0]] * 2, plant_time_s=[start[0], stamps[0]],
                                    wall_time_ns=None if wall is None else [wall[0]] * 2)
        for key, (mid, var) in self._bands(cols).items():
            if span:
                mid, var = np.repeat(mid, 2), np.repeat(var, 2)
            self.rec.send_columns(f"loops/{loop}/{key}", indexes=band_idx,
                                  columns=rr.Measurements.columns(values=mid, variances=var))
        docs = [json.dumps(w, allow_nan=False) for w in windows]
        self.rec.send_columns(
            f"loops/{loop}/assessment",
            indexes=indexes,
            columns=rr.TextDocument.columns(text=docs, media_type=["application/json"] * len(docs)),
        )
        for k, w in enumerate(windows):
            self.log_flags(loop, w, int(seq[k]), wall_time_ns=None if wall is None else int(wall[k]))

    def log_window(self, loop: str, window: Mapping[str, Any], index: int, *, wall_time_ns: int | None = None) -> None:
        """Log one live window result (``log``), its flags as events at the window's end."""
        if self._overview:
            return self._log_area_windows(loop, [window], index, None if wall_time_ns is None else [wall_time_ns],
                                          bulk=False)
        self._style_loop(loop)
        end_s = _num(window.get("end_s"))
        self._seen(np.array([end_s]))
        self.window_now = max(self.window_now if self.window_now is not None else -1, int(index))
        set_times(self.rec, window=index, plant_time_s=end_s, wall_time_ns=wall_time_ns)
        cols = self._window_columns([window])
        for key, vals in cols.items():
            self.rec.log(f"loops/{loop}/{key}", rr.Scalars(vals))
        for key, (mid, var) in self._bands(cols).items():
            self.rec.log(f"loops/{loop}/{key}", rr.Measurements(mid, variances=var))
        self.rec.log(
            f"loops/{loop}/assessment",
            rr.TextDocument(json.dumps(window, allow_nan=False), media_type="application/json"),
        )
        self.log_flags(loop, window, index, wall_time_ns=wall_time_ns)

    def _log_area_windows(self, loop: str, windows: Sequence[Mapping[str, Any]], first_index: int,
                          wall_times_ns: Sequence[int] | None, *, bulk: bool) -> None:
        """A large plant's windows: each record a row of its area's records, ξ only for the trend loops."""
        seq = np.arange(first_index, first_index + len(windows))
        self.window_now = max(self.window_now if self.window_now is not None else -1, int(seq[-1]))
        stamps = np.array([_num(w.get("end_s")) for w in windows])
        self._seen(stamps)
        wall = None if wall_times_ns is None else [int(x) for x in wall_times_ns]
        area = self._area_of.get(loop, NO_AREA)
        for k, w in enumerate(windows):
            self._records.add(area, loop, w, int(seq[k]), plant_time_s=float(stamps[k]) if math.isfinite(stamps[k])
                              else None, wall_time_ns=None if wall is None else wall[k])
        if loop in self._trend:
            xi = self._window_columns(windows)["harris/xi"]
            if bulk:
                self.rec.send_columns(f"loops/{loop}/harris/xi", indexes=time_columns(
                    window=seq, plant_time_s=stamps, wall_time_ns=wall), columns=rr.Scalars.columns(scalars=xi))
            else:
                set_times(self.rec, window=int(seq[0]), plant_time_s=float(stamps[0]) if math.isfinite(stamps[0])
                          else None,
                          wall_time_ns=None if wall is None else wall[0])
                self.rec.log(f"loops/{loop}/harris/xi", rr.Scalars(xi))
        for k, w in enumerate(windows):
            self.log_flags(loop, w, int(seq[k]), wall_time_ns=None if wall is None else wall[k])

    def log_flags(self, loop: str, window: Mapping[str, Any], index: int, *, wall_time_ns: int | None = None,
                  skip: Sequence[str] = ()) -> int:
        """Each flag of a window record (non-stationary, rejected replicates, not assessed …) as one
        ``events`` line at the window's end; flags starting with one of ``skip`` are left out.
        Returns how many were logged."""
        if not self.log_window_flags:
            return 0
        flags = [f for f in (window.get("flags") or []) if not any(str(f).startswith(p) for p in skip)]
        for flag in flags:
            if self._flag_events == self.max_flag_events:
                self.log_event(f"more than {self.max_flag_events} window flags: the rest are only in the window "
                               "records (`cpa-stream inspect`)", level="warning", window=index,
                               plant_time_s=_num(window.get("end_s")), wall_time_ns=wall_time_ns)
            if self._flag_events < self.max_flag_events:
                self.log_event(f"[{loop}] window {index}: {flag}", level="warning", window=index,
                               plant_time_s=_num(window.get("end_s")), wall_time_ns=wall_time_ns)
            self._flag_events += 1
        return len(flags)

    # -- signals, correlations, events ---------------------------------------------
    def log_signal(self, loop: str, signal: str, t_s: np.ndarray, values: np.ndarray, *, max_points: int = 20_000,
                   wall_time_ns: np.ndarray | None = None) -> None:
        """Raw signal history, decimated by striding to at most ``max_points`` points
        (``wall_time_ns``, one per sample, optional: the source's wall-clock stamps)."""
        t_s, values = np.asarray(t_s, float), np.asarray(values, float)
        step = max(1, int(math.ceil(len(values) / max_points)))
        path = f"loops/{loop}/signals/{signal}"
        self._style(path, signal, (100, 100, 100), 1.0)
        wall = None if wall_time_ns is None else np.asarray(wall_time_ns, dtype=np.int64)[::step]
        self.rec.send_columns(
            path,
            indexes=time_columns(plant_time_s=t_s[::step], wall_time_ns=wall),
            columns=rr.Scalars.columns(scalars=values[::step]),
        )

    def log_xcorr(self, loop: str, eps: str, dither: str, r: np.ndarray, band: float, index: int | None = None,
                  *, plant_time_s: float | None = None, wall_time_ns: int | None = None) -> None:
        """ε–dither cross-correlation by lag, drawn over its ±band (a bar past the band is significant)."""
        log_xcorr_envelope(self.rec, loop, eps, dither, r, band, index=index,
                           plant_time_s=self.plant_now_s if plant_time_s is None else plant_time_s,
                           wall_time_ns=wall_time_ns)

    def log_event(self, text: str, *, level: str = "info", window: int | None = None,
                  plant_time_s: float | None = None, wall_time_ns: int | None = None) -> None:
        """One line of the ``events`` TextLog at its plant time (without one: the latest plant time
        logged, else 0), on the window and wall-clock timelines when given. Its own time columns,
        so it never takes a stale window index from an earlier call."""
        t = plant_time_s if plant_time_s is not None and math.isfinite(plant_time_s) else self.plant_now_s
        if self._overview:   # a large plant's many flag lines: logged so the batcher packs them into few chunks
            set_times(self.rec, window=window, plant_time_s=t or 0.0, wall_time_ns=wall_time_ns)
            self.rec.log("events", rr.TextLog(text, level=LEVELS.get(level.lower(), "INFO")))
            return
        self.rec.send_columns(
            "events",
            indexes=time_columns(window=None if window is None else [int(window)], plant_time_s=[t or 0.0],
                                 wall_time_ns=None if wall_time_ns is None else [int(wall_time_ns)]),
            columns=rr.TextLog.columns(text=[text], level=[LEVELS.get(level.lower(), "INFO")]),
        )

    def log_summary(self, latest: Mapping[str, Mapping[str, Any] | None], *, window: int | None = None,
                    plant_time_s: float | None = None, wall_time_ns: int | None = None, reopen: bool = False):
        """The plant-summary ranking (worst ξ first) of the latest window of every loop.

        With ``reopen`` and ``layout`` set, the blueprint is re-sent with the worst loop's tab
        active, so the recording opens on it (call it so once, at the end: a live viewer is not
        pulled from tab to tab while someone reads it). A recording laid out as the plant overview
        (``layout`` with ``areas``, more loops than tabs) writes the per-area table instead and
        re-sends nothing.
        """
        if self._records is not None:
            self._records.flush()        # the records the summary ranks are in the recording before it
        ranked = log_summary(self.rec, latest, alarm_xi=self.alarm_xi,
                             band_method=None if self.band_method == BAND_METHOD else self.band_method,
                             window=self.window_now if window is None else window, plant_time_s=self.plant_now_s if plant_time_s is None else plant_time_s,
                             wall_time_ns=wall_time_ns, areas=self.layout.get("areas") if self._overview else None,
                             recording=Path(self.destination).name if str(self.destination or "").endswith(".rrd")
                             else "REC.rrd")
        worst = next((r.loop for r in ranked if not math.isnan(r.xi)), None)
        if reopen and self.layout is not None and worst is not None and worst != self._opened_on \
                and not self._overview:
            tabs = list(self.layout.get("loops", ()))[: self.layout.get("max_loop_tabs", MAX_LOOP_TABS)]
            if worst in tabs:
                self.rec.send_blueprint(make_blueprint(**{**self.layout, "active_tab": worst}))
                self._opened_on = worst
        return ranked

    def close(self) -> None:
        if self._records is not None:
            self._records.flush()
        self.rec.flush()
        self.rec.disconnect()
