"""The panel coverage study: every interval method on every panel loop and window length.

For each loop of :mod:`.panel` and each ``N``, ``mc`` windows are generated in one
vectorised call and each is assessed twice from its own data:

* the default route, :func:`cpa_stream.assess.bootstrap.residual_bootstrap` (AR, order by
  AIC re-selected on every replicate; ``model = "auto"`` chooses AR or ARMA per window,
  :mod:`cpa_stream.models.model_class`), with every same-replicate interval method
  of ``methods`` (``bca`` gets its acceleration from the window's lag products);
* optionally Kilian's bias-corrected bootstrap-after-bootstrap
  (:func:`cpa_stream.assess.bias_corrected.kilian_bootstrap`), whose intervals are named
  ``kilian_<method>``.

Per (loop, N, statistic, method) the study reports coverage of the true value
with its Monte Carlo error, the misses below (interval wholly below the truth)
and above, mean width, and the cost per window of the route that produced it.
:func:`recommend` picks the default from the whole table.

Seeds: windows of loop ``L`` and length ``N`` come from
``SeedSequence([seed, crc32(L), N, 0])``, window ``k``'s bootstrap from
``[seed, crc32(L), N, 1, k]`` and its Kilian bootstrap from ``[…, 2, k]``, so
results do not depend on chunking, on which loops a run covers, on the order, or on
``mc`` (window ``k`` is the same in every study with ``mc > k``) — nor on where the
chunks ran: ``task_map`` (:mod:`cpa_stream.tasks`; a Dask cluster with
:mod:`cpa_stream.stream.dask_runner`) gets one task per chunk keyed
``(loop, N, start, stop)``, and the records are filed under that key.

Examples
--------
>>> cfg = PanelStudyConfig(loops=("pi-integrated",), n_values=(200,), mc=3, reps=39, kilian_methods=())
>>> doc = panel_study(cfg)
>>> sorted(doc["recommended"]), doc["cells"][0]["loop"]
(['settling_time', 'xi'], 'pi-integrated')
"""
from __future__ import annotations

import math
import time
import zlib
from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np

from cpa_stream.assess.assessment import summarise_bootstrap, window_acceleration
from cpa_stream.assess.bias_corrected import kilian_bootstrap
from cpa_stream.assess.bootstrap import AssessmentConfig, residual_bootstrap
from cpa_stream.checks import check_choice
from cpa_stream.errors import CpaError, InvalidParameterError
from cpa_stream.assess.intervals import NESTED_METHODS, check_methods
from cpa_stream.tasks import KeyedResults, TaskMap, serial_map
from cpa_stream.validation.panel import (
    PANEL_NAMES,
    get_loop,
    panel_truth,
    panel_windows,
)

__all__ = ["PanelStudyConfig", "PanelStore", "panel_study", "assess_panel_window", "summarise_cells", "recommend",
           "cell_tolerance", "model_class_gap", "MODEL_CLASS_GAP", "study_windows", "bootstrap_seed", "class_counts"]

_STATS = ("xi", "settling_time")
_NAN2 = [None, None]


@dataclass(frozen=True)
class PanelStudyConfig:
    """What a panel study runs (``loops`` and ``n_values`` do not change any window's result)."""

    loops: tuple[str, ...] = PANEL_NAMES
    n_values: tuple[int, ...] = (200, 500, 1000, 2000)
    mc: int = 200
    reps: int = 499
    methods: tuple[str, ...] = ("percentile", "bc_percentile", "basic", "basic_log", "bca")
    kilian_methods: tuple[str, ...] = ("percentile", "basic_log")
    max_order: int = 20
    level: float = 0.95
    seed: int = 0
    model: str = "ar"

    def __post_init__(self) -> None:
        check_choice(self.model, "model", ("ar", "arma", "auto"))
        if self.model != "ar" and self.kilian_methods:
            raise InvalidParameterError(f"kilian_methods: Kilian's bootstrap is AR-only, got model={self.model!r} "
                                        f"with kilian_methods={list(self.kilian_methods)}; pass kilian_methods=()")
        for name in self.loops:
            get_loop(name)
        if len(set(self.loops)) != len(self.loops):
            raise InvalidParameterError(f"loops: expected distinct panel loops, got {list(self.loops)}")
        for m in self.methods + self.kilian_methods:
            if m in NESTED_METHODS:
                raise InvalidParameterError(f"methods: {m!r} needs a nested bootstrap, which the panel study does "
                                            "not run; use validate coverage for it")
        object.__setattr__(self, "methods", check_methods(self.methods))
        object.__setattr__(self, "kilian_methods", tuple(check_methods(self.kilian_methods)) if self.kilian_methods else ())
        if self.mc < 2 or any(int(n) < 50 for n in self.n_values):
            raise InvalidParameterError(f"mc, n_values: expected mc >= 2 and every N >= 50, got mc={self.mc}, "
                                        f"n_values={list(self.n_values)}")
        self.assessment()  # validates reps and level

    def assessment(self) -> AssessmentConfig:
        return AssessmentConfig(reps=self.reps, order="aic", max_order=self.max_order, level=self.level,
                                methods=self.methods, model=self.model)

    def identity(self) -> dict:
        """The settings every stored window depends on (a chunk directory is keyed by them).

        ``mc`` is not one of them: window ``k`` is row ``k`` of a row-major draw, the
        same for every ``mc > k``, so a larger ``mc`` extends a finished study. ``model`` is
        named only when it is not ``"ar"``, so chunk directories of AR-route studies stay resumable.
        """
        out = {"study": "panel", "reps": self.reps, "methods": list(self.methods),
               "kilian_methods": list(self.kilian_methods), "max_order": self.max_order, "level": self.level,
               "seed": self.seed}
        return out if self.model == "ar" else {**out, "model": self.model}

    def to_dict(self) -> dict:
        return {**self.identity(), "loops": list(self.loops), "n_values": [int(n) for n in self.n_values]}


class PanelStore(Protocol):
    """Finished chunks of window records (plain dicts) between runs."""

    def load(self, loop: str, n: int, start: int, stop: int) -> list[dict] | None: ...

    def save(self, loop: str, n: int, start: int, stop: int, records: list[dict]) -> None: ...


def _key(loop: str) -> int:
    return zlib.crc32(loop.encode("utf-8"))


def study_windows(loop: str, n: int, mc: int, seed: int) -> np.ndarray:
    """The ``(mc, n)`` windows of ``loop`` every panel study uses (seed ``[seed, crc32(loop), n, 0]``)."""
    return panel_windows(get_loop(loop), int(n), int(mc), np.random.SeedSequence([seed, _key(loop), int(n), 0]))


def bootstrap_seed(loop: str, n: int, index: int, seed: int) -> np.random.SeedSequence:
    """The seed of window ``index``'s default-route bootstrap (``[seed, crc32(loop), n, 1, index]``)."""
    return np.random.SeedSequence([seed, _key(loop), int(n), 1, int(index)])


def class_counts(models) -> dict[str, int]:
    """Windows per model class from window records' ``model`` names (``"ar(3)"``, ``"arma(5,5)"``, ``""`` failed)."""
    names = list(models)
    arma = sum(1 for m in names if m.startswith("arma("))
    ar = sum(1 for m in names if m.startswith("ar("))
    return {"ar": ar, "arma": arma, "failed": len(names) - ar - arma, "windows": len(names)}


def _pair(ci) -> list:
    lo, hi = float(ci[0]), float(ci[1])
    return [lo if math.isfinite(lo) else None, hi if math.isfinite(hi) else None]


def assess_panel_window(y: np.ndarray, index: int, *, loop: str, n: int, config: PanelStudyConfig,
                        delay_samples: int) -> dict:
    """One window: default-route and (optionally) Kilian intervals of ξ and τ_s, with their costs."""
    acfg = config.assessment()
    rec: dict = {"index": int(index), "order": -1, "model": "", "error": "", "estimate": {s: None for s in _STATS},
                 "ci": {s: {} for s in _STATS}, "cost_s": {}}
    t0 = time.perf_counter()
    try:
        res = residual_bootstrap(y, delay_samples=delay_samples, config=acfg,
                                 seed=bootstrap_seed(loop, n, index, config.seed))
        est = summarise_bootstrap(res, acfg, window_acceleration(y, res, acfg, delay_samples))
        rec["order"] = int(res.order)
        rec["model"] = res.model
        for s in _STATS:
            v = est[s].value
            rec["estimate"][s] = float(v) if math.isfinite(v) else None
            rec["ci"][s].update({m: _pair(est[s].ci[m]) for m in acfg.methods})
    except (CpaError, ArithmeticError, np.linalg.LinAlgError) as exc:
        rec["error"] = f"{type(exc).__name__}: {exc}"
        for s in _STATS:
            rec["ci"][s].update({m: _NAN2 for m in acfg.methods})
    rec["cost_s"]["default"] = time.perf_counter() - t0
    if config.kilian_methods:
        t0 = time.perf_counter()
        kcfg = replace(acfg, methods=config.kilian_methods)
        try:
            kres = kilian_bootstrap(y, delay_samples=delay_samples, config=kcfg,
                                    seed=np.random.SeedSequence([config.seed, _key(loop), int(n), 2, int(index)]))
            kest = summarise_bootstrap(kres, kcfg)
            for s in _STATS:
                rec["ci"][s].update({f"kilian_{m}": _pair(kest[s].ci[m]) for m in kcfg.methods})
        except (CpaError, ArithmeticError, np.linalg.LinAlgError):
            for s in _STATS:
                rec["ci"][s].update({f"kilian_{m}": _NAN2 for m in kcfg.methods})
        rec["cost_s"]["kilian"] = time.perf_counter() - t0
    return rec


def cell_tolerance(n: int) -> float:
    """Allowed |coverage − 95 %| of a cell: 1.5 points at N ≥ 500, 2.5 below (issue 15's target)."""
    return 0.015 if n >= 500 else 0.025


def _cell(records: list[dict], stat: str, method: str, target: float) -> dict:
    lo = np.array([np.nan if r["ci"][stat][method][0] is None else r["ci"][stat][method][0] for r in records])
    hi = np.array([np.nan if r["ci"][stat][method][1] is None else r["ci"][stat][method][1] for r in records])
    ok = np.isfinite(lo) & np.isfinite(hi)
    m = int(ok.sum())
    route = "kilian" if method.startswith("kilian_") else "default"
    cost = float(np.mean([r["cost_s"].get(route, np.nan) for r in records]))
    if not m:
        return {"coverage": None, "mc_se": None, "miss_below": None, "miss_above": None, "mean_width": None,
                "windows": 0, "n_failed": len(records), "cost_ms": 1e3 * cost}
    below = float(np.mean(hi[ok] < target))
    above = float(np.mean(lo[ok] > target))
    cov = 1.0 - below - above
    return {"coverage": cov, "mc_se": math.sqrt(cov * (1 - cov) / m), "miss_below": below, "miss_above": above,
            "mean_width": float(np.mean(hi[ok] - lo[ok])), "windows": m, "n_failed": len(records) - m,
            "cost_ms": 1e3 * cost}


def summarise_cells(loop: str, n: int, records: list[dict], truth) -> list[dict]:
    """One row per (statistic, method): the cell of the panel table."""
    rows = []
    targets = {"xi": truth.xi, "settling_time": float(truth.settling_time)}
    for stat in _STATS:
        for method in records[0]["ci"][stat]:
            rows.append({"loop": loop, "N": int(n), "statistic": stat, "method": method,
                         **_cell(records, stat, method, targets[stat])})
    return rows


#: a loop whose AR(max_order) pseudo-true ξ misses the truth by more than this fraction of ``ξ − 1``
#: fails on the AR route whatever the interval (the model class): it is reported, not used to choose
MODEL_CLASS_GAP = 0.10


def model_class_gap(truth) -> float:
    """``|ξ_AR(p_max) − ξ| / (ξ − 1)``: how far the AR route's limit is from the truth."""
    p_max = max(truth.pseudo_true_xi)
    return abs(truth.pseudo_true_xi[p_max] - truth.xi) / max(truth.xi - 1.0, 1e-12)


def recommend(cells: list[dict], level: float = 0.95, exclude: tuple[str, ...] = ()) -> dict[str, dict]:
    """The default interval per statistic, chosen from the whole table (loops in ``exclude`` left out).

    ``method`` is the best of the default route's methods (same replicates, no
    second bootstrap: the default must stay within its cost); ``best_any_route``
    the best of all, Kilian's included.

    Ranked by, in turn: the worst shortfall of any cell below ``level −``
    :func:`cell_tolerance` (an interval must not under-cover anywhere); the mean
    ``|coverage − level|`` (ξ) or mean width (τ_s, whose whole-sample intervals are
    conservative by construction); the cost per window. Also reported: the cells on
    target (ξ: within tolerance and both misses within 2.5 ± 1.5 %; τ_s: coverage ≥
    ``level −`` tolerance).
    """
    out = {}
    half = (1 - level) / 2
    for stat in _STATS:
        by_m: dict[str, list[dict]] = {}
        for c in cells:
            if c["statistic"] == stat and c["loop"] not in exclude:
                by_m.setdefault(c["method"], []).append(c)
        scores = []
        for m, rows in by_m.items():
            covs = [(r, r["coverage"]) for r in rows]
            short = max((level - cell_tolerance(r["N"]) - (0.0 if c is None else c) for r, c in covs), default=1.0)
            good = sum(c is not None and (abs(c - level) <= cell_tolerance(r["N"]) and
                                          all(abs(r[k] - half) <= 0.015 for k in ("miss_below", "miss_above"))
                                          if stat == "xi" else c >= level - cell_tolerance(r["N"])) for r, c in covs)
            spread = (float(np.mean([abs(c - level) for _, c in covs if c is not None])) if stat == "xi"
                      else float(np.mean([r["mean_width"] for r, c in covs if c is not None])))
            cost = float(np.mean([r["cost_ms"] for r in rows]))
            scores.append(((round(max(short, 0.0), 3), round(spread, 4), cost), m, good, len(rows), max(short, 0.0)))
        scores.sort()
        pack = lambda sc: {"method": sc[1], "cells_on_target": int(sc[2]), "cells": int(sc[3]),  # noqa: E731
                           "worst_shortfall": float(sc[4])}
        default = [sc for sc in scores if not sc[1].startswith("kilian_")]
        if default:
            out[stat] = {**pack(default[0]), "excluded_loops": list(exclude),
                         "best_any_route": pack(scores[0])}
    return out


def _assess_panel_chunk(y: np.ndarray, start: int, loop: str, n: int, config: PanelStudyConfig,
                        delay_samples: int) -> list[dict]:
    """The records of windows ``start …`` of one (loop, N) cell (one task)."""
    return [assess_panel_window(y[k], start + k, loop=loop, n=n, config=config, delay_samples=delay_samples)
            for k in range(y.shape[0])]


def panel_study(config: PanelStudyConfig, *, chunk_size: int = 50, store: PanelStore | None = None,
                progress=None, task_map: TaskMap | None = None) -> dict:
    """Run (or resume) the panel study; returns the ``validate panel`` JSON document.

    ``progress(iterable, total, label)`` wraps the finished chunks as they arrive; ``task_map`` runs the
    chunks (default :func:`~cpa_stream.tasks.serial_map`: here, in order); finished chunks are saved to
    ``store`` here, as they arrive.
    """
    t_all = time.perf_counter()
    truths, cells, exclude, classes = {}, [], [], []
    loops = {name: get_loop(name) for name in config.loops}
    for loop_name, loop in loops.items():
        truth = panel_truth(loop, max_order=config.max_order)
        gap = model_class_gap(truth)
        truths[loop_name] = (truth, {"xi": truth.xi, "settling_time": truth.settling_time,
                                     "delay_samples": loop.delay_samples, "innovations": loop.innovations,
                                     "model_class_gap": gap})
        if gap > MODEL_CLASS_GAP and config.model == "ar":  # the ARMA route can represent such a loop
            exclude.append(loop_name)
    keys = [(name, int(n), lo, min(config.mc, lo + chunk_size)) for name in config.loops for n in config.n_values
            for lo in range(0, config.mc, chunk_size)]
    filed = KeyedResults(keys)
    todo = filed.resume(store.load if store is not None else None)

    def tasks():  # a cell's windows simulated when its first chunk is handed out
        for name in config.loops:
            for n in config.n_values:
                mine = [k for k in todo if k[:2] == (name, int(n))]
                if mine:
                    y = study_windows(name, int(n), config.mc, config.seed)
                    yield from ((k, (y[k[2]:k[3]], k[2], name, int(n), config, loops[name].delay_samples))
                                for k in mine)

    finished = (task_map or serial_map)(_assess_panel_chunk, tasks())
    if progress is not None:
        finished = progress(finished, len(todo), f"panel ({len(config.loops)} loops × {len(config.n_values)} N)")
    for key, chunk in finished:
        if filed.add(key, chunk) and store is not None:
            store.save(*key, chunk)
    records = filed.complete()
    for name in config.loops:
        for n in config.n_values:
            rows = [r for k in keys if k[:2] == (name, int(n)) for r in records[k]]
            cells.extend(summarise_cells(name, int(n), rows, truths[name][0]))
            if all("model" in r for r in rows):  # chunks stored before records named their class do not count
                classes.append({"loop": name, "N": int(n), **class_counts(r["model"] for r in rows)})
    return {"config": config.to_dict(), "truth": {k: v[1] for k, v in truths.items()}, "cells": cells,
            "model_class": classes,
            "recommended": recommend(cells, config.level, tuple(exclude)), "elapsed_s": time.perf_counter() - t_all}
