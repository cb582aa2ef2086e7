"""The glue shared by ``watch``, ``replay`` and ``demo``: pipeline → recording, bus, event log, summary.

:class:`StreamRunner` owns a :class:`~cpa_stream.pipeline.Pipeline` and routes
what it hands out:

* each :class:`~cpa_stream.pipeline.WindowResult` becomes one *window record*
  (:func:`window_record`: the DESIGN §5 window dict of its assessment, plus
  ``window``, ``complete``, ``seed``, ``point``, ``error`` and the pipeline's
  flags merged into ``flags``), logged to the Rerun sink (``log_window``, with the
  ε–dither correlation as ``log_xcorr``), published on the results bus, and kept
  for ``--json`` and the summary;
* each :class:`~cpa_stream.pipeline.PipelineEvent` is counted by kind and written
  to the ``events`` TextLog (the first ``max_event_logs``; past that, one line
  says how many more were counted but not logged), so gaps, bad samples, late /
  duplicate samples, unknown topics, malformed payloads and skipped windows
  reach the user;
* :meth:`StreamRunner.close` flushes the pipeline, logs the tapped raw signals
  (``loops/<loop>/signals/<signal>``, decimated), closes the recording, and
  returns a :class:`RunResult` (summary, counts, records).

Verdict (SPEC is silent; what a control engineer expects from a traffic light),
on the *last assessed* window of a loop, using the ``band_method`` interval of ξ:
``"poor"`` when its lower limit exceeds ``xi_alarm`` (clearly worse than the alarm
level), ``"ok"`` when its upper limit is below ``xi_alarm``, ``"marginal"`` when
the interval straddles it, ``"slow"`` overriding ``"ok"`` when τ_s exceeds the
SPEC §1 limit of 300 samples; ``"error"`` / ``"not assessed"`` / ``"no data"`` otherwise.
"""
from __future__ import annotations

import logging
import math
import threading
import time
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from ..config import PipelineConfig
from ..errors import PayloadError
from ..payload import Samples, decode_samples
from ..pipeline import Pipeline, PipelineEvent, WindowResult

__all__ = ["StreamRunner", "RunResult", "LoopSummary", "window_record", "summary_table", "verdict", "XI_ALARM",
           "SETTLING_LIMIT"]

log = logging.getLogger(__name__)
XI_ALARM = 2.0
SUMMARY_EVERY_S = 2.0  #: wall seconds between plant-summary updates in a live recording
SETTLING_LIMIT = 300
_WARN_KINDS = {"pool_restarted", "bad_message", "unknown_topic", "gap", "bad_samples", "late", "duplicate", "resync",
               "incomplete_window", "coalesced", "window_dropped", "non_stationary"}
_ERROR_KINDS = {"assess_error"}


def _safe(x: Any) -> Any:
    """JSON-safe copy: NaN / inf → None, numpy scalars → Python (nested)."""
    if isinstance(x, Mapping):
        return {str(k): _safe(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_safe(v) for v in x]
    if isinstance(x, np.ndarray):
        return _safe(x.tolist())
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def window_record(result: WindowResult) -> dict[str, Any]:
    """The window record logged, published and written for one result (see module docstring)."""
    rec: dict[str, Any]
    if result.assessment is not None and hasattr(result.assessment, "to_dict"):
        rec = result.assessment.to_dict()
    else:
        rec = {"start_s": result.start_s, "end_s": result.end_s, "n": result.n, "stationary": result.stationary,
               "order": None if result.point is None else result.point.get("order")}
    rec["flags"] = [*result.flags, *rec.get("flags", [])]
    rec.update(window=result.window, start_index=result.start_index, complete=result.complete, seed=result.seed,
               point=result.point, error=result.error)
    return _safe(rec)


def verdict(rec: Mapping[str, Any] | None, *, xi_alarm: float = XI_ALARM, band_method: str | None = None) -> str:
    """Traffic-light verdict of one window record (module docstring).

    ``band_method`` ``None``: the interval the record recommends (``harris.method``),
    ``bc_percentile`` for records written before it existed.
    """
    if rec is None:
        return "no data"
    if rec.get("error"):
        return "error"
    harris = rec.get("harris")
    if not rec.get("complete", True) or not harris or harris.get("xi") is None:
        return "not assessed"
    method = band_method or harris.get("method") or "bc_percentile"
    ci = (harris.get("ci") or {}).get(method) or next(iter((harris.get("ci") or {}).values()), None)
    lo, hi = (None, None) if not ci else ci
    xi = harris["xi"]
    lo = xi if lo is None else lo
    hi = xi if hi is None else hi
    if lo > xi_alarm:
        return "poor"
    tau = (rec.get("settling_time") or {}).get("value")
    if hi < xi_alarm:
        return "slow" if tau is not None and tau > SETTLING_LIMIT else "ok"
    return "marginal"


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

    def to_dict(self) -> dict[str, Any]:
        return _safe({"loop": self.loop, "windows": self.windows, "assessed": self.assessed, "xi": self.xi,
                      "xi_ci": list(self.xi_ci), "settling_time": self.settling_time,
                      "settling_ci": list(self.settling_ci), "verdict": self.verdict})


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
        out.update(summary=[s.to_dict() for s in self.summary], stats=_safe(self.stats), events=dict(self.events),
                   first_events=_safe(self.first_events), **_safe(self.extra))
        return out


def _fmt(x, spec=".3f") -> str:
    return "—" if x is None else format(x, spec)


def summary_table(rows: Sequence[LoopSummary], band_method: str | None = None) -> str:
    """Fixed-width table: loop, windows, last ξ with interval, τ_s with interval, verdict."""
    head = ["loop", "windows", "ξ (last)", f"ξ {band_method or 'interval'}", "τ_s", "τ_s interval", "verdict"]
    body = [[r.loop, f"{r.assessed}/{r.windows}", _fmt(r.xi), f"[{_fmt(r.xi_ci[0])}, {_fmt(r.xi_ci[1])}]",
             _fmt(r.settling_time, ".0f"), f"[{_fmt(r.settling_ci[0], '.0f')}, {_fmt(r.settling_ci[1], '.0f')}]",
             r.verdict] for r in rows]
    widths = [max(len(x[i]) for x in [head, *body]) for i in range(len(head))]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(line, widths)).rstrip() for line in [head, *body])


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
        :mod:`cpa_stream.pipeline.workers`; ``assess`` must then be picklable, and
        ``mode`` is ignored).
    """

    def __init__(self, config: PipelineConfig, *, sink=None, bus=None, mode: Literal["thread", "inline"] = "thread",
                 assess=None, tap_signals: bool = False, band_method: str | None = None,
                 xi_alarm: float = XI_ALARM, max_event_logs: int = 10_000, max_first_events: int = 200,
                 on_record: Callable[[str, dict], None] | None = None, workers: int = 1):
        self.config, self.sink, self.bus = config, sink, bus
        self.band_method, self.xi_alarm = band_method, xi_alarm
        self.max_event_logs, self.max_first_events = max_event_logs, max_first_events
        self._on_record = on_record
        self._lock = threading.RLock()          # serialises sink / bookkeeping across worker and feed threads
        self.windows: dict[str, list[dict]] = {u.name: [] for u in config.units}
        self.event_counts: Counter = Counter()
        self.first_events: list[dict] = []
        self._logged_events = 0
        self._latest: dict[str, dict | None] = {u.name: None for u in config.loops}
        self._summary_due = 0.0  # monotonic time of the next plant-summary update in the recording
        self._tap: dict[str, list[Samples]] | None = None
        if tap_signals:
            self._tap = {}
            self._tap_roles = {t: (u.name, role) for u in config.loops for role, t in u.signals.items()}
        parallel = workers > 1
        self.pipeline = Pipeline(config, assess=assess, on_result=self._on_result, on_event=self._on_event,
                                 mode="thread" if parallel else mode, workers=workers,
                                 executor="process" if parallel else "thread")
        self.closed = False

    # ------------------------------------------------------------ input
    def feed(self, topic: str, data, receive_time_ns: int | None = None) -> None:
        """What a source hands over: payload bytes (or decoded samples) of one message."""
        if self._tap is not None and topic in self._tap_roles and isinstance(data, bytes | bytearray):
            try:
                data = decode_samples(bytes(data))
            except PayloadError:
                pass                      # the pipeline decodes again, counts and reports it
            else:
                with self._lock:
                    self._tap.setdefault(topic, []).append(data)
        self.pipeline.feed(topic, data, receive_time_ns)

    # ------------------------------------------------------------ outputs
    def _on_result(self, result: WindowResult) -> None:
        rec = window_record(result)
        with self._lock:
            self.windows.setdefault(result.loop, []).append(rec)
            if self.sink is not None:
                if result.kind == "loop":
                    self.sink.log_window(result.loop, rec, result.window)
                    if rec.get("harris"):
                        self._latest[result.loop] = rec
                    self._log_summary(rec, result.window)
                if result.xcorr is not None:
                    self._log_xcorr(result)
        if self.bus is not None:
            try:
                self.bus.publish_record({**_safe(result.to_dict()), "assessment": rec if result.assessment else None})
            except Exception:  # the bus must not stop the assessment
                log.exception("publishing %s window %d failed", result.loop, result.window)
        if self._on_record is not None:
            self._on_record(result.loop, rec)

    def _log_summary(self, rec: dict | None, window: int | None, *, force: bool = False) -> None:
        """The worst-first plant ranking, refreshed at most every SUMMARY_EVERY_S (O(loops) each time)."""
        now = time.monotonic()
        if not force and now < self._summary_due:
            return
        self._summary_due = now + SUMMARY_EVERY_S
        try:
            self.sink.log_summary(self._latest, window=window, plant_time_s=None if rec is None else rec.get("end_s"))
        except Exception:  # the recording must not stop the assessment
            log.exception("logging the plant summary failed")

    def _log_xcorr(self, result: WindowResult) -> None:
        x = result.xcorr
        r = np.asarray(x.r, dtype=float)
        unit = next(u for u in self.config.units if u.name == result.loop)
        eps_roles = ["eps"] if unit.kind == "loop" else [k for k in unit.signals if k.startswith("eps:")]
        for i, eps in enumerate(eps_roles[: r.shape[0]]):
            for j, dither in enumerate(result.xcorr_inputs[: r.shape[1]]):
                name = lambda s: s.replace(":", "")  # noqa: E731  (entity path parts stay plain)
                self.sink.log_xcorr(result.loop, name(eps), name(dither), np.nan_to_num(r[i, j]), float(x.band),
                                    index=result.window)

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
                                    window=window if isinstance(window, int) else None)
            elif self._logged_events == self.max_event_logs:
                self.sink.log_event(f"more than {self.max_event_logs} events: the rest are counted in the summary "
                                    "only", level="warning")
            self._logged_events += 1

    # ------------------------------------------------------------ end
    def summary(self) -> tuple[LoopSummary, ...]:
        rows = []
        with self._lock:
            for u in self.config.loops:
                recs = self.windows.get(u.name, [])
                assessed = [r for r in recs if r.get("harris") and r["harris"].get("xi") is not None]
                last = assessed[-1] if assessed else (recs[-1] if recs else None)
                h = (last or {}).get("harris") or {}
                st = (last or {}).get("settling_time") or {}
                ci = lambda d: tuple((d.get("ci") or {}).get(self.band_method or d.get("method") or "bc_percentile")  # noqa: E731
                                     or (None, None))
                rows.append(LoopSummary(u.name, len(recs), len(assessed), h.get("xi"), ci(h), st.get("value"), ci(st),
                                        verdict(last, xi_alarm=self.xi_alarm, band_method=self.band_method)))
        return tuple(rows)

    def close(self, extra: dict[str, Any] | None = None) -> RunResult:
        """Flush the pipeline (end of data: pending rows become the last windows), close outputs, report."""
        if not self.closed:
            self.pipeline.close()
            self.closed = True
            if self.sink is not None:
                with self._lock:
                    self._log_tap()
                    last = max((r for r in self._latest.values() if r), key=lambda r: r["end_s"], default=None)
                    self._log_summary(last, None if last is None else last.get("window"), force=True)
                    self.sink.close()
        stats = self.pipeline.stats()
        return RunResult(self.summary(), {k: list(v) for k, v in self.windows.items()}, stats,
                         dict(self.event_counts), list(self.first_events), dict(extra or {}))

    def _log_tap(self) -> None:
        for topic, parts in (self._tap or {}).items():
            loop, role = self._tap_roles[topic]
            s = Samples.concatenate(parts)
            order = np.argsort(s.t, kind="stable")
            self.sink.log_signal(loop, role, s.t[order], s.v[order])


# ---------------------------------------------------------------- command-line glue (watch / replay / demo)

def add_loop_config_arg(parser, *, required: bool = False) -> None:
    """``--config LOOPS.toml`` (DESIGN §2). Call after ``add_zenoh_args`` on a parser made with
    ``conflict_handler="resolve"``: Zenoh's own JSON5 file then stays on ``-c`` / ``--zenoh-config``."""
    parser.add_argument("--config", dest="loops_config", metavar="LOOPS.toml", required=required,
                        help="loop configuration (DESIGN §2 TOML)")
    if any(a.dest == "zenoh_config" for a in parser._actions):
        parser.add_argument("--zenoh-config", dest="zenoh_config", metavar="FILE",
                            help="Zenoh JSON5 configuration file (also -c)")


def open_sink(args, application_id: str, config: PipelineConfig, *, default_save: str | None,
              recording_id: str | None = None):
    """A :class:`recorders.rerun_sink.RerunSink` on the recording the user's Rerun options ask for."""
    from recorders.rerun_sink import RerunSink, make_blueprint, open_recording

    blueprint = make_blueprint([u.name for u in config.loops], alarm_xi=XI_ALARM)
    rec = open_recording(args, application_id, recording_id=recording_id, blueprint=blueprint,
                         default_save=default_save)
    return RerunSink(rec, alarm_xi=XI_ALARM)


def print_report(res: RunResult, args, *, file=None) -> None:
    """The summary table and the counts (stdout, or stderr when ``--json -`` owns stdout); then ``--json``."""
    import sys

    from ..cli.common import write_json

    out = file or (sys.stderr if getattr(args, "json", None) == "-" else sys.stdout)
    print(summary_table(res.summary), file=out)
    s = res.stats
    counts = {k: sum(sum(v[k].values()) for v in s["loops"].values())
              for k in ("gaps", "bad_quality", "non_finite", "late", "duplicates")}
    w = s["windows"]
    print(f"samples {s['samples_in']}, gaps {counts['gaps']}, bad quality {counts['bad_quality']}, "
          f"non-finite {counts['non_finite']}, late {counts['late']}, duplicates {counts['duplicates']}, "
          f"unknown topics {sum(s['unknown_topics'].values())}, malformed messages {s['bad_messages']}; "
          f"windows {w['submitted']} ({w['assessed']} assessed, {w['incomplete']} incomplete, "
          f"{w['skipped']} skipped, {w['failed']} failed)", file=out)
    if res.events:
        print("events: " + ", ".join(f"{k} {n}" for k, n in sorted(res.events.items())), file=out)
    write_json(res.to_json(), getattr(args, "json", None))
