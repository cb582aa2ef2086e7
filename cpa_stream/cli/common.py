"""Helpers shared by the subcommands: JSON output, result tables, progress."""
from __future__ import annotations

import json
import math
import sys
import textwrap
import time
from collections.abc import Iterable, Iterator, Mapping, Sequence
from typing import Any, TypeVar

__all__ = ["add_json_arg", "write_json", "format_windows", "progress"]

T = TypeVar("T")


def add_json_arg(parser) -> None:
    parser.add_argument("--json", metavar="PATH", default=None, help="write machine-readable results (- for stdout)")


def write_json(obj: Any, dest: str | None) -> None:
    """Write ``obj`` as JSON to a path or stdout (``-``); NaN is not valid JSON and is refused."""
    if not dest:
        return
    text = json.dumps(obj, indent=2, allow_nan=False)
    if dest == "-":
        sys.stdout.write(text + "\n")
    else:
        with open(dest, "w", encoding="utf-8") as fh:
            fh.write(text + "\n")


def _fmt(x: Any, spec: str = ".3f") -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "—"
    return format(x, spec) if isinstance(x, (int, float)) else str(x)


def _ci(est: Mapping[str, Any] | None, method: str, spec: str) -> str:
    lo_hi = ((est or {}).get("ci") or {}).get(method)
    return "—" if not lo_hi else f"[{_fmt(lo_hi[0], spec)}, {_fmt(lo_hi[1], spec)}]"


def format_windows(loop: str, windows: Sequence[Mapping[str, Any]], methods: Sequence[str] | None = None,
                   width: int = 100) -> str:
    """A human-readable table: one row per window, ξ and τ_s (samples and seconds) with their intervals;
    each window's flags and first recommendation listed under the table, wrapped to ``width``."""
    if not windows:
        return f"loop {loop!r}: no windows"
    if methods is None:
        methods = list(((windows[0].get("harris") or {}).get("ci") or {}).keys())
    head = ["window", "start_s", "end_s", "n", "stat", "order", "ξ", "η", "bias", "se"]
    head += [f"ξ {m}" for m in methods] + ["τ_s [samples]", "τ_s [s]"] + [f"τ_s {m}" for m in methods[:1]]
    rows, notes = [], []
    for k, w in enumerate(windows):
        h, st = w.get("harris") or {}, w.get("settling_time") or {}
        stat = {True: "yes", False: "no"}.get(w.get("stationary"), "—")
        n, t0, t1 = w.get("n"), w.get("start_s"), w.get("end_s")
        ts = (t1 - t0) / n if n and t0 is not None and t1 is not None else None
        tau = st.get("value")
        row = [str(w.get("window", k)), _fmt(t0, ".1f"), _fmt(t1, ".1f"), _fmt(n, "d"), stat,
               _fmt(w.get("order"), "d"), _fmt(h.get("xi")), _fmt(h.get("eta")), _fmt(h.get("bias")), _fmt(h.get("se"))]
        row += [_ci(h, m, ".3f") for m in methods] + [_fmt(tau, ".0f"), _fmt(None if tau is None or ts is None
                                                                           else tau * ts, ".4g")]
        row += [_ci(st, m, ".0f") for m in methods[:1]]
        rows.append(row)
        said = list(w.get("flags") or [])
        primary = (w.get("diagnosis") or {}).get("primary")
        if primary and primary not in said:
            said.append(f"diagnosis: {primary}")
        if said:
            notes += textwrap.wrap("; ".join(said), width=width, initial_indent=f"  window {w.get('window', k)}: ",
                                   subsequent_indent="      ")
    widths = [max(len(r[i]) for r in rows + [head]) for i in range(len(head))]
    line = lambda r: "  ".join(c.rjust(wd) for c, wd in zip(r, widths))  # noqa: E731
    out = [f"loop {loop!r}", line(head)] + [line(r) for r in rows]
    return "\n".join(out + (["flags and findings:"] + notes if notes else []))


def progress(items: Iterable[T], total: int | None, label: str, *, enabled: bool = True, min_s: float = 2.0) -> Iterator[T]:
    """Yield ``items``; on stderr, show a one-line progress bar once the run has taken ``min_s``."""
    start = time.monotonic()
    shown = False
    for i, item in enumerate(items, 1):
        yield item
        elapsed = time.monotonic() - start
        if enabled and elapsed > min_s:
            frac = i / total if total else 0.0
            bar = "#" * int(30 * frac)
            eta = elapsed / frac - elapsed if frac else float("nan")
            sys.stderr.write(f"\r{label} [{bar:<30}] {i}/{total or '?'} {elapsed:.0f}s elapsed, ~{eta:.0f}s left")
            sys.stderr.flush()
            shown = True
    if shown:
        sys.stderr.write("\n")
