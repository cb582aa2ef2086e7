"""Rerun blueprints for cpa-stream recordings, laid out for a control engineer (docs/formats.md#rerun-recording).

What a user sees first is a **loop ranking** (worst Harris index first), so a plant
with 1000 loops stays navigable; then one tab per loop with

* the Harris index ξ (1 = minimum variance) with its interval band and a red
  reference line at the user's alarm threshold, and η = 1/ξ (0–1, as plant tools show it);
* the closed-loop settling time τ_s [samples] with its band, the selected model
  order and the stationarity verdict per window;
* the raw signals (PV/SP/prediction, OP/dither) and the ε–dither cross-correlation
  bars r(k) with their ±1.96/√N band — on a loop without dither the correlation view
  is left out and the OP view says "no dither on this loop";

every index drawn as a line *and* a point per window (one window still shows), its
interval as a shaded band; one tab per mismatch pair (θ̂ by lag as bars with their
band, docs/methods.md#closed-loop-mismatch-estimate) and the before/after prediction-error tab
(docs/methods.md#shrink-step), a validation tab (docs/methods.md#monte-carlo-validation), and the event log along the bottom. Everything a mismatch
recording shows outside the before/after signals is timeline-free (bars, Markdown),
because a Rerun view always uses the one timeline the time panel has selected.
Names, colours and units are set here, as view overrides, so every writer gets the
same picture; where a view has one series plus its band, the title names the
colours and the legend is off, so no legend covers the first windows.

The ranking and the correlation envelope are data, not layout: :func:`log_summary`
writes ``summary/…`` (the ranking table, ranked ξ bars, loop counts) and
:func:`log_xcorr_envelope` writes the band as bars beside the correlations.

Examples
--------
>>> bp = make_blueprint(["FIC101", "TIC200"], alarm_xi=2.0)
>>> type(bp).__name__
'Blueprint'
>>> [t.name for t in loop_tabs(["FIC101"])]
['FIC101']
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from cpa_stream.assess.verdict import BAND_METHOD, XI_ALARM, band, verdict
from cpa_stream.errors import ConfigError

from recorders.areas import area_markdown
from recorders.timelines import PLANT_TIME, set_times

__all__ = [
    "make_blueprint", "loop_tab", "loop_tabs", "summary_tab", "mismatch_tab", "validation_tab",
    "log_summary", "log_xcorr_envelope", "bars", "rank_loops", "ranking_markdown", "LoopRankResult", "has_dither",
    "PALETTE", "CYCLE", "SIGNAL_NAMES", "SUMMARY", "VERDICT_COLOURS", "LAYOUT", "MAX_LOOP_TABS", "opens_on_overview",
    "TREND_LOOPS",
]

#: one colour per meaning, the same in every view (tab10: readable on the light and the dark theme)
PALETTE: dict[str, tuple[int, int, int]] = {
    "index": (31, 119, 180), "band": (158, 198, 230), "alarm": (214, 39, 40), "eta": (44, 160, 44),
    "settling": (148, 103, 189), "settling_band": (197, 176, 213), "order": (140, 86, 75),
    "stationary": (23, 190, 207), "pv": (31, 119, 180), "sp": (127, 127, 127), "yhat": (44, 160, 44),
    "op": (255, 127, 14), "dither": (188, 189, 34), "eps": (227, 119, 194), "xcorr": (31, 119, 180),
    "xcorr_band": (199, 199, 199), "theta": (255, 127, 14), "before": (214, 39, 40), "after": (44, 160, 44),
}
#: distinct colours for one line per loop in the overview
CYCLE = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75),
         (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207)]

#: signal roles (docs/formats.md#signals-and-topics), named as a control engineer reads them
SIGNAL_NAMES: dict[str, tuple[str, str]] = {
    "y": ("PV y (measured)", "pv"), "r": ("SP r (set-point)", "sp"), "yhat": ("model prediction ŷ", "yhat"),
    "u": ("OP u (controller output)", "op"), "ud": ("input dither u_d", "dither"),
    "rd": ("set-point dither r_d", "dither"), "eps": ("prediction error ε = y − ŷ", "eps"),
    "mode": ("mode (auto = 1)", "dither"),
}

#: static JSON of a loop recording's :func:`make_blueprint` arguments (``loops``, ``alarm_xi``, ``signals``),
#: so a reader (``cpa-stream snapshot``) lays the recording out again exactly as its writer did
LAYOUT = "layout"
#: entity paths the summary writer uses
SUMMARY = {"ranking": "summary/ranking", "xi_ranked": "summary/xi_ranked",
           "above_alarm": "summary/loops_above_alarm", "assessed": "summary/loops_assessed", "areas": "summary/areas"}
#: loop tabs a recording carries at most; a recording of more loops that knows its plant areas opens on the overview
MAX_LOOP_TABS = 50
#: loops whose ξ the plant summary draws over time (the first of the recording's loops)
TREND_LOOPS = 20
#: bar colour of a loop in the ranked bars, by its verdict (``cpa_stream.assess.verdict``)
VERDICT_COLOURS: dict[str, tuple[int, int, int]] = {
    "poor": PALETTE["alarm"], "marginal": (255, 127, 14), "slow": PALETTE["settling"], "ok": PALETTE["eta"]}
#: the verdict colours in words, for view titles
VERDICT_KEY = "red poor, orange marginal, purple slow, green ok"
#: dither roles: a loop with none of them has no OP/dither or ε–dither correlation data
DITHER_ROLES = frozenset({"ud", "rd"})



def _lines(name: str, color: str, width: float = 2.0) -> rr.SeriesLines:
    return rr.SeriesLines(names=name, colors=[PALETTE[color]], widths=width)


def _points(name: str, color: str, size: float = 3.0) -> rr.SeriesPoints:
    return rr.SeriesPoints(names=name, colors=[PALETTE[color]], marker_sizes=size)


def _line_and_points(name: str, color: str, width: float = 2.0, size: float = 3.0) -> list:
    """A line through the windows and a point on each: one window still shows."""
    return [_lines(name, color, width), _points(name, color, size)]


def _band(name: str, color: str) -> rr.Measurements:
    """Style of a ``…/band`` entity: the ±σ band of a ``Measurements`` drawn shaded, its centre line hidden."""
    return rr.Measurements.from_fields(names=name, colors=[PALETTE[color]], widths=[0.0])


def _whole_history() -> rrb.TimeAxis:
    # the viewer's default x range follows the time cursor over a few seconds; an engineer wants the whole record
    everything = rrb.TimeRangeBoundary.infinite()
    return rrb.TimeAxis(view_range=rrb.TimeRange(start=everything, end=everything))


def _ts_view(name: str, series: Mapping[str, Any], *, y_range: tuple[float, float] | None = None,
             legend: bool = False, corner: str = "RightTop") -> rrb.TimeSeriesView:
    """A time-series view over exactly ``series`` (path → style or styles); legend off unless asked for."""
    return rrb.TimeSeriesView(
        name=name, origin="/", contents=[f"+ {p}" for p in series], overrides=dict(series), axis_x=_whole_history(),
        axis_y=rrb.ScalarAxis(range=y_range, zoom_lock=False) if y_range else None,
        plot_legend=rrb.PlotLegend(corner=corner, visible=legend),
    )


def _with_band(base: str, label: str, color: str, band_color: str, band: str) -> dict[str, Any]:
    """An index (line + points), its interval shaded, and the interval's edges thin (they set the y range)."""
    return {f"{base}/band": _band(f"{label} 95% interval ({band})", band_color),
            f"{base}/ci_low": _line_and_points(f"{label} 95% low", band_color, 1.0, 2.0),
            f"{base}/ci_high": _line_and_points(f"{label} 95% high", band_color, 1.0, 2.0),
            base: _line_and_points(label, color, 2.5, 3.5)}


# --------------------------------------------------------------------------- per loop
def _index_views(base: str, alarm_xi: float | None, band: str) -> list[rrb.View]:
    xi = _with_band(f"{base}/harris/xi", "ξ (Harris index)", "index", "band", band)
    alarm = ""
    if alarm_xi is not None:
        xi[f"{base}/harris/xi/alarm"] = _lines(f"alarm ξ = {alarm_xi:g}", "alarm", 2.5)
        alarm = f", red line: alarm ξ = {alarm_xi:g}"
    eta = _with_band(f"{base}/harris/eta", "η = 1/ξ", "eta", "band", band)
    return [_ts_view(f"Harris index ξ (blue; 1 = minimum variance, higher = worse), shaded: 95% {band}{alarm}", xi),
            _ts_view("η = 1/ξ (green; 0–1, higher = better), shaded: 95% interval", eta, y_range=(0.0, 1.05))]


def _model_views(base: str, band: str) -> list[rrb.View]:
    st = _with_band(f"{base}/settling_time", "τ_s", "settling", "settling_band", band)
    return [_ts_view(f"closed-loop settling time τ_s [samples] (purple), shaded: 95% {band}", st),
            _ts_view("model order p (AIC)", {f"{base}/order": _line_and_points("order p", "order")}),
            _ts_view("stationary window? (1 = yes, 0 = no)",
                     {f"{base}/stationary": _line_and_points("stationary", "stationary", 1.0, 4.0)},
                     y_range=(-0.1, 1.1))]


def _signal_views(base: str, dither: bool | None, op: bool | None = None) -> list[rrb.View]:
    def group(roles: Sequence[str]) -> dict[str, rr.SeriesLines]:
        return {f"{base}/signals/{s}": _lines(SIGNAL_NAMES[s][0], SIGNAL_NAMES[s][1], 1.2) for s in roles}

    process = _ts_view("process: PV (blue), SP (grey), prediction ŷ (green)", group(["y", "r", "yhat"]))
    if dither is False and op is False:     # a PV-only loop (a historian export): nothing else can be drawn
        return [_ts_view("process: PV (blue), SP (grey), prediction ŷ (green) — no OP or dither on this loop",
                         group(["y", "r", "yhat"]))]
    if dither is False:
        return [process, _ts_view("controller: OP (orange) — no dither on this loop", group(["u"]))]
    return [process, _ts_view("controller: OP (orange), dither (olive)", group(["u", "ud", "rd"])),
            rrb.BarChartView(origin=f"{base}/xcorr", name="ε–dither cross-correlation r(k) by lag k "
                             "(blue past the grey ±1.96/√N band = significant)", plot_legend=rrb.PlotLegend(visible=False))]


def loop_tab(loop: str, *, alarm_xi: float | None = None, band_method: str = BAND_METHOD,
             dither: bool | None = None, op: bool | None = None) -> rrb.Vertical:
    """The tab of one loop: indices with bands (top), model (middle), signals and correlations (bottom).

    ``dither=False`` (the loop has no dither signal) leaves out the views that cannot have
    data and says so, and with ``op=False`` too (no OP either) the controller view; ``None``
    (not known) draws them all.
    """
    base = f"loops/{loop}"
    signals = _signal_views(base, dither, op)
    return rrb.Vertical(
        rrb.Horizontal(*_index_views(base, alarm_xi, band_method), column_shares=[2, 1]),
        rrb.Horizontal(*_model_views(base, band_method), column_shares=[2, 1, 1]),
        rrb.Horizontal(*signals, column_shares=[2] * len(signals)),
        row_shares=[3, 2, 2], name=loop,
    )


def has_dither(signals: Mapping[str, Any] | Sequence[str] | None) -> bool | None:
    """Whether a loop's signal roles include a dither (``None`` when they are not known)."""
    return None if signals is None else bool(DITHER_ROLES & set(signals))


def loop_tabs(loops: Sequence[str], *, alarm_xi: float | None = None, band_method: str = BAND_METHOD,
              max_tabs: int = MAX_LOOP_TABS, signals: Mapping[str, Any] | None = None) -> list[rrb.Vertical]:
    """Tabs for the first ``max_tabs`` loops (the ranking table reaches the rest);
    ``signals`` maps a loop to its signal roles (see :func:`loop_tab`)."""
    return [loop_tab(lp, alarm_xi=alarm_xi, band_method=band_method,
                     dither=None if signals is None else has_dither(signals.get(lp, ())),
                     op=None if signals is None else "u" in set(signals.get(lp, ())))
            for lp in list(loops)[:max_tabs]]


# --------------------------------------------------------------------------- plant summary
def summary_tab(loops: Sequence[str], *, alarm_xi: float | None = None, max_series: int = TREND_LOOPS,
                areas: bool = False) -> rrb.Horizontal:
    """The plant overview: the ranking table (worst ξ first), ranked bars by loop name, and counts over time;
    with ``areas`` the per-area table (``summary/areas``) under the ranking."""
    # points, not lines: a batch run writes one count, which a line would not show
    counts = {SUMMARY["assessed"]: rr.SeriesPoints(names="loops assessed", colors=[PALETTE["sp"]], marker_sizes=4.0)}
    if alarm_xi is not None:
        counts[SUMMARY["above_alarm"]] = rr.SeriesPoints(names=f"loops with ξ > {alarm_xi:g}",
                                                         colors=[PALETTE["alarm"]], marker_sizes=5.0)
    trend = {f"loops/{lp}/harris/xi": [rr.SeriesLines(names=lp, colors=[CYCLE[k % len(CYCLE)]], widths=1.5),
                                       rr.SeriesPoints(names=lp, colors=[CYCLE[k % len(CYCLE)]], marker_sizes=2.5)]
             for k, lp in enumerate(list(loops)[:max_series])}
    alarm = f"; pink ≤ alarm {alarm_xi:g}" if alarm_xi is not None else ""
    # Rerun 0.41 names a bar chart's series by its entity path (BarChart has no name), so no legend here:
    # the (short: the view is narrow) title names the colours, the table beside it the loop of each rank #
    right = [rrb.BarChartView(origin=SUMMARY["xi_ranked"], name=f"latest ξ by rank #: {VERDICT_KEY}{alarm}",
                              plot_legend=rrb.PlotLegend(visible=False)),
             _ts_view("loop count" + (f" above alarm ξ = {alarm_xi:g}" if alarm_xi is not None else ""), counts,
                      legend=True)]
    if trend:
        right.insert(1, _ts_view(f"ξ of {len(trend)} loop(s) over time", trend, legend=True))
    left = rrb.TextDocumentView(origin=SUMMARY["ranking"], name="loop ranking: worst Harris index first")
    if areas:
        left = rrb.Vertical(rrb.TextDocumentView(origin=SUMMARY["areas"], name="plant areas: worst loop first "
                                                 "(open one: cpa-stream area REC.rrd AREA)"), left, row_shares=[2, 3])
    return rrb.Horizontal(left, rrb.Vertical(*right), column_shares=[3, 2], name="plant summary")


def opens_on_overview(loops: Sequence[str], areas: Mapping[str, Sequence[str]] | None,
                      max_loop_tabs: int = MAX_LOOP_TABS) -> bool:
    """Whether :func:`make_blueprint` lays out the plant overview (no loop tabs): more loops than tabs, areas known."""
    return areas is not None and len(loops) > max_loop_tabs


# --------------------------------------------------------------------------- mismatch, validation
def mismatch_tab(output: str, input_: str) -> rrb.Vertical:
    """θ̂_ij = G_ij − Ĝ_ij by lag as bars over their band (timeline-free: drawn on any timeline)."""
    base = f"mismatch/{output}__{input_}"
    return rrb.Vertical(
        rrb.BarChartView(origin=f"{base}/bars", name=f"model error θ̂ = G − Ĝ, {output} ← {input_}, by lag [samples], "
                         "first round: red bar = its band excludes 0 (mismatch), blue = not significant, grey = band",
                         plot_legend=rrb.PlotLegend(visible=False)),
        rrb.BarChartView(origin=f"{base}/rounds", name=f"θ̂ {output}←{input_}, every round side by side "
                         "(later rounds shrink toward 0)", plot_legend=rrb.PlotLegend(corner="RightTop", visible=True)),
        row_shares=[3, 2], name=f"θ̂ {output}←{input_}",
    )


def _gap_tab() -> rrb.Horizontal:
    """The shrink step on held-out data (docs/methods.md#shrink-step): ε before (red) and after (green) the
    correction, ε variance per round, the findings."""
    return rrb.Horizontal(
        rrb.Vertical(
            rrb.TimeSeriesView(origin="mismatch/gap", name="held-out prediction error ε before (red) / after (green) "
                               "the model correction", axis_x=_whole_history(),
                               plot_legend=rrb.PlotLegend(corner="RightTop", visible=True)),
            rrb.BarChartView(origin="mismatch/iterations", name="ε variance per round (estimation data), by round",
                             plot_legend=rrb.PlotLegend(corner="RightTop", visible=True)),
            row_shares=[3, 2],
        ),
        rrb.TextDocumentView(origin="mismatch/findings", name="findings, corrected model, gap"),
        column_shares=[3, 2], name="gap: before / after",
    )


def validation_tab(methods: Sequence[str], *, level: float = 0.95) -> rrb.Horizontal:
    """The Monte Carlo coverage study: actual coverage per interval method vs window length N, nominal level in red."""
    cov = {f"validation/coverage/{m}": rr.SeriesLines(names=m, colors=[CYCLE[k % 10]], widths=2.0)
           for k, m in enumerate(methods)}
    cov["validation/coverage/nominal"] = _lines(f"nominal {level:.0%}", "alarm", 1.5)
    width = {f"validation/width/{m}": rr.SeriesLines(names=m, colors=[CYCLE[k % 10]], widths=2.0)
             for k, m in enumerate(methods)}
    return rrb.Horizontal(_ts_view("actual coverage of the true ξ (timeline n = window length N)", cov),
                          _ts_view("mean interval width", width), name="coverage")


def _tab_index(tabs: Sequence[rrb.Container | rrb.View], name: str | None) -> int | None:
    # Rerun matches an active tab by name only for views; containers go by position
    if name is None:
        return None
    names = [t.name for t in tabs]
    if name not in names:
        raise ConfigError(f"active_tab: expected one of {', '.join(map(str, names))}; got {name!r}")
    return names.index(name)


def make_blueprint(
    loops: Sequence[str],
    *,
    mismatch_pairs: Sequence[tuple[str, str]] = (),
    alarm_xi: float | None = None,
    max_loop_tabs: int = MAX_LOOP_TABS,
    band_method: str = BAND_METHOD,
    validation_methods: Sequence[str] = (),
    timeline: str | None = None,
    active_tab: str | None = None,
    signals: Mapping[str, Any] | None = None,
    areas: Mapping[str, Sequence[str]] | None = None,
) -> rrb.Blueprint:
    """The whole viewport: plant summary, loop tabs, mismatch and validation tabs, events along the bottom.

    Parameters
    ----------
    loops : sequence of str
        Loop names (``loops/<loop>/…``); tabs for the first ``max_loop_tabs``.
    mismatch_pairs : sequence of (output, input)
        Flagged pairs: one θ̂ tab each, plus the before/after gap tab.
    alarm_xi : float, optional
        The user's alarm threshold on ξ (drawn red where the sink logs ``harris/xi/alarm``).
    validation_methods : sequence of str
        Interval methods of a coverage study (``validation/…``); adds the coverage tab.
    timeline : str, optional
        The timeline the viewer opens on; default ``plant_time`` (signals and indices on one
        axis; the mismatch tabs draw on any timeline), ``n`` for a validation-only recording.
    active_tab : str, optional
        The tab shown first (a loop name, ``"plant summary"``, ``"θ̂ y1←u2"`` …); default the summary.
    signals : mapping, optional
        ``{loop: signal roles}`` (``y``, ``u``, ``ud`` …): a loop without a dither gets no
        OP/dither correlation view (the OP view says so); not given, every view is drawn.
    areas : mapping, optional
        ``{area: loops}`` (:func:`recorders.areas.plant_areas`). With more loops than ``max_loop_tabs``
        the layout is the plant overview: the summary tab with the per-area table and no loop tab
        (a view per loop is what made a 10 000-loop recording slow to open); one area's tabs come
        from ``cpa-stream area`` (docs/formats.md#large-plants).

    Examples
    --------
    >>> bp = make_blueprint(["L1"], mismatch_pairs=[("y1", "u2")], alarm_xi=2.0)
    >>> isinstance(bp, rrb.Blueprint)
    True
    """
    tabs: list[rrb.Container | rrb.View] = []
    overview = opens_on_overview(loops, areas, max_loop_tabs)
    if loops:
        tabs.append(summary_tab(loops, alarm_xi=alarm_xi, areas=overview))
    if not overview:
        tabs += loop_tabs(loops, alarm_xi=alarm_xi, band_method=band_method, max_tabs=max_loop_tabs, signals=signals)
    tabs += [mismatch_tab(o, i) for o, i in mismatch_pairs]
    if mismatch_pairs:
        tabs.append(_gap_tab())
    if validation_methods:
        tabs.append(validation_tab(validation_methods))
    events = rrb.TextLogView(origin="events", name="event log (flags, skipped windows, errors)")
    main = rrb.Vertical(rrb.Tabs(*tabs, active_tab=_tab_index(tabs, active_tab)), events, row_shares=[5, 1]) if tabs else events
    if timeline is None:
        timeline = "n" if validation_methods and not loops and not mismatch_pairs else PLANT_TIME
    return rrb.Blueprint(
        main, rrb.BlueprintPanel(state="collapsed"), rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline=timeline, play_state="following"), auto_views=False,
    )


# --------------------------------------------------------------------------- summary data
@dataclass(frozen=True)
class LoopRankResult:
    """One row of the plant ranking (worst ξ first); NaN where a window gave no value."""

    rank: int
    loop: str
    xi: float
    ci_low: float
    ci_high: float
    eta: float
    settling: float
    order: int | None
    stationary: bool | None
    status: str
    diagnosis: str = "–"


def _f(x: Any) -> float:
    try:
        return float(x)
    except (TypeError, ValueError):
        return math.nan


def _status(rec: Mapping[str, Any], alarm_xi: float | None) -> str:
    """The loop's :func:`~cpa_stream.assess.verdict.verdict`, with the first flag when it was not assessed."""
    v = verdict(rec, xi_alarm=XI_ALARM if alarm_xi is None else alarm_xi)
    flags = rec.get("flags") or []
    return f"{v}: {flags[0]}" if v == "not assessed" and flags else v


def rank_loops(latest: Mapping[str, Mapping[str, Any] | None], *, alarm_xi: float | None = None,
               band_method: str | None = None) -> list[LoopRankResult]:
    """Loops ordered worst first: highest ξ, ties by name; loops without a ξ last.

    ``latest`` maps each loop to its latest window record (or ``None``); ``diagnosis`` is the
    first recommendation of that window's diagnosis.

    Examples
    --------
    >>> wins = {"A": {"harris": {"xi": 1.2}}, "B": {"harris": {"xi": 3.0}}, "C": None}
    >>> [(r.rank, r.loop) for r in rank_loops(wins)]
    [(1, 'B'), (2, 'A'), (3, 'C')]
    """
    rows = []
    for loop, w in latest.items():
        w = w or {}
        h, st = w.get("harris") or {}, w.get("settling_time") or {}
        lo, hi = band(h, band_method)           # the record's recommended interval unless one is named
        xi = _f(h.get("xi"))
        stat = w.get("stationary")
        rows.append((loop, xi, _f(lo), _f(hi), _f(h.get("eta")), _f(st.get("value")), w.get("order"),
                     None if stat is None else bool(stat), _status(w, alarm_xi),
                     (w.get("diagnosis") or {}).get("primary") or "–"))
    rows.sort(key=lambda r: (math.isnan(r[1]), -r[1] if not math.isnan(r[1]) else 0.0, r[0]))
    return [LoopRankResult(k + 1, *r) for k, r in enumerate(rows)]


def _cell(x: float, fmt: str) -> str:
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, fmt)


def ranking_markdown(ranked: Sequence[LoopRankResult], *, alarm_xi: float | None = None, band_method: str | None = None,
                     max_rows: int = 1000) -> str:
    """The ranking as a Markdown table (what the summary tab shows)."""
    alarm = f"alarm threshold ξ = {alarm_xi:g}; " if alarm_xi is not None else ""
    n_alarm = sum(1 for r in ranked if alarm_xi is not None and not math.isnan(r.xi) and r.xi > alarm_xi)
    head = [f"**{len(ranked)} loops**, worst Harris index first. {alarm}"
            f"{n_alarm} above alarm. ξ = 1 is minimum variance; η = 1/ξ. "
            f"Interval: 95% {band_method or 'as each record recommends'}.", "",
            "| # | loop | ξ | 95% interval | η | τ_s [samples] | order | stationary | status | diagnosis |",
            "|---:|:---|---:|:---|---:|---:|---:|:---|:---|:---|"]
    body = [f"| {r.rank} | {r.loop} | {_cell(r.xi, '.3g')} | [{_cell(r.ci_low, '.3g')}, {_cell(r.ci_high, '.3g')}] | "
            f"{_cell(r.eta, '.2f')} | {_cell(r.settling, '.0f')} | {r.order if r.order is not None else '–'} | "
            f"{'–' if r.stationary is None else ('yes' if r.stationary else 'no')} | {r.status} | {r.diagnosis} |"
            for r in ranked[:max_rows]]
    tail = ["", f"… and {len(ranked) - max_rows} more loops (see `cpa-stream inspect`)."] if len(ranked) > max_rows else []
    return "\n".join(head + body + tail)


def log_summary(rec: rr.RecordingStream, latest: Mapping[str, Mapping[str, Any] | None], *,
                alarm_xi: float | None = None, band_method: str | None = None, window: int | None = None,
                plant_time_s: float | None = None, wall_time_ns: int | None = None, max_rows: int = 1000,
                max_bars: int = 20, areas: Mapping[str, Sequence[str]] | None = None,
                recording: str = "REC.rrd") -> list[LoopRankResult]:
    """Write the plant summary (``summary/…``) for the latest window of every loop; returns the ranking.

    Call it after each round of windows (live) or once at the end (batch); with
    ``window``/``plant_time_s`` the ranking is scrubbable on those timelines. The
    ``max_bars`` worst loops get one bar each, ``summary/xi_ranked/<loop>`` at its rank (the
    ranking table names the loop; the view has no legend, where Rerun would print entity
    paths), coloured by verdict, over a pink bar up to the alarm level. With ``areas`` the per-area table
    (:func:`recorders.areas.area_markdown`, naming ``recording`` in its hint) goes to ``summary/areas``.
    """
    set_times(rec, window=window, plant_time_s=plant_time_s, wall_time_ns=wall_time_ns)
    ranked = rank_loops(latest, alarm_xi=alarm_xi, band_method=band_method)
    rec.log(SUMMARY["ranking"], rr.TextDocument(ranking_markdown(ranked, alarm_xi=alarm_xi, band_method=band_method,
                                                                 max_rows=max_rows), media_type="text/markdown"))
    if areas is not None:
        rec.log(SUMMARY["areas"], rr.TextDocument(area_markdown(ranked, areas, alarm_xi=alarm_xi, recording=recording),
                                                  media_type="text/markdown"))
    assessed = [r for r in ranked if not math.isnan(r.xi)]
    xis = np.array([r.xi for r in assessed], dtype=float)
    rec.log(SUMMARY["xi_ranked"], rr.Clear(recursive=True))   # a loop that left the top bars loses its bar
    top = assessed[:max_bars]
    if top and alarm_xi is not None:
        ranks = np.arange(1, len(top) + 1, dtype=float)
        rec.log(f"{SUMMARY['xi_ranked']}/alarm", bars(np.full(len(top), float(alarm_xi)), ranks,
                                                      (*PALETTE["alarm"], 70), 1.0))
    for r in top:
        rec.log(f"{SUMMARY['xi_ranked']}/{rr.escape_entity_path_part(r.loop)}",
                bars([r.xi], [float(r.rank)], VERDICT_COLOURS.get(r.status, PALETTE["sp"]), 0.6))
    rec.log(SUMMARY["assessed"], rr.Scalars([float(xis.size)]))
    if alarm_xi is not None:
        rec.log(SUMMARY["above_alarm"], rr.Scalars([float(np.count_nonzero(xis > alarm_xi))]))
    return ranked


def log_xcorr_envelope(rec: rr.RecordingStream, loop: str, eps: str, dither: str, r: np.ndarray, band: float,
                       *, index: int | None = None, plant_time_s: float | None = None,
                       wall_time_ns: int | None = None) -> None:
    """ε–dither correlations r(k) drawn over their ±band as grey bars: a blue bar past the grey is significant.

    Writes ``loops/<loop>/xcorr/<eps>__<dither>/band_high`` and ``…/band_low``
    (BarCharts of ±band on the same lags) next to the sink's correlation bars,
    and re-logs the correlation with lag abscissa and a narrower bar.
    """
    set_times(rec, window=index, plant_time_s=plant_time_s, wall_time_ns=wall_time_ns)
    r = np.asarray(r, dtype=float)
    lags = np.arange(r.size, dtype=float)
    path = f"loops/{loop}/xcorr/{eps}__{dither}"
    for name, sign in (("band_high", 1.0), ("band_low", -1.0)):
        rec.log(f"{path}/{name}", bars(np.full(r.size, sign * float(band)), lags, PALETTE["xcorr_band"], 0.9))
    rec.log(path, bars(r, lags, PALETTE["xcorr"], 0.5))


def bars(values, centres, color, width: float) -> rr.BarChart:
    """Bars of ``width`` centred on ``centres`` (Rerun draws a bar from its abscissa to abscissa + width)."""
    centres = np.asarray(centres, dtype=float)
    return rr.BarChart(np.asarray(values, dtype=float), abscissa=centres - width / 2, color=color,
                       widths=np.full(centres.size, float(width)))
