"""Targeted coverage study of the fast double bootstrap on chosen panel cells (docs/validation.md#fast-double-bootstrap).

Why do the undercovering cells undercover, and does calibrating the tail levels by
the fast double bootstrap (``fdb_basic_log``, ``fdb_percentile``) fix them without
breaking the cells that pass? Every window is the panel's own (the seeds of
``cpa_stream.validation.panel_study``: window ``k`` of loop ``L`` at length ``N`` from
``SeedSequence([seed, crc32(L), N, 0])`` row ``k``, its bootstrap from
``[seed, crc32(L), N, 1, k]``), so ``basic_log`` here equals the panel's to the
last digit, and the first-level replicates are the panel's; the second level is
drawn after them from the same generator.

Per window it keeps the intervals and the diagnosis of the root on the log
scale ``g = log(ξ − 1)``: the window's ``ĝ``, the first-level bootstrap bias
``mean(R*)`` with ``R* = g(ξ*) − ĝ`` and its spread, the second-level bias
``mean(R**)`` with ``R** = g(ξ**) − g(ξ*)``, and the AIC order. The report sets
them beside the true root ``ĝ − g(ξ)``.

    # run (resumable; chunks of 50 windows in --chunk-dir; several processes may share it, one --cells each)
    OPENBLAS_NUM_THREADS=1 PYTHONPATH=. python benchmarks/fdb_study.py run --cells sluggish:200,sluggish:500 \\
        --mc 500 --reps 499 --seed 1 --chunk-dir runs/fdb
    # the tables of docs/validation.md
    PYTHONPATH=. python benchmarks/fdb_study.py report --chunk-dir runs/fdb
"""
from __future__ import annotations

import argparse
import json
import math
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

from cpa_stream.assess.assessment import summarise_bootstrap
from cpa_stream.assess.bootstrap import AssessmentConfig, residual_bootstrap
from cpa_stream.assess.intervals import summarise
from cpa_stream.errors import CpaError
from cpa_stream.validation.panel import PANEL, get_loop, panel_truth
from cpa_stream.validation.panel_study import cell_tolerance
from panel_chunks import loop_key, pending_chunks, write_chunk

METHODS = ("percentile", "basic_log", "fdb_basic_log", "fdb_percentile")


def _g(x):
    return np.log(np.maximum(np.asarray(x, float) - 1.0, 1e-12))


def window_record(y: np.ndarray, k: int, loop: str, n: int, reps: int, seed: int, arrays: dict | None = None,
                  max_order: int = 20) -> dict:
    lp = get_loop(loop)
    cfg = AssessmentConfig(reps=reps, methods=METHODS, max_order=max_order)
    t0 = time.perf_counter()
    rec = {"index": k, "order": -1, "xi_hat": None, "ci": {m: [None, None] for m in METHODS}, "root": {}}
    try:
        res = residual_bootstrap(y, delay_samples=lp.delay_samples, config=cfg,
                                 seed=np.random.SeedSequence([seed, loop_key(loop), n, 1, k]))
        est = summarise_bootstrap(res, cfg)["xi"]
    except (CpaError, ArithmeticError, np.linalg.LinAlgError) as exc:
        rec["error"] = f"{type(exc).__name__}: {exc}"
        return rec
    if arrays is not None:
        arrays[k] = (res.replicates["xi"], res.inner["xi"])
    u_hat = float(_g(res.estimate["xi"]))
    u1, u2 = _g(res.replicates["xi"]), _g(res.inner["xi"])
    ok1, ok2 = np.isfinite(u1), np.isfinite(u1) & np.isfinite(u2)
    r1, r2 = u1[ok1] - u_hat, u2[ok2] - u1[ok2]
    rec.update(order=int(res.order), xi_hat=float(res.estimate["xi"]),
               ci={m: [float(v) if math.isfinite(v) else None for v in est.ci[m]] for m in METHODS},
               root={"mean1": float(r1.mean()), "med1": float(np.median(r1)), "sd1": float(r1.std(ddof=1)),
                     "mean2": float(r2.mean()), "med2": float(np.median(r2)), "sd2": float(r2.std(ddof=1))},
               cost_s=time.perf_counter() - t0)
    return rec


def run(args) -> None:
    tag = "" if args.max_order == 20 else f"_p{args.max_order}"
    name = lambda loop, n, lo, hi: f"{loop}_n{n}_s{args.seed}_b{args.reps}{tag}_{lo:06d}-{hi:06d}.json"  # noqa: E731
    for loop, n, y, lo, hi, path in pending_chunks(args.chunk_dir, args.cells, args.mc, args.seed, 50, name):
        arrays: dict = {}
        recs = [window_record(y[k], k, loop, n, args.reps, args.seed, arrays, args.max_order) for k in range(lo, hi)]
        nan = np.full(args.reps, np.nan)
        np.savez(path.with_suffix(".npz"), index=np.arange(lo, hi),
                 xi_reps=np.stack([arrays.get(k, (nan, nan))[0] for k in range(lo, hi)]),
                 xi_inner=np.stack([arrays.get(k, (nan, nan))[1] for k in range(lo, hi)]))
        write_chunk(path, recs)


def _pct(x: float) -> str:
    return f"{100 * x:.1f}"


#: the methods the report forms from the stored replicates (the run's own intervals are METHODS)
REPORT_METHODS = ("percentile", "basic_log", "fdb_basic_log", "fdb_percentile", "fdb_grid_log")


def _load(chunk_dir: str) -> dict[tuple[str, int], list]:
    """Per (loop, N): the window records, each with its replicates ``xi_reps``, ``xi_inner`` from the .npz."""
    groups: dict[tuple[str, int], dict] = defaultdict(dict)
    for path in sorted(Path(chunk_dir).glob("*_n*_s*_b*_*.json")):
        loop, rest = path.name.split("_n", 1)
        n, _, _, *tag = rest.rsplit("_", 1)[0].split("_")
        label = f"{loop} (p ≤ {tag[0][1:]})" if tag else loop
        recs = json.loads(path.read_text(encoding="utf-8"))
        arr = np.load(path.with_suffix(".npz"))
        for r, i, a, b in zip(recs, arr["index"], arr["xi_reps"], arr["xi_inner"]):
            assert r["index"] == int(i)
            groups[(label, int(n))][r["index"]] = {**r, "xi_reps": a, "xi_inner": b}
    return {k: [v[i] for i in sorted(v)] for k, v in groups.items()}


def _slope(r: dict) -> float:
    u_hat, u1, u2 = float(_g(r["xi_hat"])), _g(r["xi_reps"]), _g(r["xi_inner"])
    ok = np.isfinite(u1) & np.isfinite(u2)
    x, y = u1[ok] - u_hat, u2[ok] - u1[ok]
    xc = x - x.mean()
    return float(xc @ (y - y.mean()) / (xc @ xc))


def _box_cox(lam: float):
    """``(h, h⁻¹)`` with ``h(ξ) = ((ξ − 1)^λ − 1)/λ`` (``log(ξ − 1)`` at ``λ = 0``), a family around basic_log's scale."""
    if lam == 0:
        return (_g, lambda u: 1.0 + np.exp(u))
    return (lambda x: (np.maximum(np.asarray(x, float) - 1.0, 1e-12) ** lam - 1.0) / lam,
            lambda u: 1.0 + np.maximum(1.0 + lam * np.asarray(u, float), 1e-300) ** (1.0 / lam))


SCALES = (0.25, 0.0, -0.25, -0.5)


def scale_table(groups: dict) -> str:
    """Hall's basic interval on the Box–Cox scales :data:`SCALES`, and how the bootstrap spread follows ĝ."""
    from cpa_stream.assess.intervals import basic_log_interval

    order = list(PANEL)
    lines = ["| loop | N | M | corr(ĝ, sd R*) over windows | " + " | ".join(f"λ = {lam:g}" for lam in SCALES) + " |",
             "| --- | --- | --- | --- |" + " --- |" * len(SCALES)]
    for (label, n), recs in sorted(groups.items(), key=lambda kv: (order.index(kv[0][0].split(" ")[0]), kv[0][0], kv[0][1])):
        truth = panel_truth(get_loop(label.split(" ")[0])).xi
        good = [r for r in recs if r["xi_hat"] is not None]
        corr = np.corrcoef(_g([r["xi_hat"] for r in good]), [r["root"]["sd1"] for r in good])[0, 1]
        cells = []
        for lam in SCALES:
            ci = np.array([basic_log_interval(r["xi_hat"], r["xi_reps"][np.isfinite(r["xi_reps"])], 0.95,
                                              transform=_box_cox(lam)) for r in good])
            below, above = float(np.mean(ci[:, 1] < truth)), float(np.mean(np.maximum(ci[:, 0], 1.0) > truth))
            cov = 1 - below - above
            cells.append(f"{_pct(cov)} ± {_pct(math.sqrt(cov * (1 - cov) / len(good)))} ({_pct(below)}/{_pct(above)})")
        lines.append(f"| {label} | {n} | {len(good)} | {corr:+.2f} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def report(args) -> str:
    groups = _load(args.chunk_dir)
    order = list(PANEL)
    lines = ["| loop | N | M | " + " | ".join(REPORT_METHODS) + " |",
             "| --- | --- | --- |" + " --- |" * len(REPORT_METHODS)]
    diag = ["| loop | N | M | true bias of ĝ (mean / median) | sd of ĝ | bootstrap bias mean(R*) | second level mean(R**) "
            "| sd R* | slope of R** on g* (median) | true root ĝ − g: 2.5 / 50 / 97.5 % | bootstrap root R*: same (mean) | AIC order (median) "
            "| ms / window |",
            "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for (label, n), recs in sorted(groups.items(), key=lambda kv: (order.index(kv[0][0].split(" ")[0]), kv[0][0], kv[0][1])):
        loop = label.split(" ")[0]
        truth = panel_truth(get_loop(loop)).xi
        good = [r for r in recs if r["xi_hat"] is not None]
        cells = []
        for m in REPORT_METHODS:
            ci = np.full((len(good), 2), np.nan)
            for i, r in enumerate(good):
                try:
                    ci[i] = summarise(r["xi_hat"], r["xi_reps"], methods=(m,), inner=r["xi_inner"], lower_bound=1.0,
                                      statistic="xi").ci[m]
                except ValueError:
                    pass
            fin = np.isfinite(ci).all(axis=1)
            below, above = float(np.mean(ci[fin, 1] < truth)), float(np.mean(ci[fin, 0] > truth))
            cov = 1 - below - above
            se = math.sqrt(cov * (1 - cov) / fin.sum())
            mark = " ✓" if (abs(cov - 0.95) <= cell_tolerance(n) and abs(below - 0.025) <= 0.015
                            and abs(above - 0.025) <= 0.015) else ""
            cells.append(f"{_pct(cov)} ± {_pct(se)} ({_pct(below)}/{_pct(above)}){mark}")
        lines.append(f"| {label} | {n} | {len(good)} | " + " | ".join(cells) + " |")
        u = _g([r["xi_hat"] for r in good]) - float(_g(truth))
        rt = {k: np.array([r["root"][k] for r in good]) for k in good[0]["root"]}
        qt = np.quantile(u, [0.025, 0.5, 0.975])
        qb = np.mean([np.nanquantile(_g(r["xi_reps"]) - float(_g(r["xi_hat"])), [0.025, 0.5, 0.975]) for r in good], axis=0)
        share = " / ".join(f"{v:+.2f}" for v in qt) + " | " + " / ".join(f"{v:+.2f}" for v in qb)
        diag.append(f"| {label} | {n} | {len(good)} | {u.mean():+.3f} / {np.median(u):+.3f} | {u.std(ddof=1):.3f} | "
                    f"{rt['mean1'].mean():+.3f} | {rt['mean2'].mean():+.3f} | {rt['sd1'].mean():.3f} | "
                    f"{np.median([_slope(r) for r in good]):+.3f} | {share} | "
                    f"{int(np.median([r['order'] for r in good]))} | {1e3 * np.mean([r['cost_s'] for r in good]):.0f} |")
    with np.errstate(over="ignore", invalid="ignore"):
        scales = scale_table(groups)
    return ("ξ coverage ± MC error (miss below / above), %; ✓ on target\n\n" + "\n".join(lines)
            + "\n\nthe root on g = log(ξ − 1), averaged over windows\n\n" + "\n".join(diag)
            + "\n\nthe basic interval on Box–Cox scales of ξ − 1 (λ = 0 is basic_log)\n\n" + scales)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("--cells", required=True, help="LOOP:N pairs, comma-separated")
    r.add_argument("--mc", type=int, default=500)
    r.add_argument("--reps", type=int, default=499)
    r.add_argument("--seed", type=int, default=1)
    r.add_argument("--max-order", type=int, default=20, help="AIC ceiling (default 20, the default route's)")
    r.add_argument("--chunk-dir", required=True)
    p = sub.add_parser("report")
    p.add_argument("--chunk-dir", required=True)
    args = ap.parse_args()
    if args.cmd == "run":
        run(args)
    else:
        print(report(args))


if __name__ == "__main__":
    main()
