"""cpa-stream snapshot: a recording's tabs as PNG pictures, drawn by Rerun's own web viewer in headless Chromium.

Examples::

    cpa-stream snapshot plant.rrd                                  # the tab it opens on -> plant.png
    cpa-stream snapshot plant.rrd --tab "plant summary" --tab FIC101 --out-dir pictures
    cpa-stream snapshot te.rrd --tab "plant summary=te-summary.png"

Each ``--tab NAME`` (a loop name, ``plant summary``, ``θ̂ y←u``, ``gap: before / after``,
``coverage``) is opened in the recording's own layout and photographed once the page
is drawn and still; ``NAME=FILE.png`` names the picture, otherwise it is
``<recording stem>-<tab>.png`` in ``--out-dir``. The viewer is served on 127.0.0.1
only. Needs ``chromium``, ``node`` and the npm package ``playwright-core``
(``--install-browser`` installs them: apt-get as root, npm).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cpa_stream.cli.contract import EXIT_BAD_INPUT, check_output_path, finish
from cpa_stream.errors import InvalidParameterError

__all__ = ["add_parser", "run", "parse_tab"]


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("snapshot", help="a recording's tabs as PNG pictures, seen in Rerun's web viewer",
                              description=__doc__.splitlines()[0],
                              epilog="\n".join(__doc__.splitlines()[2:8]).strip(),
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("recording", metavar="REC.rrd", help="a recording written by demo, watch, replay, assess or mismatch")
    p.add_argument("--tab", action="append", default=[], metavar="NAME[=FILE.png]",
                   help="a tab to photograph (repeatable; default: the tab the recording opens on)")
    p.add_argument("--out-dir", default=".", metavar="DIR", help="where the pictures go (default: here)")
    p.add_argument("--timeline", choices=["plant_time", "wall_time", "window"], default=None,
                   help="the timeline the named tabs are drawn on (default plant_time; wall_time where the "
                        "recording has receive times)")
    p.add_argument("--size", default="1400x900", metavar="WxH", help="browser window in pixels (default 1400x900)")
    p.add_argument("--timeout", type=float, default=180.0, metavar="SECONDS",
                   help="longest wait for one picture to be drawn (default 180)")
    p.add_argument("--install-browser", action="store_true",
                   help="install chromium, node and playwright-core when missing (apt-get as root, npm)")
    return p


def parse_tab(text: str, stem: str, out_dir: Path) -> tuple[str, Path]:
    """``"NAME=FILE.png"`` or ``"NAME"`` → ``(NAME, path)``."""
    from replay.viewer_snapshot import tab_file_name

    name, eq, file = text.rpartition("=") if text.endswith(".png") and "=" in text else (text, "", "")
    if not name.strip():
        raise InvalidParameterError(f"--tab: expected NAME or NAME=FILE.png, got {text!r}")
    return name, out_dir / (file if eq else f"{stem}-{tab_file_name(name)}.png")


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise InvalidParameterError(f"--size: expected WIDTHxHEIGHT in pixels, got {text!r}") from None
    if not (320 <= w <= 4000 and 240 <= h <= 4000):
        raise InvalidParameterError(f"--size: expected 320..4000 x 240..4000 pixels, got {text!r}")
    return w, h


def run(args: argparse.Namespace) -> int:
    from replay.viewer_browser import ensure_browser, install_hint
    from replay.viewer_snapshot import check_tabs, recording_layout, snapshot

    width, height = _size(args.size)
    if not args.timeout > 0:
        raise InvalidParameterError(f"--timeout: expected seconds > 0, got {args.timeout}")
    rec = Path(args.recording)
    layout = recording_layout(rec)
    out_dir = Path(args.out_dir)
    shots = [parse_tab(t, rec.stem, out_dir) for t in args.tab] or [(None, out_dir / f"{rec.stem}.png")]
    check_tabs(layout, [t for t, _ in shots if t is not None])
    if args.timeline and not args.tab:
        raise InvalidParameterError("--timeline: name the tab(s) to draw on it with --tab")
    for _, png in shots:
        check_output_path(str(png), "--tab/--out-dir")
    setup, why = ensure_browser(install=args.install_browser)
    if setup is None:
        print(f"cpa-stream snapshot: error: no browser to draw with ({why}); install: {install_hint()}",
              file=sys.stderr)
        return EXIT_BAD_INPUT
    lost = []
    for (tab, _), res in zip(shots, snapshot(rec, shots, setup, width=width, height=height, timeout_s=args.timeout,
                                             layout=layout, timeline=args.timeline)):
        what = tab or "the tab it opens on"
        print(f"cpa-stream snapshot: {what} -> {res.png} ({'drawn' if res.stable else 'NOT DRAWN'}, "
              f"{res.seconds:.0f} s)", file=sys.stderr)
        if not res.stable:
            lost.append(f"{what}: not drawn within {args.timeout:g} s (the picture shows what was there)")
    return finish("snapshot", lost)


if __name__ == "__main__":  # pragma: no cover
    from cpa_stream.cli.main import main

    sys.exit(main(["snapshot", *sys.argv[1:]]))
