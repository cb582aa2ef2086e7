"""The glue shared by ``watch``, ``replay`` and ``demo``: pipeline → recording, bus, event log, summary.

:class:`StreamRunner` owns a :class:`~cpa_stream.stream.Pipeline` and routes
what it hands out:

* each :class:`~cpa_stream.stream.WindowResult` becomes one *window record*
  (:func:`window_record`: the window record of its assessment, docs/formats.md#pipeline-additions, plus
  ``window``, ``complete``, ``seed``, ``point``, ``error`` and the pipeline's
  flags merged into ``flags``), logged to the Rerun sink (``log_window``, with the
  ε–dither correlation as ``log_xcorr``), published on the results bus, and kept
  for ``--json`` and the summary; where the source gives receive times (a live bus, a
  recorded log) the window is also on the ``wall_time`` timeline at the receive time of
  the message that completed it, and so are events and the tapped signals;
* each :class:`~cpa_stream.stream.PipelineEvent` is counted by kind and written
  to the ``events`` TextLog at its plant time (the first ``max_event_logs``; past
  that, one line says how many more were counted but not logged), so gaps, bad
  samples, late / duplicate samples, unknown topics, malformed payloads and
  skipped windows reach the user; a window's flags go there too, at its end (the sink);
* :meth:`StreamRunner.close` flushes the pipeline, logs the tapped raw signals
  (``loops/<loop>/signals/<signal>``, decimated), closes the recording, and
  returns a :class:`RunResult` (summary, counts, records).

Each loop's verdict is :func:`cpa_stream.assess.verdict.verdict` of its *last
assessed* window, the vocabulary the viewer's ranking uses too.
"""
from __future__ import annotations

import logging
import math
import threading
import time
from collections import Counter
from collections.abc import Callable, Collection, Iterable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import numpy as np

from cpa_stream.config import PipelineConfig
from cpa_stream.errors import PayloadError
from cpa_stream.payload import Samples, decode_samples
from cpa_stream.stream import Pipeline, PipelineEvent, WindowResult
from cpa_stream.assess.verdict import XI_ALARM, band, verdict
from cpa_stream.diagnostics.diagnosis import share_oscillations
from cpa_stream.stream.records import json_safe, window_record

__all__ = ["StreamRunner", "RunResult", "LoopSummary", "summary_table", "loop_summaries"]

log = logging.getLogger(__name__)
SUMMARY_EVERY_S = 2.0  #: wall seconds between plant-summary updates in a live recording (at least)
#: The summary ranks every loop (O(loops)): the next update waits this many times as long as the last one
#: took, so it never costs the ingest thread more than 1/SUMMARY_COST_RATIO of its time at any plant size.
SUMMARY_COST_RATIO = 20.0
_WARN_KINDS = {"pool_restarted", "bad_message", "unknown_topic", "gap", "bad_samples", "late", "duplicate", "resync",
               "incomplete_window", "coalesced", "window_dropped", "non_stationary"}
_ERROR_KINDS = {"assess_error"}


@dataclass(frozen=True)
class LoopSummary:
    """One row of the summary table: the last assessed window of a loop."""

    loop: str
    windows: int
    assessed: int
    xi: float | None
    xi_ci: tuple[float | None, float | None]
    settling_time: float | None
    settling_ci: tuple[float | None, float | None]
    verdict: str
    service_factor: float | None = None
    diagnosis: dict[str, Any] | None = None

    def to_dict(self) -> dict[str, Any]:
        return json_safe({"loop": self.loop, "windows": self.windows, "assessed": self.assessed, "xi": self.xi,
                          "xi_ci": list(self.xi_ci), "settling_time": self.settling_time,
                          "settling_ci": list(self.settling_ci), "verdict": self.verdict,
                          "service_factor": self.service_factor, "diagnosis": self.diagnosis})


@dataclass(frozen=True)
class RunResult:
    """What a streaming run produced.

    Attributes
    ----------
    summary : tuple of LoopSummary
    windows : dict
        ``{loop: [window record, ...]}`` in window order.
    stats : dict
        :meth:`Pipeline.stats` at the end (samples, gaps, bad, late, duplicates, unknown topics …).
    events : dict
        Counts per event kind.
    first_events : list of dict
        The first events, in order (capped).
    extra : dict
        What the command adds (source counts, read report, publisher counts …).
    """

    summary: tuple[LoopSummary, ...]
    windows: dict[str, list[dict[str, Any]]]
    stats: dict[str, Any]
    events: dict[str, int]
    first_events: list[dict[str, Any]] = field(default_factory=list)
    extra: dict[str, Any] = field(default_factory=dict)

    def to_json(self, *, include_windows: bool = True) -> dict[str, Any]:
        """``{"loops": [{"loop", "windows"}], "summary", "stats", "events", "first_events", **extra}``."""
        out: dict[str, Any] = {}
        if include_windows:
            out["loops"] = [{"loop": k, "windows": v} for k, v in self.windows.items()]
        out.update(summary=[s.to_dict() for s in self.summary], stats=json_safe(self.stats), events=dict(self.events),
                   first_events=json_safe(self.first_events), **json_safe(self.extra))
        return out


def _fmt(x, spec=".3f") -> str:
    return "—" if x is None else format(x, spec)


def summary_table(rows: Sequence[LoopSummary], band_method: str | None = None) -> str:
    """Fixed-width table: loop, windows, last ξ with interval, τ_s with interval, verdict, service factor, diagnosis.

    The interval is each record's recommended one unless ``band_method`` names another."""
    head = ["loop", "windows", "ξ (last)", f"ξ {band_method or 'interval'}", "τ_s [samples]", "τ_s interval", "verdict"]
    service = any(r.service_factor is not None for r in rows)
    diagnosed = any(r.diagnosis for r in rows)
    head += ["service"] * service + ["diagnosis"] * diagnosed
    body = []
    for r in rows:
        row = [r.loop, f"{r.assessed}/{r.windows}", _fmt(r.xi), f"[{_fmt(r.xi_ci[0])}, {_fmt(r.xi_ci[1])}]",
               _fmt(r.settling_time, ".0f"), f"[{_fmt(r.settling_ci[0], '.0f')}, {_fmt(r.settling_ci[1], '.0f')}]",
               r.verdict]
        row += [_fmt(None if r.service_factor is None else 100 * r.service_factor, ".0f") + "%"] * service
        row += [(r.diagnosis or {}).get("primary") or "—"] * diagnosed
        body.append(row)
    widths = [max(len(x[i]) for x in [head, *body]) for i in range(len(head))]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(line, widths)).rstrip() for line in [head, *body])


def loop_summaries(config: PipelineConfig, windows: dict[str, list[dict]], *, band_method: str | None = None,
                   xi_alarm: float = XI_ALARM) -> tuple[LoopSummary, ...]:
    """One :class:`LoopSummary` per configured loop from its window records (oscillations shared plant-wide)."""
    latest = {u.name: next((r["diagnosis"] for r in reversed(windows.get(u.name, [])) if r.get("diagnosis")), None)
              for u in config.loops}
    shared = share_oscillations(latest)
    rows = []
    for u in config.loops:
        recs = windows.get(u.name, [])
        assessed = [r for r in recs if r.get("harris") and r["harris"].get("xi") is not None]
        last = assessed[-1] if assessed else (recs[-1] if recs else None)
        h = (last or {}).get("harris") or {}
        st = (last or {}).get("settling_time") or {}
        ci = lambda d: tuple(band(d, band_method))  # noqa: E731
        factors = [r["service_factor"] for r in recs if r.get("service_factor") is not None]
        rows.append(LoopSummary(u.name, len(recs), len(assessed), h.get("xi"), ci(h), st.get("value"), ci(st),
                                verdict(last, xi_alarm=xi_alarm, band_method=band_method),
                                service_factor=sum(factors) / len(factors) if factors else None,
                                diagnosis=shared.get(u.name)))
    return tuple(rows)


class StreamRunner:
    """Pipeline plus its outputs (see the module docstring).

    Parameters
    ----------
    config : PipelineConfig
    sink : recorders.rerun_sink.RerunSink, optional
    bus : ResultsBus, optional
    mode : {"thread", "inline"}
        The pipeline's scheduler mode.
    assess : callable, optional
        Passed to :class:`Pipeline` (tests inject fast stand-ins).
    tap_signals : bool
        Keep received samples and log them as ``loops/<loop>/signals/<signal>`` on close.
    band_method, xi_alarm : str, float
        For the band and the verdict.
    max_event_logs : int
        Events written to the TextLog before the rest are only counted.
    on_record : callable, optional
        ``on_record(loop, record)`` after each window (progress lines, tests).
    workers : int
        Assessments in parallel: ``1`` (default) on the pipeline's assessment thread
        (or inline, with ``mode="inline"``), more on a pool of worker processes
        (``Pipeline(..., workers=P, executor="process")``, see
        :mod:`cpa_stream.stream.workers`; ``assess`` must then be picklable, and
        ``mode`` is ignored).
    """

    def __init__(self, config: PipelineConfig, *, sink=None, bus=None, mode: Literal["thread", "inline"] = "thread",
                 assess=None, tap_signals: bool = False, band_method: str | None = None,
                 xi_alarm: float = XI_ALARM, max_event_logs: int = 10_000, max_first_events: int = 200,
                 on_record: Callable[[str, dict], None] | None = None, workers: int = 1,
                 active: Collection[str] | None = None):
        self.config, self.sink, self.bus = config, sink, bus
        self.band_method, self.xi_alarm = band_method, xi_alarm
        self.max_event_logs, self.max_first_events = max_event_logs, max_first_events
        self._on_record = on_record
        self._lock = threading.RLock()          # serialises sink / bookkeeping across worker and feed threads
        self._by_name = {u.name: u for u in config.units}
        running = config if active is None else replace(
            config, loops=[u for u in config.loops if u.name in active],
            groups=[g for g in config.groups if g.name in active])
        self.windows: dict[str, list[dict]] = {u.name: [] for u in running.units}
        self.event_counts: Counter = Counter()
        self.first_events: list[dict] = []
        self._logged_events = 0
        self._latest: dict[str, dict | None] = {u.name: None for u in running.loops}
        self._summary_due = 0.0  # monotonic time of the next plant-summary update in the recording
        self._grid: dict[str, tuple[float, float, int, float]] = {}  # loop -> (t0_s, ts_s, hop, span_s) once known
        self._tap: dict[str, list[Samples]] | None = None
        self._tap_rx: dict[str, list[int | None]] = {}   # receive time of each tapped message
        self._last_receive_ns: int | None = None           # of the latest message fed
        self._wall: dict[str, int] = {}                      # loop -> receive time of its latest logged window
        if tap_signals:
            self._tap = {}
            self._tap_roles = {t: (u.name, role) for u in config.loops for role, t in u.signals.items()}
        parallel = workers > 1
        self.pipeline = Pipeline(running, assess=assess, on_result=self._on_result, on_event=self._on_event,
                                 mode="thread" if parallel else mode, workers=workers,
                                 executor="process" if parallel else "thread")
        self.closed = False

    # ------------------------------------------------------------ input
    def feed(self, topic: str, data, receive_time_ns: int | None = None) -> None:
        """What a source hands over: payload bytes (or decoded samples) of one message, and its
        wall-clock receive time where the source has one (never invented: ``None`` otherwise)."""
        if receive_time_ns is not None:
            self._last_receive_ns = int(receive_time_ns)
        if self._tap is not None:
            data = self._tapped(topic, data, receive_time_ns)
        self.pipeline.feed(topic, data, receive_time_ns)

    def feed_many(self, messages: list) -> None:
        """:meth:`feed` for a burst ``[(topic, data, receive_time_ns), …]`` (:meth:`Pipeline.feed_many`)."""
        for _, _, ns in reversed(messages):
            if ns is not None:
                self._last_receive_ns = int(ns)
                break
        if self._tap is not None:
            messages = [(topic, self._tapped(topic, data, ns), ns) for topic, data, ns in messages]
        self.pipeline.feed_many(messages)

    def _tapped(self, topic: str, data, receive_time_ns: int | None):
        """Keep a tapped signal's samples for the recording; returns what the pipeline is fed (decoded once)."""
        if topic in self._tap_roles and isinstance(data, bytes | bytearray):
            try:
                data = decode_samples(bytes(data))
            except PayloadError:
                pass                      # the pipeline decodes again, counts and reports it
            else:
                with self._lock:
                    self._tap.setdefault(topic, []).append(data)
                    self._tap_rx.setdefault(topic, []).append(receive_time_ns)
        return data

    def add_loops(self, names: Iterable[str], *, routed: bool = True) -> None:
        """Start assessing configured loops/groups ``names`` (a fleet worker's takeover; see Pipeline.add_units)."""
        units = [self._by_name[n] for n in names]
        with self._lock:
            for u in units:
                self.windows.setdefault(u.name, [])
                if u.kind == "loop":
                    self._latest.setdefault(u.name, None)
        self.pipeline.add_units(units, routed=routed)

    def remove_loops(self, names: Iterable[str]) -> dict[str, int]:
        """Stop assessing ``names`` (given away); their windows so far stay in the summary."""
        return self.pipeline.remove_units(list(names))

    # ------------------------------------------------------------ outputs
    def _on_result(self, result: WindowResult) -> None:
        rec = window_record(result)
        with self._lock:
            self.windows.setdefault(result.loop, []).append(rec)
            if result.window is not None:
                self._learn_grid(result)
            if self.sink is not None:
                if result.kind == "loop":
                    wall = result.receive_time_ns
                    self.sink.log_window(result.loop, rec, result.window, wall_time_ns=wall)
                    if wall is not None:
                        self._wall[result.loop] = wall
                    if rec.get("harris"):
                        self._latest[result.loop] = rec
                    self._log_summary(rec, result.window, wall_time_ns=wall)
                if result.xcorr is not None:
                    self._log_xcorr(result)
        if self.bus is not None:
            try:
                self.bus.publish_record({**json_safe(result.to_dict(assessment=False)),
                                        "assessment": rec if result.assessment else None})
            except Exception:  # the bus must not stop the assessment
                log.exception("publishing %s window %d failed", result.loop, result.window)
        if self._on_record is not None:
            self._on_record(result.loop, rec)

    def _learn_grid(self, result: WindowResult) -> None:
        """The loop's sample grid, from its first window: then an event's window or row index has a plant time."""
        if result.loop in self._grid:
            return
        unit = self._by_name.get(result.loop)
        ts = float(getattr(unit, "ts_s", 0.0) or 0.0)
        if unit is not None and ts > 0 and math.isfinite(result.start_s) and math.isfinite(result.end_s):
            span = result.end_s - result.start_s       # the records' own convention for a window's end
            self._grid[result.loop] = (result.start_s - result.start_index * ts, ts, int(getattr(unit, "hop", 0) or 0),
                                       span)

    def _event_time(self, ev: PipelineEvent) -> float | None:
        """Plant time of an event: its window's end, its first row, else None (the sink places it at the latest)."""
        grid = self._grid.get(ev.loop or "")
        window, start = ev.data.get("window"), ev.data.get("start_index")
        if isinstance(window, int) and ev.loop:
            for rec in reversed(self.windows.get(ev.loop, [])[-64:]):
                if rec.get("window") == window and rec.get("end_s") is not None:
                    return float(rec["end_s"])
            if grid is not None and grid[2]:
                t0, ts, hop, span = grid
                return t0 + window * hop * ts + span
        if isinstance(start, int) and grid is not None:
            return grid[0] + start * grid[1]
        return None

    def _log_summary(self, rec: dict | None, window: int | None, *, force: bool = False,
                     wall_time_ns: int | None = None) -> None:
        """The worst-first plant ranking, refreshed at most every SUMMARY_EVERY_S (O(loops) each time);
        the final one (``force``) re-opens the recording on the worst loop."""
        now = time.monotonic()
        if not force and now < self._summary_due:
            return
        try:
            self.sink.log_summary(self._latest, window=window, plant_time_s=None if rec is None else rec.get("end_s"),
                                  wall_time_ns=wall_time_ns, reopen=force)
        except Exception:  # the recording must not stop the assessment
            log.exception("logging the plant summary failed")
        took = time.monotonic() - now
        self._summary_due = now + max(SUMMARY_EVERY_S, SUMMARY_COST_RATIO * took)

    def _log_xcorr(self, result: WindowResult) -> None:
        x = result.xcorr
        r = np.asarray(x.r, dtype=float)
        unit = self._by_name[result.loop]
        eps_roles = ["eps"] if unit.kind == "loop" else [k for k in unit.signals if k.startswith("eps:")]
        for i, eps in enumerate(eps_roles[: r.shape[0]]):
            for j, dither in enumerate(result.xcorr_inputs[: r.shape[1]]):
                name = lambda s: s.replace(":", "")  # noqa: E731  (entity path parts stay plain)
                self.sink.log_xcorr(result.loop, name(eps), name(dither), np.nan_to_num(r[i, j]), float(x.band),
                                    index=result.window, wall_time_ns=result.receive_time_ns)

    def _on_event(self, ev: PipelineEvent) -> None:
        with self._lock:
            self.event_counts[ev.kind] += 1
            if len(self.first_events) < self.max_first_events:
                self.first_events.append(ev.to_dict())
            if self.sink is None:
                return
            if self._logged_events < self.max_event_logs:
                level = "error" if ev.kind in _ERROR_KINDS else "warning" if ev.kind in _WARN_KINDS else "info"
                where = f"[{ev.loop}] " if ev.loop else ""
                window = ev.data.get("window")
                self.sink.log_event(f"{ev.kind}: {where}{ev.message}", level=level,
                                    window=window if isinstance(window, int) else None,
                                    plant_time_s=self._event_time(ev), wall_time_ns=self._last_receive_ns)
            elif self._logged_events == self.max_event_logs:
                self.sink.log_event(f"more than {self.max_event_logs} events: the rest are counted in the summary "
                                    "only", level="warning")
            self._logged_events += 1

    # ------------------------------------------------------------ end
    def summary(self) -> tuple[LoopSummary, ...]:
        with self._lock:
            ran = [u for u in self.config.loops if u.name in self.windows]   # a fleet worker: the loops it held
            return loop_summaries(replace(self.config, loops=ran, groups=[]), self.windows, band_method=self.band_method,
                                  xi_alarm=self.xi_alarm)

    def close(self, extra: dict[str, Any] | None = None) -> RunResult:
        """Flush the pipeline (end of data: pending rows become the last windows), close outputs, report."""
        if not self.closed:
            self.pipeline.close()
            self.closed = True
            if self.sink is not None:
                with self._lock:
                    self._log_tap()
                    loop = max((k for k, r in self._latest.items() if r), key=lambda k: self._latest[k]["end_s"],
                               default=None)
                    last = None if loop is None else self._latest[loop]
                    self._log_summary(last, None if last is None else last.get("window"), force=True,
                                      wall_time_ns=self._wall.get(loop))
                    self.sink.close()
        stats = self.pipeline.stats()
        return RunResult(self.summary(), {k: list(v) for k, v in self.windows.items()}, stats,
                         dict(self.event_counts), list(self.first_events),
                         {**({"recording": self.sink.destination} if getattr(self.sink, "destination", None) else {}),
                          **(extra or {})})

    def _log_tap(self) -> None:
        for topic, parts in (self._tap or {}).items():
            loop, role = self._tap_roles[topic]
            s = Samples.concatenate(parts)
            order = np.argsort(s.t, kind="stable")
            rx = self._tap_rx.get(topic, [])
            wall = None                      # each sample at its message's receive time, where all have one
            if len(rx) == len(parts) and all(x is not None for x in rx):
                wall = np.repeat(np.asarray(rx, dtype=np.int64), [len(p.t) for p in parts])[order]
            self.sink.log_signal(loop, role, s.t[order], s.v[order], wall_time_ns=wall)
