"""Regenerate the pictures of the README and docs/your-own-data.md with the user's own commands.

    python docs/screenshots.py             # every picture; ~15-30 min on 2 busy cores (software WebGL)
    python docs/screenshots.py --only te   # one group: te | demo | mismatch | own-data

Nothing here draws: each group is the commands a user types (printed as they run),
ending in ``cpa-stream snapshot``, which opens the recording's tabs in Rerun's own
web viewer (headless Chromium, served on 127.0.0.1) and saves them as PNG. Nothing
is edited by hand.
"""
from __future__ import annotations

import argparse
import os
import shlex
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
IMAGES = ROOT / "docs" / "images"

#: group -> commands (``{work}``: a scratch folder, ``{images}``: docs/images); what the README and the page show
GROUPS: dict[str, list[str]] = {
    "te": [
        "cpa-stream assess tests/data/tennessee-eastman/d14_te.dat --config examples/tennessee-eastman.toml"
        " --ts 180 --rows 161:960 --save {work}/te.rrd --quiet",
        "cpa-stream snapshot {work}/te.rrd --tab 'plant summary=te-summary.png' --tab 'PI-reactor-P=te-loop.png'"
        " --out-dir {images}",
    ],
    "demo": [
        "cpa-stream demo --seed 1 --out {work}/demo.rrd",
        "cpa-stream snapshot {work}/demo.rrd --tab oscillating=demo-loop.png --out-dir {images}",
    ],
    "mismatch": [
        "cpa-stream simulate --model examples/siso_imc_model.toml --plant examples/siso_imc_plant.toml"
        " --duration 3000 --seed 4 --mcap {work}/siso.mcap",
        "cpa-stream mismatch --model examples/siso_imc_model.toml --data {work}/siso.mcap --seed 1"
        " --save {work}/mismatch.rrd",
        "cpa-stream snapshot {work}/mismatch.rrd --tab 'θ̂ y←u=mismatch-theta.png'"
        " --tab 'gap: before / after=mismatch-gap.png' --out-dir {images}",
    ],
    "own-data": [   # docs/your-own-data.md, step by step
        "cpa-stream simulate harris-example --loop FIC101 --duration 2000 --seed 1 --mcap {work}/plant.mcap",
        "cpa-stream init {work}/plant.mcap > {work}/loops.toml",
        "cpa-stream replay {work}/plant.mcap --config {work}/loops.toml --signals --save {work}/plant.rrd",
        "cpa-stream snapshot {work}/plant.rrd --tab 'plant summary=own-data-summary.png'"
        " --tab FIC101=own-data-loop.png --out-dir {images}",
    ],
}


def run(command: str, work: Path, images: Path, timeout_s: float) -> None:
    line = command.format(work=work, images=images)
    print(f"$ {line}", flush=True)
    argv, stdout = shlex.split(line), None
    if len(argv) > 2 and argv[-2] == ">":          # the one redirection the pages use: init > loops.toml
        argv, stdout = argv[:-2], argv[-1]
    if argv[0] == "cpa-stream":
        argv = [sys.executable, "-m", "cpa_stream.cli.main", *argv[1:]]
        if argv[3] == "snapshot" and "--timeout" not in argv:
            argv += ["--timeout", f"{timeout_s:g}"]
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "RERUN_ANALYTICS": "false"}
    if stdout is None:
        subprocess.run(argv, check=True, cwd=ROOT, env=env)
        return
    with open(stdout, "w") as out:
        subprocess.run(argv, check=True, cwd=ROOT, env=env, stdout=out)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=IMAGES, help="where the pictures go (default docs/images)")
    p.add_argument("--only", choices=list(GROUPS), action="append", help="one group (repeatable)")
    p.add_argument("--timeout", type=float, default=600.0, help="longest wait for one picture (default 600 s)")
    args = p.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="cpa-screenshots-") as tmp:
        for group in args.only or list(GROUPS):
            for command in GROUPS[group]:
                run(command, Path(tmp), args.out.resolve(), args.timeout)
    return 0


if __name__ == "__main__":
    sys.exit(main())
