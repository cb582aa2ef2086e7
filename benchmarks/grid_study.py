"""Coverage study of the grid bootstrap (``grid``) beside ``basic_log`` on the same windows (docs/validation.md#grid-bootstrap).

Every window is the panel's own (the seeds of ``cpa_stream.validation.panel_study``:
window ``k`` of loop ``L`` at length ``N`` is row ``k`` of
``SeedSequence([seed, crc32(L), N, 0])``, its bootstrap from ``[seed, crc32(L), N, 1, k]``),
so ``basic_log`` here equals the panel's window by window. The grid draws come after
the first-level replicates from the same generator (``AssessmentConfig(methods=(..., "grid"))``).
Per window the grid (``u`` on log(ξ − 1)) and its draws are kept in an ``.npz`` beside
the chunk, so the report can re-invert them with another smoothing.

    # run (resumable; chunks of 50 windows in --chunk-dir; several processes may share it, one --cells each)
    OPENBLAS_NUM_THREADS=1 nice -n 10 PYTHONPATH=. python benchmarks/grid_study.py run \\
        --cells sluggish:200,sluggish:500,sluggish:1000 --mc 300 --seed 1 --chunk-dir runs/grid
    # the table of docs/validation.md
    PYTHONPATH=. python benchmarks/grid_study.py report --chunk-dir runs/grid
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
from cpa_stream.assess.grid_bootstrap import GRID_POINTS, GRID_REPS, grid_invert
from cpa_stream.errors import CpaError
from cpa_stream.validation.panel import PANEL, get_loop, panel_truth
from cpa_stream.validation.panel_study import cell_tolerance
from panel_chunks import loop_key, pending_chunks, write_chunk

METHODS = ("percentile", "basic_log", "grid")
#: grid points kept per window in the .npz (the default 12, extended at most twice by 4 on each side)
_MAX_G = GRID_POINTS + 4 * (GRID_POINTS // 3)


def window_record(y: np.ndarray, k: int, loop: str, n: int, reps: int, seed: int, grid_reps: int, keep: dict,
                  path: str = "rss") -> dict:
    lp = get_loop(loop)
    cfg = AssessmentConfig(reps=reps, methods=METHODS, grid_reps=grid_reps, grid_path=path)
    rec = {"index": k, "order": -1, "xi_hat": None, "ci": {m: [None, None] for m in METHODS}}
    t0 = time.perf_counter()
    try:
        res = residual_bootstrap(y, delay_samples=lp.delay_samples, config=cfg,
                                 seed=np.random.SeedSequence([seed, loop_key(loop), n, 1, k]))
        est = summarise_bootstrap(res, cfg)["xi"]
    except (CpaError, ArithmeticError, np.linalg.LinAlgError) as exc:
        rec["error"] = f"{type(exc).__name__}: {exc}"
        return rec
    if res.grid is not None:
        keep[k] = res.grid
    rec.update(order=int(res.order), xi_hat=float(res.estimate["xi"]),
               ci={m: [float(v) if math.isfinite(v) else None for v in est.ci[m]] for m in METHODS},
               grid_points=0 if res.grid is None else int(res.grid.u.size),
               grid_converged=None if res.grid is None else bool(res.grid.converged.all()),
               cost_s=time.perf_counter() - t0)
    return rec


def run(args) -> None:
    tag = "" if args.grid_path == "rss" else f"_{args.grid_path}"
    name = lambda loop, n, lo, hi: (f"{loop}_n{n}_s{args.seed}_b{args.reps}_g{args.grid_reps}{tag}"  # noqa: E731
                                    f"_{lo:06d}-{hi:06d}.json")
    for loop, n, y, lo, hi, path in pending_chunks(args.chunk_dir, args.cells, args.mc, args.seed, args.chunk, name):
        keep: dict = {}
        recs = [window_record(y[k], k, loop, n, args.reps, args.seed, args.grid_reps, keep, args.grid_path)
                for k in range(lo, hi)]
        u = np.full((hi - lo, _MAX_G), np.nan)
        draws = np.full((hi - lo, _MAX_G, args.grid_reps), np.nan, dtype=np.float32)
        for i, k in enumerate(range(lo, hi)):
            if k in keep:
                g = keep[k]
                u[i, : g.u.size], draws[i, : g.u.size] = g.u, g.reps
        np.savez_compressed(path.with_suffix(".npz"), index=np.arange(lo, hi), u=u, draws=draws)
        write_chunk(path, recs)


def _load(chunk_dir: str) -> dict[tuple[str, int], list]:
    groups: dict[tuple[str, int], dict] = defaultdict(dict)
    for path in sorted(Path(chunk_dir).glob("*_n*_s*_b*_g*_*.json")):
        loop, rest = path.name.split("_n", 1)
        n = int(rest.split("_", 1)[0])
        if "_radial_" in path.name:
            loop = f"{loop} (radial)"
        recs = json.loads(path.read_text(encoding="utf-8"))
        arr = np.load(path.with_suffix(".npz"))
        for r, i, u, d in zip(recs, arr["index"], arr["u"], arr["draws"]):
            assert r["index"] == int(i)
            ok = np.isfinite(u)
            groups[(loop, n)][r["index"]] = {**r, "u": u[ok], "draws": d[ok].astype(float)}
    return {k: [v[i] for i in sorted(v)] for k, v in groups.items()}


def _pct(x: float) -> str:
    return f"{100 * x:.1f}"


def _cell(ci: np.ndarray, truth: float, n: int, open_above: np.ndarray | None = None) -> str:
    fin = np.isfinite(ci).all(axis=1)
    below, above = float(np.mean(ci[fin, 1] < truth)), float(np.mean(ci[fin, 0] > truth))
    cov = 1 - below - above
    se = math.sqrt(cov * (1 - cov) / fin.sum())
    mark = " ✓" if (abs(cov - 0.95) <= cell_tolerance(n) and abs(below - 0.025) <= 0.015
                    and abs(above - 0.025) <= 0.015) else ""
    width = ci[fin, 1] - ci[fin, 0]
    extra = "" if open_above is None else f" / {_pct(float(np.mean(open_above[fin])))} %"
    return (f"{_pct(cov)} ± {_pct(se)} ({_pct(below)}/{_pct(above)}){mark} | "
            f"{np.mean(width):.3g} / {np.median(width):.3g}{extra}")


#: smoothing variants the report re-inverts (bandwidth in grid spacings; 0: raw quantiles interpolated)
BANDWIDTHS = (1.5, 0.0, 3.0)


def report(args) -> str:
    groups = _load(args.chunk_dir)
    order = list(PANEL)
    head = ["| loop | N | M | basic_log | mean / median width | grid | mean / median width / upper limit beyond the grid |"
            + "".join(f" grid, bandwidth {b:g} | widths / beyond |" for b in BANDWIDTHS[1:]) + " ms / window (median) |",
            "| --- | --- | --- | --- | --- | --- | --- |" + " --- | --- |" * (len(BANDWIDTHS) - 1) + " --- |"]
    lines = []
    for (loop, n), recs in sorted(groups.items(), key=lambda kv: (order.index(kv[0][0].split(" ")[0]), kv[0][1], kv[0][0])):
        truth = panel_truth(get_loop(loop.split(" ")[0])).xi
        good = [r for r in recs if r["xi_hat"] is not None and r["u"].size >= 3]
        cells = []
        bl = np.array([[np.nan if v is None else v for v in r["ci"]["basic_log"]] for r in good], float)
        cells.append(_cell(bl, truth, n))
        for bw in BANDWIDTHS:
            ci = np.full((len(good), 2), np.nan)
            beyond = np.zeros(len(good), bool)
            for i, r in enumerate(good):
                lo, hi = grid_invert(r["u"], r["draws"], math.log(max(r["xi_hat"] - 1.0, 1e-12)), 0.95, bandwidth=bw)
                ci[i] = (1.0 + math.exp(lo), 1.0 + math.exp(min(hi, 700.0)))
                beyond[i] = hi > r["u"][-1]
            cells.append(_cell(ci, truth, n, beyond))
        cost = 1e3 * float(np.median([r["cost_s"] for r in good]))
        lines.append(f"| {loop} | {n} | {len(good)} | " + " | ".join(cells) + f" | {cost:.0f} |")
    return ("ξ coverage ± MC error (miss below / above), %; ✓ on target; widths of the ξ interval\n\n"
            + "\n".join(head + lines))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("--cells", required=True, help="LOOP:N pairs, comma-separated")
    r.add_argument("--mc", type=int, default=300)
    r.add_argument("--reps", type=int, default=499, help="first-level replicates (basic_log's; the panel's 499)")
    r.add_argument("--grid-reps", type=int, default=GRID_REPS, help="replicates per grid point B_g")
    r.add_argument("--seed", type=int, default=1)
    r.add_argument("--chunk-dir", required=True)
    r.add_argument("--chunk", type=int, default=50, help="windows per chunk file")
    r.add_argument("--grid-path", default="rss", choices=("rss", "radial"), help="the model at each grid point")
    p = sub.add_parser("report")
    p.add_argument("--chunk-dir", required=True)
    args = ap.parse_args()
    if args.cmd == "run":
        run(args)
    else:
        print(report(args))


if __name__ == "__main__":
    main()
