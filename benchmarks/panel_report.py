"""Markdown tables of a ``cpa-stream validate panel --json`` document (the tables of docs/validation.md).

    PYTHONPATH=. python benchmarks/panel_report.py panel.json [--statistic xi|settling_time]
    PYTHONPATH=. python benchmarks/panel_report.py --chunk-dir runs/panel --out panel-partial.json

``--chunk-dir`` aggregates whatever chunks a (possibly unfinished) run has left,
each cell over the windows it has, and writes the same JSON document.

One table per interval method: rows are the panel loops, columns the window
lengths; a cell reads ``coverage ± MC error (miss below / above) width``, all in
percent but the width. A last table gives the cost per window of each route.
A cell is marked ✓ when it is on target: within 2.5 points of 95 at N = 200 and
1.5 points at N ≥ 500, each miss within 2.5 ± 1.5 (ξ only).
"""
from __future__ import annotations

import argparse
import json
import re
from collections import defaultdict
from pathlib import Path

from cpa_stream.validation.panel import PANEL, get_loop, panel_truth
from cpa_stream.validation.panel_study import (MODEL_CLASS_GAP, cell_tolerance, class_counts, model_class_gap,
                                              recommend, summarise_cells)

_CHUNK = re.compile(r"(?P<loop>.+)_n(?P<n>\d+)_(?P<lo>\d+)-(?P<hi>\d+)\.json$")


def from_chunks(directory: str) -> dict:
    """The ``validate panel`` document of the chunks in ``directory`` (cells over the windows present)."""
    root = Path(directory)
    study = json.loads((root / "study.json").read_text(encoding="utf-8"))
    groups: dict[tuple[str, int], list] = defaultdict(list)
    for path in sorted(root.glob("*_n*_*.json")):
        m = _CHUNK.match(path.name)
        if m and m["loop"] in PANEL:
            groups[(m["loop"], int(m["n"]))].extend(json.loads(path.read_text(encoding="utf-8")))
    order = list(PANEL)
    cells, truths, exclude, classes = [], {}, [], []
    for (loop, n), recs in sorted(groups.items(), key=lambda kv: (order.index(kv[0][0]), kv[0][1])):
        lp = get_loop(loop)
        t = panel_truth(lp, max_order=study.get("max_order", 20))
        truths[loop] = {"xi": t.xi, "settling_time": t.settling_time, "delay_samples": lp.delay_samples,
                        "innovations": lp.innovations, "model_class_gap": model_class_gap(t)}
        if model_class_gap(t) > MODEL_CLASS_GAP and loop not in exclude and study.get("model", "ar") == "ar":
            exclude.append(loop)
        cells.extend(summarise_cells(loop, n, sorted(recs, key=lambda r: r["index"]), t))
        if all("model" in r for r in recs):
            classes.append({"loop": loop, "N": n, **class_counts(r["model"] for r in recs)})
    return {"config": study, "truth": truths, "cells": cells, "model_class": classes,
            "recommended": recommend(cells, study.get("level", 0.95), tuple(exclude))}


def _on_target(c: dict, stat: str) -> bool:
    if c["coverage"] is None:
        return False
    if stat != "xi":
        return c["coverage"] >= 0.95 - cell_tolerance(c["N"])
    return abs(c["coverage"] - 0.95) <= cell_tolerance(c["N"]) and all(
        abs(c[k] - 0.025) <= 0.015 for k in ("miss_below", "miss_above"))


def tables(doc: dict, stat: str) -> str:
    cells = [c for c in doc["cells"] if c["statistic"] == stat]
    ns = sorted({c["N"] for c in cells})
    loops = list(dict.fromkeys(c["loop"] for c in cells))
    by = defaultdict(dict)
    for c in cells:
        by[c["method"]][(c["loop"], c["N"])] = c
    out = []
    for method, d in by.items():
        hits = sum(_on_target(c, stat) for c in d.values())
        out.append(f"\n**{method}** ({hits}/{len(d)} cells on target)\n")
        out.append("| loop | " + " | ".join(f"N = {n}" for n in ns) + " |")
        out.append("| --- |" + " --- |" * len(ns))
        for loop in loops:
            row = []
            for n in ns:
                c = d.get((loop, n))
                if c is None or c["coverage"] is None:
                    row.append("—")
                    continue
                mark = " ✓" if _on_target(c, stat) else ""
                row.append(f"{100 * c['coverage']:.1f} ± {100 * c['mc_se']:.1f} ({100 * c['miss_below']:.1f}/"
                           f"{100 * c['miss_above']:.1f}) {c['mean_width']:.3g}{mark} [M={c['windows']}]")
            out.append(f"| {loop} | " + " | ".join(row) + " |")
    out.append("\nmean cost per window, ms (route: default = AIC-reselected residual bootstrap with every "
               "same-replicate method; kilian = the two-stage bootstrap)\n")
    out.append("| route | " + " | ".join(f"N = {n}" for n in ns) + " |")
    out.append("| --- |" + " --- |" * len(ns))
    for route, prefix in (("default", ""), ("kilian", "kilian_")):
        vals = []
        for n in ns:
            cs = [c["cost_ms"] for c in cells if c["N"] == n and c["method"].startswith("kilian_") == (route == "kilian")]
            vals.append(f"{sum(cs) / len(cs):.0f}" if cs else "—")
        out.append(f"| {route} | " + " | ".join(vals) + " |")
    if doc.get("model_class"):
        out.append("\nwindows choosing ARMA (model = \"auto\")\n")
        out.append("| loop | " + " | ".join(f"N = {n}" for n in ns) + " |")
        out.append("| --- |" + " --- |" * len(ns))
        mc = {(r["loop"], r["N"]): r for r in doc["model_class"]}
        for loop in loops:
            row = [(f"{mc[(loop, n)]['arma']} / {mc[(loop, n)]['windows']}" if (loop, n) in mc else "—") for n in ns]
            out.append(f"| {loop} | " + " | ".join(row) + " |")
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("json", nargs="?")
    ap.add_argument("--chunk-dir", default=None)
    ap.add_argument("--out", default=None, help="with --chunk-dir: write the document here")
    ap.add_argument("--statistic", default="xi", choices=("xi", "settling_time"))
    args = ap.parse_args()
    if args.chunk_dir:
        doc = from_chunks(args.chunk_dir)
        if args.out:
            Path(args.out).write_text(json.dumps(doc), encoding="utf-8")
    else:
        with open(args.json, encoding="utf-8") as fh:
            doc = json.load(fh)
    print(tables(doc, args.statistic))
    print("\nrecommended:", json.dumps(doc["recommended"]))


if __name__ == "__main__":
    main()
