"""A 10 000-loop recording's layout: the plant overview against the previous layout of a tab per loop.

    OPENBLAS_NUM_THREADS=1 python benchmarks/area_blueprints.py                    # building and sending only
    OPENBLAS_NUM_THREADS=1 python benchmarks/area_blueprints.py --viewer           # + first frame in the web viewer

1. **Blueprint**: ``make_blueprint`` for ``--loops`` loops in ``--areas`` areas, built and turned
   into the blueprint store the SDK sends (``create_in_memory_blueprint``, what ``send_blueprint``
   and ``save(default_blueprint=)`` do), interleaved medians of ``--repeat`` runs: the previous
   layout (summary + 50 loop tabs, what a 10 000-loop recording carried before) against the overview
   (summary with the per-area table, no loop tab). ``--all-tabs N`` also times a tab for each of N
   loops (one view set per loop; 10 000 did not finish in 10 minutes on the shared machine).
2. **Viewer** (``--viewer``): one recording of the loops (``--windows`` windows each, an entity set per
   loop as a small plant's sink writes them: the file layout a large plant had before its records went
   one entity per area, ``benchmarks/plant_recording.py``) is copied twice, once with each layout as its default blueprint, and each is served on
   127.0.0.1 to Rerun's web viewer in headless Chromium (software WebGL): seconds from opening the
   page to the first still, drawn frame (``replay.viewer_browser``, the same test as ``cpa-stream
   snapshot``); then one area's recording (``cpa-stream area``): the time to write it and its first frame.
Timings on a shared 2-core machine are noisy: compare the ratios of one run.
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
sys.path.insert(0, str(REPO / "benchmarks"))

from timing import median_times  # noqa: E402


def _window(k: int, xi: float) -> dict:
    return {"start_s": 300.0 * k, "end_s": 300.0 * k + 599, "n": 600, "stationary": True, "order": 4,
            "harris": {"xi": xi, "eta": 1 / xi, "bias": 0.0, "se": 0.1, "ci": {"bc_percentile": [xi - 0.3, xi + 0.3]}},
            "settling_time": {"value": 8, "bias": 0, "se": 1, "ci": {"bc_percentile": [5, 14]}}}


def plant(n: int, n_areas: int) -> tuple[list[str], dict[str, list[str]]]:
    from recorders.areas import plant_areas

    topics = {f"L{k:05d}": f"plant/area{k % n_areas:03d}/L{k:05d}/y" for k in range(n)}
    return list(topics), plant_areas(topics)


def blueprint_times(loops, areas, repeat: int, all_tabs: int) -> dict[str, float]:
    from rerun.blueprint.api import create_in_memory_blueprint

    from recorders.blueprints import make_blueprint

    def send(**kw):
        return lambda: create_in_memory_blueprint(application_id="bench", blueprint=make_blueprint(loops, alarm_xi=2.0, **kw))

    fns = {"previous (50 loop tabs)": send(), "overview": send(areas=areas)}
    if all_tabs:
        fns[f"a tab per loop ({all_tabs})"] = lambda: create_in_memory_blueprint(
            application_id="bench", blueprint=make_blueprint(loops[:all_tabs], alarm_xi=2.0, max_loop_tabs=all_tabs))
    return median_times(fns, repeat)


def write_plant(path: Path, loops, windows: int) -> float:
    import rerun as rr

    from recorders.rerun_sink import RerunSink

    t0 = time.perf_counter()
    rec = rr.RecordingStream("bench-plant", recording_id="bench")
    rec.set_log_time_enabled(False)
    rec.save(str(path), write_footer=False)   # as open_loop_sink writes a large plant (rerun_sink.open_recording)
    sink = RerunSink(rec, alarm_xi=2.0)
    for k, lp in enumerate(loops):
        sink.log_windows(lp, [_window(j, 1.0 + (k * 37 % 500) / 100) for j in range(windows)])
    sink.close()
    return time.perf_counter() - t0


def with_layout(src: Path, dst: Path, loops, areas, overview: bool) -> None:
    """``src`` + the layout document + the summary, with one of the two layouts as its default blueprint."""
    import rerun as rr
    from rerun.chunk import RrdReader

    from recorders.blueprints import LAYOUT, log_summary, make_blueprint
    from replay.rrd import read_recording

    layout = {"loops": loops, "alarm_xi": 2.0, "signals": None, **({"areas": areas} if overview else {})}
    rec = rr.RecordingStream("bench-plant", recording_id="bench")
    rec.set_log_time_enabled(False)
    rec.save(str(dst), default_blueprint=make_blueprint(**layout), write_footer=False)
    rec.log(LAYOUT, rr.TextDocument(json.dumps(layout), media_type="application/json"), static=True)
    rec.send_chunks(RrdReader(str(src)).stream())
    latest = {lp: ws[-1] for lp, ws in read_recording(src).items()}
    log_summary(rec, latest, alarm_xi=2.0, window=1, plant_time_s=899.0, areas=areas if overview else None,
                recording=dst.name)
    rec.flush()
    rec.disconnect()


def first_frame(page, rrd: Path, tmp: Path, timeout_s: float) -> tuple[float, float | None]:
    """Seconds to the first drawn frame (the layout with views, data still streaming in), and to the first
    still drawn frame (everything in; None: not within ``timeout_s``)."""
    from replay.viewer_browser import ServedRecording, distinct_colours, load_rgb
    from replay.viewer_snapshot import DRAWN_COLOURS

    first = None
    with ServedRecording(rrd, log_path=tmp / f"{rrd.stem}.log") as srv:
        t0 = time.monotonic()
        page.goto(srv.viewer_url)
        while time.monotonic() - t0 < timeout_s:
            try:
                shot = page.shot(tmp / f"{rrd.stem}.png", timeout_s=3.0, interval_ms=500)
            except RuntimeError as exc:     # the page too busy to be photographed (Playwright's 30 s) ends the driver
                print(f"  {rrd.name}: {str(exc).splitlines()[0]} after {time.monotonic() - t0:.0f} s")
                return (first if first is not None else float("nan")), None
            drawn = distinct_colours(load_rgb(shot.png)) > DRAWN_COLOURS
            if drawn and first is None:
                first = time.monotonic() - t0
            if drawn and shot.stable:
                return first, time.monotonic() - t0
        return (first if first is not None else float("nan")), None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--loops", type=int, default=10_000)
    ap.add_argument("--areas", type=int, default=100)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--all-tabs", type=int, default=0, metavar="N")
    ap.add_argument("--viewer", action="store_true")
    ap.add_argument("--windows", type=int, default=2)
    ap.add_argument("--timeout", type=float, default=300.0)
    ap.add_argument("--dir", default=None, help="keep the recordings here (default: a temporary directory)")
    ap.add_argument("--reuse", action="store_true", help="take the recordings already in --dir")
    args = ap.parse_args(argv)
    loops, areas = plant(args.loops, args.areas)
    times = blueprint_times(loops, areas, args.repeat, args.all_tabs)
    base = times["previous (50 loop tabs)"]
    print(f"blueprint built + turned into its store, {args.loops} loops in {args.areas} areas "
          f"(median of {args.repeat}, interleaved):")
    for k, v in times.items():
        print(f"  {k:28s} {v * 1e3:9.1f} ms   {v / base:6.3f} x previous")
    if not args.viewer:
        return 0
    from replay.area_copy import write_area
    from replay.viewer_browser import ViewerPage, ensure_browser

    setup, why = ensure_browser()
    if setup is None:
        print(f"no browser: {why}")
        return 2
    with tempfile.TemporaryDirectory(prefix="cpa-area-bench-") as scratch:
        tmp = Path(args.dir or scratch)
        tmp.mkdir(parents=True, exist_ok=True)
        raw = tmp / "raw.rrd"
        old, new = tmp / "previous.rrd", tmp / "overview.rrd"
        if not (args.reuse and old.is_file() and new.is_file()):
            print(f"recording of {args.loops} loops x {args.windows} windows written in "
                  f"{write_plant(raw, loops, args.windows):.1f} s")
            with_layout(raw, old, loops, areas, overview=False)
            with_layout(raw, new, loops, areas, overview=True)
        print(f"sizes: {old.stat().st_size / 1e6:.0f} MB each")
        area = next(iter(areas))
        t0 = time.perf_counter()
        res = write_area(new, area, tmp / "one-area.rrd")
        print(f"cpa-stream area {area}: {len(res.loops)} loops written in {time.perf_counter() - t0:.1f} s")
        frames = {}
        for name, rrd in ((f"one area ({area})", res.path), ("overview", new), ("previous (50 loop tabs)", old)):
            with ViewerPage(setup, width=1400, height=900) as page:      # a fresh page each: one may be left hung
                frames[name] = first_frame(page, rrd, tmp, args.timeout)
        print("web viewer: first drawn frame / first drawn and still frame (s):")
        for k, (first, still) in frames.items():
            print(f"  {k:28s} {first:7.1f} s   " + (f"{still:7.1f} s" if still is not None
                                                   else f"not still within {args.timeout:g} s"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
