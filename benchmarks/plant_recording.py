"""A large plant's whole recording: an entity set per loop (before) against one entity of records per area (after).

    OPENBLAS_NUM_THREADS=1 python benchmarks/plant_recording.py                        # 1 000 and 10 000 loops
    OPENBLAS_NUM_THREADS=1 python benchmarks/plant_recording.py --loops 1000 --no-viewer

For each plant size (``--loops``, 100 loops an area, ``--windows`` windows a loop, as the sink writes
them, then the summary and the per-area table) two files are written in the same run:

* **before**: every loop with its own entities (``loops/<loop>/harris/xi`` and its interval edges and
  band, η, τ_s, order, stationarity, the record: ≈ 16 entities and ≈ 28 chunks a loop), the overview as
  its default blueprint, no footer (what a large plant's recording was before
  docs/formats.md#large-plants changed);
* **after**: ``open_loop_sink`` with the plant's areas, as ``watch`` / ``replay`` write it now: the
  records in ``areas/<area>/assessment`` (``recorders.area_records``), ξ per loop only for the 20 loops
  the overview draws, with Rerun's footer.

Printed for each: file size, chunks, entities, the seconds to write it, to read every record back
(``replay.rrd.read_recording``, what ``cpa-stream inspect`` pays), to write one area
(``cpa-stream area``), and, unless ``--no-viewer``, to the overview drawn in Rerun's web viewer
(headless Chromium, software WebGL: the ranked bars red over the alarm shade; a fresh page each,
``--timeout`` at most), after the same for the smallest overview (51 loops: the viewer's own
start-up on this machine). Timings on a shared 2-core machine are noisy: compare within one run.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tests"))      # viewer_helpers: the browser tests' pixel statistics

ALARM = 2.0


def _window(k: int, xi: float) -> dict:
    return {"start_s": 300.0 * k, "end_s": 300.0 * k + 599, "n": 600, "stationary": True, "order": 4,
            "harris": {"xi": xi, "eta": 1 / xi, "bias": 0.0, "se": 0.1, "ci": {"bc_percentile": [xi - 0.3, xi + 0.3]}},
            "settling_time": {"value": 8, "bias": 0, "se": 1, "ci": {"bc_percentile": [5, 14]}},
            "flags": []}


def plant(n: int, per_area: int = 100) -> tuple[list[str], dict[str, list[str]]]:
    from recorders.areas import plant_areas

    topics = {f"L{k:05d}": f"plant/area{k % max(1, n // per_area):03d}/L{k:05d}/y" for k in range(n)}
    return list(topics), plant_areas(topics)


def _history(loops, windows: int):
    return {lp: [_window(j, 1.0 + (k * 37 % 500) / 100) for j in range(windows)] for k, lp in enumerate(loops)}


def write_before(path: Path, loops, areas, history) -> None:
    """An entity set per loop (the sink's small-plant path), the overview blueprint and summary, no footer."""
    import rerun as rr

    from recorders.blueprints import LAYOUT, log_summary, make_blueprint
    from recorders.rerun_sink import RerunSink

    layout = {"loops": loops, "alarm_xi": ALARM, "signals": None, "areas": areas}
    rec = rr.RecordingStream("bench-plant", recording_id="bench")
    rec.set_log_time_enabled(False)
    rec.save(str(path), default_blueprint=make_blueprint(**layout), write_footer=False)
    rec.log(LAYOUT, rr.TextDocument(json.dumps(layout), media_type="application/json"), static=True)
    sink = RerunSink(rec, alarm_xi=ALARM)          # no layout: each loop's own entities
    for lp, ws in history.items():
        sink.log_windows(lp, ws)
    log_summary(rec, {lp: ws[-1] for lp, ws in history.items()}, alarm_xi=ALARM, window=sink.window_now,
                plant_time_s=sink.plant_now_s, areas=areas, recording=path.name)
    sink.close()


def write_after(path: Path, loops, areas, history) -> None:
    """What ``watch`` / ``replay`` write for a large plant now (``open_loop_sink`` with areas)."""
    from recorders.rerun_sink import RecordingTarget, open_loop_sink

    sink = open_loop_sink(RecordingTarget(save=str(path)), "bench-plant", loops, alarm_xi=ALARM, areas=areas,
                          recording_id="bench")
    for lp, ws in history.items():
        sink.log_windows(lp, ws)
    sink.log_summary({lp: ws[-1] for lp, ws in history.items()}, reopen=True)
    sink.close()


def file_stats(path: Path) -> dict:
    from rerun.chunk import RrdReader

    from replay.rrd import read_recording

    chunks = RrdReader(str(path)).stream().to_chunks()
    t0 = time.perf_counter()
    n_windows = sum(len(ws) for ws in read_recording(path).values())
    return {"MB": path.stat().st_size / 1e6, "chunks": len(chunks),
            "entities": len({str(c.entity_path) for c in chunks}), "read_s": time.perf_counter() - t0,
            "windows": n_windows}


def overview_drawn(rgb) -> bool:
    """The ranked bars drawn: the worst loops' red (poor) bars, top right of the overview."""
    from recorders.blueprints import PALETTE
    from viewer_helpers import tint_mask

    h, w = rgb.shape[:2]
    return int(tint_mask(rgb[int(0.08 * h):int(0.3 * h), int(0.6 * w):], PALETTE["alarm"]).sum()) > 5000


def time_to_overview(setup, rrd: Path, tmp: Path, timeout_s: float) -> float | None:
    """Seconds from opening the page to the overview drawn; None: not within ``timeout_s`` (or the page hung)."""
    from replay.viewer_browser import ServedRecording, ViewerPage, load_rgb

    with ServedRecording(rrd, log_path=tmp / f"{rrd.stem}.log") as srv, \
            ViewerPage(setup, width=1400, height=900) as page:     # a fresh page each: one may be left hung
        t0 = time.monotonic()
        page.goto(srv.viewer_url)
        while time.monotonic() - t0 < timeout_s:
            try:
                shot = page.shot(tmp / f"{rrd.stem}.png", timeout_s=1.0, interval_ms=500)
            except RuntimeError as exc:    # too busy to be photographed (Playwright's 30 s) ends the driver
                print(f"    {rrd.name}: {str(exc).splitlines()[0][:90]} after {time.monotonic() - t0:.0f} s")
                return None
            if overview_drawn(load_rgb(shot.png)):
                return time.monotonic() - t0
    return None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--loops", default="1000,10000", help="plant sizes, comma-separated (default 1000,10000)")
    ap.add_argument("--windows", type=int, default=2)
    ap.add_argument("--timeout", type=float, default=180.0, help="seconds to wait for the overview (default 180)")
    ap.add_argument("--layouts", default="before,after", help="which files to write (default before,after)")
    ap.add_argument("--no-viewer", action="store_true")
    ap.add_argument("--dir", default=None, help="keep the recordings here (default: a temporary directory)")
    args = ap.parse_args(argv)
    setup = None
    if not args.no_viewer:
        from replay.viewer_browser import ensure_browser

        setup, why = ensure_browser()
        if setup is None:
            print(f"no browser ({why}): --no-viewer, or install it")
            return 2
    from replay.area_copy import write_area

    with tempfile.TemporaryDirectory(prefix="cpa-plant-rec-") as scratch:
        tmp = Path(args.dir or scratch)
        tmp.mkdir(parents=True, exist_ok=True)
        if setup is not None:      # what the viewer takes for the smallest overview: its own start-up here
            from recorders.blueprints import MAX_LOOP_TABS

            loops, areas = plant(MAX_LOOP_TABS + 1, per_area=10)
            write_after(tmp / "floor.rrd", loops, areas, _history(loops, args.windows))
            drawn = time_to_overview(setup, tmp / "floor.rrd", tmp, args.timeout)
            print(f"viewer floor: the overview of {len(loops)} loops drawn in "
                  + (f"{drawn:.1f} s" if drawn is not None else f"> {args.timeout:g} s"), flush=True)
        for n in (int(x) for x in args.loops.split(",")):
            loops, areas = plant(n)
            history = _history(loops, args.windows)
            print(f"{n} loops in {len(areas)} areas, {args.windows} windows a loop:")
            print(f"  {'layout':8s} {'MB':>7s} {'chunks':>8s} {'entities':>8s} {'write':>7s} {'read':>7s} "
                  f"{'area':>7s} {'overview drawn':>15s}")
            writers = {"before": write_before, "after": write_after}
            for name in args.layouts.split(","):
                write = writers[name]
                path = tmp / f"{name}-{n}.rrd"
                t0 = time.perf_counter()
                write(path, loops, areas, history)
                wrote = time.perf_counter() - t0
                st = file_stats(path)
                assert st["windows"] == n * args.windows, st
                area = write_area(path, next(iter(areas)), tmp / f"{name}-{n}-area.rrd")
                drawn = None if setup is None else time_to_overview(setup, path, tmp, args.timeout)
                shown = "-" if setup is None else (f"{drawn:.1f} s" if drawn is not None
                                                   else f"> {args.timeout:g} s")
                print(f"  {name:8s} {st['MB']:7.1f} {st['chunks']:8d} {st['entities']:8d} {wrote:6.1f}s "
                      f"{st['read_s']:6.2f}s {area.seconds:6.1f}s {shown:>15s}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
