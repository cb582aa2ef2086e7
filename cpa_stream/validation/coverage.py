"""The Monte Carlo coverage study (thesis Tables 2-1..2-3, Figure 2-7; docs/methods.md#monte-carlo-validation).

For every window length ``N`` the scenario is simulated ``mc`` times in one
vectorised call, each window is assessed by :func:`.windows.assess_mc_window`
(its bootstrap batched over the B replicates), and the windows are summarised:
the *true* sampling distribution of ``ξ̂`` and ``τ̂_s`` over the windows, and for
every interval method its actual coverage of the true value (with the Monte
Carlo error), mean width, and mean bias / se estimates against the truth.

The AR route is biased on the Harris example (docs/methods.md#worked-example): AR(p) intervals are
centred on the AR(p) *projection*, not on the truth. Each AR-route method
therefore also reports ``coverage_pseudo_true``: coverage of the pseudo-true
ξ of the order each window selected (:mod:`.truth`).

Reproducibility and chunking
----------------------------
The windows of length ``N`` come from ``SeedSequence([seed, N, 0])``; window
``k``'s bootstrap from ``SeedSequence([seed, N, 1, k])``. A window's result
therefore does not depend on how the study is chunked, so a
:class:`ChunkStore` (supplied by the caller — the core does no I/O) can hold
finished chunks and a rerun continues where a previous one stopped, and the
chunks can run anywhere: ``task_map`` (:mod:`cpa_stream.tasks`; a Dask cluster
with :mod:`cpa_stream.stream.dask_runner`) gets one task per chunk, keyed
``(N, start, stop)``, and the records are filed under that key, so the document
equals the serial run's whatever ran the chunks (timings aside).

Examples
--------
>>> from cpa_stream.assess.bootstrap import AssessmentConfig
>>> cfg = CoverageStudyConfig(n_values=(200,), mc=4, assessment=AssessmentConfig(reps=39, order=4), seed=1)
>>> res = coverage_study(cfg)
>>> res.by_n[200].truth.n, sorted(res.by_n[200].methods)[:2]
(4, ['basic_log', 'bc_normal'])
"""
from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from cpa_stream.assess.bootstrap import AssessmentConfig
from cpa_stream.assess.intervals import recommended_method
from cpa_stream.errors import InvalidParameterError
from cpa_stream.sim import get_scenario
from cpa_stream.tasks import KeyedResults, TaskMap, serial_map
from cpa_stream.validation.aggregate import MethodCoverage, SamplingDistribution, method_coverage, sampling_distribution
from cpa_stream.validation.panel import get_loop, is_panel_loop, panel_truth, panel_windows
from cpa_stream.validation.truth import ScenarioTruth, scenario_truth
from cpa_stream.validation.windows import ANALYTIC_METHODS, WindowRecord, assess_mc_window

__all__ = ["CoverageStudyConfig", "CoverageAtN", "CoverageStudyResult", "ChunkStore", "coverage_study",
           "simulate_windows", "summarise_windows"]

Progress = Callable[[Iterable, int, str], Iterable]


def _ints(name: str, values, low: int) -> tuple[int, ...]:
    vals = tuple(values)
    if not vals or any(isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < low for v in vals):
        raise InvalidParameterError(f"{name}: expected a non-empty sequence of integers >= {low}, got {values!r}")
    return tuple(int(v) for v in vals)


@dataclass(frozen=True)
class CoverageStudyConfig:
    """What a coverage study runs.

    Attributes
    ----------
    scenario : str
        A :func:`cpa_stream.sim.get_scenario` name with an exact truth (:mod:`.truth`).
    n_values : tuple of int
        Window lengths ``N``.
    mc : int
        Monte Carlo windows per ``N`` (``M``).
    assessment : AssessmentConfig
        Bootstrap settings: ``reps`` (B), model, order, interval methods.
    analytic : tuple of str
        Analytic comparators run on every window (:data:`.windows.ANALYTIC_METHODS`,
        except ``"profile_likelihood"``, which ``profile_windows`` controls).
    profile_windows : int
        Run the profile likelihood (≈ 0.5–1 s per window) on the first this many
        windows of every ``N`` only.
    b_grid : tuple of int
        Replicate counts ``B' ≤ B`` for coverage vs B (Figure 2-7 shape).
    seed : int
    """

    scenario: str = "harris-example"
    n_values: tuple[int, ...] = (50, 100, 200, 500, 1000)
    mc: int = 400
    assessment: AssessmentConfig = field(default_factory=lambda: AssessmentConfig(reps=499))
    analytic: tuple[str, ...] = ("normal_method", "delta")
    profile_windows: int = 0
    b_grid: tuple[int, ...] = ()
    seed: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "n_values", _ints("n_values", self.n_values, 20))
        _ints("mc", (self.mc,), 2)
        _ints("profile_windows", (self.profile_windows,), 0)
        _ints("seed", (self.seed,), 0)
        if not isinstance(self.assessment, AssessmentConfig):
            raise InvalidParameterError(f"assessment: expected an AssessmentConfig, got {type(self.assessment).__name__}")
        bad = [m for m in self.analytic if m not in ANALYTIC_METHODS or m == "profile_likelihood"]
        if bad:
            raise InvalidParameterError(f"analytic: expected some of ['normal_method', 'delta'] (the profile likelihood "
                                        f"is set by profile_windows), got {bad}")
        object.__setattr__(self, "analytic", tuple(self.analytic))
        if self.assessment.model != "ar" and (set(self.analytic) - {"normal_method"} or self.profile_windows):
            raise InvalidParameterError(
                f"analytic: the ARMA route has only the normal method (delta and profile likelihood are AR-only, "
                f"and model='auto' may choose ARMA), "
                f"got analytic={list(self.analytic)}, profile_windows={self.profile_windows}"
            )
        if self.b_grid:
            grid = _ints("b_grid", self.b_grid, 2)
            if max(grid) > self.assessment.reps:
                raise InvalidParameterError(f"b_grid: every B' must be <= reps ({self.assessment.reps}), got {list(grid)}")
            object.__setattr__(self, "b_grid", grid)

    def to_dict(self) -> dict:
        a = self.assessment
        return {"scenario": self.scenario, "n_values": list(self.n_values), "mc": self.mc, "seed": self.seed,
                "reps": a.reps, "model": a.model, "order": a.order, "max_order": a.max_order,
                "arma_order": list(a.arma_order), "reselect_order": a.reselect_order, "draw": a.draw,
                "level": a.level, "methods": list(a.methods), "nested_reps": a.nested_reps,
                "analytic": list(self.analytic), "profile_windows": self.profile_windows, "b_grid": list(self.b_grid)}


@dataclass(frozen=True)
class CoverageAtN:
    """The study's results at one window length.

    Attributes
    ----------
    n : int
    truth, settling_truth : SamplingDistribution
        Monte Carlo distribution of ``ξ̂`` and ``τ̂_s``.
    methods, settling_methods : dict[str, MethodCoverage]
        Per interval method, for ``ξ`` (bootstrap and analytic) and ``τ_s`` (bootstrap).
    by_b : dict[int, dict[str, MethodCoverage]]
        ``ξ`` coverage per ``B'`` of the grid.
    order_histogram : dict[int, int]
        Orders the windows' fits used.
    n_failed_windows : int
        Windows whose own fit failed (every method counts them as failed).
    elapsed_s : float
        Compute seconds spent on this ``N`` in this run: its simulation plus its chunks' assessments, wherever
        they ran (chunks loaded from a store cost 0).
    """

    n: int
    truth: SamplingDistribution
    methods: dict[str, MethodCoverage]
    settling_truth: SamplingDistribution
    settling_methods: dict[str, MethodCoverage]
    by_b: dict[int, dict[str, MethodCoverage]]
    order_histogram: dict[int, int]
    n_failed_windows: int
    elapsed_s: float

    def to_dict(self) -> dict:
        return {
            "truth": self.truth.to_dict(), "methods": {m: c.to_dict() for m, c in self.methods.items()},
            "settling_time": {"truth": self.settling_truth.to_dict(),
                              "methods": {m: c.to_dict() for m, c in self.settling_methods.items()}},
            "by_b": {str(b): {m: c.to_dict() for m, c in d.items()} for b, d in self.by_b.items()},
            "order_histogram": {str(k): v for k, v in sorted(self.order_histogram.items())},
            "n_failed_windows": self.n_failed_windows, "elapsed_s": self.elapsed_s,
        }


@dataclass(frozen=True)
class CoverageStudyResult:
    """A whole study; ``to_dict()`` is the coverage document (docs/formats.md#coverage-document)."""

    config: CoverageStudyConfig
    truth: ScenarioTruth
    by_n: dict[int, CoverageAtN]
    elapsed_s: float

    def to_dict(self) -> dict:
        t = self.truth
        return {
            "scenario": self.config.scenario,
            "true": {"xi": t.xi, "settling_time": t.settling_time,
                     "pseudo_true_xi": {str(p): v for p, v in t.pseudo_true_xi.items()}},
            "config": self.config.to_dict(),
            "by_n": {str(n): r.to_dict() for n, r in self.by_n.items()},
            "recommended": {s: recommended_method(dict.fromkeys(self.config.assessment.methods), s)
                            for s in ("xi", "settling_time")},
            "elapsed_s": self.elapsed_s,
        }


class ChunkStore(Protocol):
    """Where finished chunks live between runs (the CLI's is a directory of JSON files)."""

    def load(self, n: int, start: int, stop: int) -> list[WindowRecord] | None: ...

    def save(self, n: int, start: int, stop: int, records: list[WindowRecord]) -> None: ...


def simulate_windows(scenario: str, n: int, mc: int, seed: int) -> np.ndarray:
    """The ``(mc, n)`` block of windows of length ``n`` (one vectorised simulation)."""
    if is_panel_loop(scenario):
        return panel_windows(get_loop(scenario), int(n), int(mc), np.random.SeedSequence([seed, int(n), 0]))
    sim = get_scenario(scenario).simulate(int(n), reps=int(mc), seed=np.random.SeedSequence([seed, int(n), 0]))
    return sim.y[:, 0, :]


def _pseudo_targets(records: list[WindowRecord], truth: ScenarioTruth, config: AssessmentConfig):
    if config.model != "ar":
        return None, None
    xi = np.array([truth.pseudo_true_xi.get(r.order, np.nan) for r in records])
    tau = np.array([truth.pseudo_true_settling_time.get(r.order, -1) for r in records], dtype=float)
    tau[tau < 0] = np.nan
    return xi, tau


def _coverages(records, stat: str, methods, target, pseudo, use_estimates: bool) -> dict[str, MethodCoverage]:
    out = {}
    bias = np.array([r.bias[stat] for r in records])
    se = np.array([r.se[stat] for r in records])
    for m in methods:
        lo = np.array([r.ci[stat][m][0] for r in records])
        hi = np.array([r.ci[stat][m][1] for r in records])
        analytic = m in ANALYTIC_METHODS
        m_se = np.array([r.analytic_se.get(m, np.nan) for r in records]) if analytic else se
        out[m] = method_coverage(lo, hi, target, bias=None if analytic or not use_estimates else bias,
                                 se=m_se if use_estimates else None, pseudo_target=pseudo)
    return out


def summarise_windows(records: list[WindowRecord], truth: ScenarioTruth, config: CoverageStudyConfig,
                      n: int, elapsed_s: float = 0.0) -> CoverageAtN:
    """Aggregate the window records of one ``N`` (pure; see :mod:`.aggregate` for conventions)."""
    records = sorted(records, key=lambda r: r.index)
    xi_hat = np.array([r.estimate["xi"] for r in records])
    tau_hat = np.array([r.estimate["settling_time"] for r in records])
    p_xi, p_tau = _pseudo_targets(records, truth, config.assessment)
    boot = config.assessment.methods
    methods = _coverages(records, "xi", boot + config.analytic, truth.xi, p_xi, True)
    prof = [r for r in records if "profile_likelihood" in r.ci["xi"]]
    if prof:
        px = None if p_xi is None else np.array([truth.pseudo_true_xi.get(r.order, np.nan) for r in prof])
        methods.update(_coverages(prof, "xi", ("profile_likelihood",), truth.xi, px, False))
    by_b = {}
    for b in config.b_grid:
        lo = {m: np.array([r.ci_by_b.get(b, {}).get(m, (np.nan, np.nan))[0] for r in records]) for m in boot}
        hi = {m: np.array([r.ci_by_b.get(b, {}).get(m, (np.nan, np.nan))[1] for r in records]) for m in boot}
        by_b[b] = {m: method_coverage(lo[m], hi[m], truth.xi, pseudo_target=p_xi) for m in boot}
    return CoverageAtN(
        n=int(n), truth=sampling_distribution(xi_hat, truth.xi, strict=False), methods=methods,
        settling_truth=sampling_distribution(tau_hat, truth.settling_time, strict=False),
        settling_methods=_coverages(records, "settling_time", boot, float(truth.settling_time), p_tau, True),
        by_b=by_b, order_histogram=dict(Counter(r.order for r in records if r.order >= 0)),
        n_failed_windows=sum(1 for r in records if r.error), elapsed_s=float(elapsed_s),
    )


def _assess_chunk(y: np.ndarray, start: int, config: CoverageStudyConfig, truth: ScenarioTruth,
                  n: int) -> tuple[list[WindowRecord], float]:
    """The records of windows ``start …`` of length ``n`` and the seconds they took (one task)."""
    t0 = time.perf_counter()
    out = []
    for k in range(y.shape[0]):
        idx = start + k
        analytic = config.analytic + (("profile_likelihood",) if idx < config.profile_windows else ())
        out.append(assess_mc_window(
            y[k], idx, delay_samples=truth.delay_samples, config=config.assessment,
            seed=np.random.SeedSequence([config.seed, int(n), 1, idx]), analytic=analytic, b_grid=config.b_grid,
        ))
    return out, time.perf_counter() - t0


def coverage_study(config: CoverageStudyConfig, *, chunk_size: int = 50, store: ChunkStore | None = None,
                   progress: Progress | None = None, task_map: TaskMap | None = None) -> CoverageStudyResult:
    """Run (or resume) the coverage study.

    Parameters
    ----------
    config : CoverageStudyConfig
    chunk_size : int
        Windows per chunk (the unit a :class:`ChunkStore` saves, a resumed run skips and a task runs).
    store : ChunkStore, optional
        Finished chunks are loaded from it instead of recomputed, new ones saved to it (here, as they finish).
    progress : callable, optional
        ``progress(iterable, total, label)`` wrapping the finished chunks as they arrive (e.g.
        :func:`cpa_stream.cli.common.progress`).
    task_map : TaskMap, optional
        Where the chunks run (default :func:`~cpa_stream.tasks.serial_map`: here, in order).
    """
    _ints("chunk_size", (chunk_size,), 1)
    a = config.assessment
    order_max = max(a.max_order, a.order if isinstance(a.order, int) else 1)
    if is_panel_loop(config.scenario):
        truth = panel_truth(get_loop(config.scenario), max_order=order_max, threshold=a.threshold)
    else:
        truth = scenario_truth(get_scenario(config.scenario), max_order=order_max, threshold=a.threshold)
    t_all = time.perf_counter()
    keys = [(int(n), lo, min(config.mc, lo + chunk_size)) for n in config.n_values for lo in range(0, config.mc, chunk_size)]
    filed = KeyedResults(keys)
    todo = filed.resume(store.load if store is not None else None)
    seconds = dict.fromkeys(config.n_values, 0.0)

    def tasks():  # one N's windows simulated when its first chunk is handed out, not all N at once
        for n in config.n_values:
            mine = [k for k in todo if k[0] == n]
            if mine:
                t0 = time.perf_counter()
                y = simulate_windows(config.scenario, n, config.mc, config.seed)
                seconds[n] += time.perf_counter() - t0
                yield from ((k, (y[k[1]:k[2]], k[1], config, truth, n)) for k in mine)

    finished = (task_map or serial_map)(_assess_chunk, tasks())
    if progress is not None:
        finished = progress(finished, len(todo), f"{config.scenario} N={','.join(map(str, config.n_values))}")
    for key, (chunk, took_s) in finished:
        if filed.add(key, chunk):
            seconds[key[0]] += took_s
            if store is not None:
                store.save(*key, chunk)
    records = filed.complete()
    by_n = {n: summarise_windows([r for k in keys if k[0] == n for r in records[k]], truth, config, n, seconds[n])
            for n in config.n_values}
    return CoverageStudyResult(config, truth, by_n, time.perf_counter() - t_all)
