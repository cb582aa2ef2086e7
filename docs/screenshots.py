"""Regenerate the README pictures (``docs/images/*.png``) from real recordings, seen in a real browser.

    python docs/screenshots.py            # all pictures, about 5 minutes on 2 busy cores
    python docs/screenshots.py --only te  # one group: demo | te | mismatch

Each recording is made by the project's own commands (``cpa-stream demo``,
``cpa-stream simulate`` + ``cpa-stream mismatch --save``) or, for the Tennessee
Eastman data, by ``cpa-stream assess --json`` written into a recording with the
same sink, signals and plant summary; then it is served by Rerun's bundled web
viewer on 127.0.0.1 and photographed in headless Chromium (software WebGL) with the
tab of interest opened through a blueprint file (``.rbl``). Nothing is edited by hand.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]

import viewer_helpers as vh  # noqa: E402

from recorders.blueprints import log_summary, make_blueprint  # noqa: E402

TE = ROOT / "tests" / "data" / "tennessee-eastman"
EX = ROOT / "examples"
#: (file, 1-based column, loop name): reactor temperature / pressure / level, normal run and fault IDV(14)
TE_LOOPS = [("d14_te.dat", 9, "TI-reactor-T-IDV14"), ("d00_te.dat", 9, "TI-reactor-T"),
            ("d14_te.dat", 7, "PI-reactor-P-IDV14"), ("d00_te.dat", 7, "PI-reactor-P"),
            ("d00_te.dat", 8, "LI-reactor-level"), ("d00_te.dat", 12, "LI-separator-level")]
TE_ALARM = 2.0


def _cli(*argv: str) -> None:
    subprocess.run([sys.executable, "-m", "cpa_stream.cli.main", *map(str, argv)], check=True, cwd=ROOT)


def demo_recording(work: Path) -> Path:
    out = work / "demo.rrd"
    _cli("demo", "--out", out, "--seed", "1")
    return out


def te_recording(work: Path) -> Path:
    """Six Tennessee Eastman measurements assessed by ``cpa-stream assess`` (b = 2 assumed, 3-min samples)."""
    import numpy as np
    import rerun as rr

    from replay.tabular import read_table
    from recorders.rerun_sink import RerunSink

    out = work / "te.rrd"
    rec = rr.RecordingStream("cpa-stream-assess", recording_id="tennessee-eastman")
    rec.set_log_time_enabled(False)
    rec.save(str(out), default_blueprint=make_blueprint([n for *_, n in TE_LOOPS], alarm_xi=TE_ALARM))
    sink, latest = RerunSink(rec, alarm_xi=TE_ALARM), {}
    for name, col, loop in TE_LOOPS:
        js = work / f"{loop}.json"
        _cli("assess", TE / name, "--column", col, "--ts", 180, "--delay", 2, "--rows", "161:960", "--window", 400,
             "--hop", 200, "--reps", 300, "--seed", 1, "--loop", loop, "--json", js, "--quiet")
        wins = json.loads(js.read_text())["windows"]
        sink.log_windows(loop, wins)
        y = read_table(str(TE / name)).column(f"col{col}")[160:960]
        sink.log_signal(loop, "y", 180.0 * np.arange(160, 960), y)
        latest[loop] = wins[-1]
    log_summary(rec, latest, alarm_xi=TE_ALARM, window=len(wins) - 1, plant_time_s=latest[loop]["end_s"])
    sink.close()
    return out


def mismatch_recording(work: Path) -> Path:
    mcap, out = work / "siso.mcap", work / "mismatch.rrd"
    _cli("simulate", "--model", EX / "siso_imc_model.toml", "--plant", EX / "siso_imc_plant.toml",
         "--duration", 3000, "--seed", 4, "--mcap", mcap)
    _cli("mismatch", "--model", EX / "siso_imc_model.toml", "--data", mcap, "--seed", 1, "--save", out)
    return out


def _drawn(rgb) -> bool:
    return vh.distinct_colours(rgb) > 250        # the welcome / loading screens have ~160


def photograph(setup, page, rrd: Path, app_id: str, blueprint, png: Path) -> None:
    rbl = rrd.with_suffix(f".{png.stem}.rbl")
    blueprint.save(app_id, str(rbl))
    with vh.ServedRecording(rrd, rbl) as srv:
        page.goto(srv.viewer_url)
        shot = page.shot_until(png, _drawn, timeout_s=180)
    print(f"{png.relative_to(ROOT)}: {'drawn' if _drawn(vh.load_rgb(png)) else 'NOT DRAWN'} in {shot.seconds:.0f} s")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=ROOT / "docs" / "images")
    p.add_argument("--only", choices=["demo", "te", "mismatch"], action="append")
    args = p.parse_args(argv)
    setup, why = vh.ensure_browser()
    if setup is None:
        print(f"cannot take screenshots: {why}", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    groups = args.only or ["demo", "te", "mismatch"]
    with tempfile.TemporaryDirectory() as tmp, vh.ViewerPage(setup, width=1400, height=900) as page:
        work = Path(tmp)
        if "demo" in groups:
            rrd, loops = demo_recording(work), ["harris", "tuned", "oscillating"]
            photograph(setup, page, rrd, "cpa-stream-demo", make_blueprint(loops, active_tab="oscillating"),
                       args.out / "demo-loop.png")
        if "te" in groups:
            rrd, loops = te_recording(work), [n for *_, n in TE_LOOPS]
            for tab, png in (("plant summary", "te-summary.png"), ("PI-reactor-P-IDV14", "te-loop.png")):
                photograph(setup, page, rrd, "cpa-stream-assess",
                           make_blueprint(loops, alarm_xi=TE_ALARM, active_tab=tab), args.out / png)
        if "mismatch" in groups:
            rrd = mismatch_recording(work)
            for tab, png in (("θ̂ y←u", "mismatch-theta.png"), ("gap: before / after", "mismatch-gap.png")):
                photograph(setup, page, rrd, "cpa-stream-mismatch", make_blueprint(
                    [], mismatch_pairs=[("y", "u")], active_tab=tab), args.out / png)
    return 0


if __name__ == "__main__":
    sys.exit(main())
