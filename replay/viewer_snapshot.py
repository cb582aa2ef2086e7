"""Pictures of a recording as a user sees it: its tabs in Rerun's own web viewer, saved as PNG.

What ``cpa-stream snapshot REC.rrd --tab NAME`` does (and what made the README's and
docs/your-own-data.md's pictures):

1. :func:`recording_layout` reads the recording back (``rerun.chunk.RrdReader``) and
   finds what the writer laid out: the application id, the loops, their signal roles and
   the alarm ξ from the writer's own ``layout`` document (a recording of loops), else from
   the entities (``loops/<loop>/…`` in the order they were written, the alarm line's
   value), the mismatch pairs (``mismatch/<output>__<input>/…``) and a coverage study's methods;
2. :func:`make_blueprint` lays the same tabs out again with the asked tab active, and
   the recording's data (its recording store only) is copied into a scratch recording
   with that blueprint as its default: the recording's own blueprint, re-sent active to
   open on the worst loop, would win over a separate ``.rbl``; each picture gets its own
   application id, so no blueprint the page kept from the previous one applies;
3. :class:`~replay.viewer_browser.ServedRecording` serves it on 127.0.0.1 and
   :class:`~replay.viewer_browser.ViewerPage` takes a still frame once the page is drawn.

Examples
--------
>>> tab_file_name("θ̂ y←u"), tab_file_name("plant summary")
('theta-y-u', 'plant-summary')
"""
from __future__ import annotations

import math
import re
import tempfile
import unicodedata
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from cpa_stream.errors import ConfigError, DataFileError

from recorders.blueprints import LAYOUT, make_blueprint
from replay.rrd import active_tabs
from replay.viewer_browser import BrowserSetup, ServedRecording, ShotResult, ViewerPage, distinct_colours, load_rgb

__all__ = ["RecordingLayout", "recording_layout", "tab_file_name", "snapshot", "DRAWN_COLOURS"]

#: a drawn page has more distinct colours than this; the welcome / loading screens have ~160
DRAWN_COLOURS = 250


@dataclass(frozen=True)
class RecordingLayout:
    """What a cpa-stream recording holds, as :func:`make_blueprint` needs it."""

    application_id: str
    loops: tuple[str, ...] = ()
    signals: dict[str, frozenset[str]] = field(default_factory=dict)
    alarm_xi: float | None = None
    mismatch_pairs: tuple[tuple[str, str], ...] = ()
    validation_methods: tuple[str, ...] = ()
    areas: dict[str, tuple[str, ...]] | None = None   #: ``{area: loops}`` where the writer knew them

    def blueprint(self, active_tab: str | None = None, timeline: str | None = None):
        """The recording's layout with ``active_tab`` (a tab name) open on ``timeline`` (default ``plant_time``);
        ``ConfigError`` names the tabs there are."""
        return make_blueprint(list(self.loops), alarm_xi=self.alarm_xi, mismatch_pairs=list(self.mismatch_pairs),
                              validation_methods=list(self.validation_methods), active_tab=active_tab,
                              timeline=timeline, areas=self.areas,
                              signals={lp: set(r) for lp, r in self.signals.items()} if self.signals else None)


def _first_scalar(chunk) -> float | None:
    batch = chunk.to_record_batch()
    for name in batch.schema.names:
        if name.endswith("Scalars:scalars"):
            for v in batch.column(name).to_pylist():
                v = v[0] if isinstance(v, list) and v else v
                if isinstance(v, int | float) and math.isfinite(v):
                    return float(v)
    return None


def recording_layout(path: str | Path) -> RecordingLayout:
    """The layout of the cpa-stream recording at ``path`` (see the module docstring)."""
    from rerun.chunk import RrdReader

    if not Path(path).is_file():
        raise FileNotFoundError(f"no such recording: {path}")
    try:
        reader = RrdReader(str(path))
        stores = reader.recordings()
        # a loop recording's own layout document says everything: a large plant is not read chunk by chunk
        chunks = reader.stream().filter(content=f"+ /{LAYOUT}").to_chunks()
        if not any(_layout_document(c) for c in chunks):
            chunks = reader.stream().to_chunks()
    except Exception as exc:  # rerun raises its own (non-exported) error types
        raise DataFileError(f"{path}: not a readable .rrd recording ({exc})") from None
    if not stores:
        raise DataFileError(f"{path}: holds no recording")
    loops: dict[str, set[str]] = {}
    pairs: dict[tuple[str, str], None] = {}
    methods: dict[str, None] = {}
    alarm = None
    written = None
    for chunk in chunks:
        parts = str(chunk.entity_path).strip("/").split("/")
        if parts == [LAYOUT]:
            written = _layout_document(chunk)
        elif parts[0] == "loops" and len(parts) >= 3:
            roles = loops.setdefault(parts[1], set())
            if parts[2] == "signals" and len(parts) == 4:
                roles.add(parts[3])
            elif parts[2] == "xcorr" and len(parts) >= 4:
                roles.add(parts[3].rpartition("__")[2] or "ud")     # ε–dither data: a dithered loop
            elif parts[2:] == ["harris", "xi", "alarm"] and alarm is None:
                alarm = _first_scalar(chunk)
        elif parts[0] == "mismatch" and len(parts) >= 2 and "__" in parts[1]:
            out, _, inp = parts[1].partition("__")
            pairs[(out, inp)] = None
        elif parts[0] == "validation" and len(parts) == 3 and parts[1] == "coverage" and parts[2] != "nominal":
            methods[parts[2]] = None
    signals = {lp: frozenset(r) for lp, r in loops.items()} if any(loops.values()) else {}
    areas = None
    if written is not None:              # the writer's own arguments win over what the entities suggest
        loops = dict.fromkeys(written.get("loops") or loops)
        alarm = written.get("alarm_xi", alarm)
        roles = written.get("signals")
        signals = {} if roles is None else {lp: frozenset(r) for lp, r in roles.items()}
        if isinstance(written.get("areas"), dict):
            areas = {str(a): tuple(lps) for a, lps in written["areas"].items()}
    return RecordingLayout(stores[0].application_id, tuple(loops), signals, alarm, tuple(pairs), tuple(methods), areas)


def _layout_document(chunk) -> dict | None:
    import json

    batch = chunk.to_record_batch()
    for name in batch.schema.names:
        if name.endswith("TextDocument:text"):
            for text in batch.column(name).to_pylist():
                text = text[0] if isinstance(text, list) and text else text
                try:
                    doc = json.loads(text)
                except (TypeError, ValueError):
                    return None
                return doc if isinstance(doc, dict) else None
    return None


def tab_file_name(tab: str) -> str:
    """A file-name stem for a tab name: ASCII letters, digits and ``-`` (θ → theta)."""
    text = tab.replace("←", " ").replace("θ", "theta").replace("ξ", "xi").replace("η", "eta").replace("ε", "eps")
    text = unicodedata.normalize("NFKD", text).encode("ascii", "ignore").decode()
    return re.sub(r"[^A-Za-z0-9]+", "-", text).strip("-").lower() or "tab"


def snapshot(path: str | Path, shots: Sequence[tuple[str | None, str | Path]], setup: BrowserSetup, *,
             width: int = 1400, height: int = 900, timeout_s: float = 180.0,
             layout: RecordingLayout | None = None, timeline: str | None = None) -> list[ShotResult]:
    """Photograph ``path`` in the web viewer: one PNG per ``(tab, png)``; tab ``None`` is the tab the
    recording opens on (the last its blueprints make active, laid out again; a ``timeline`` needs a named tab). Returns one :class:`ShotResult` per picture (``stable`` False: never drawn and still)."""
    path = Path(path)
    layout = recording_layout(path) if layout is None else layout
    blueprints = {tab: layout.blueprint(tab, timeline) for tab, _ in shots if tab is not None}  # bad names fail first
    if any(tab is None for tab, _ in shots):
        # the tab the recording opens on, laid out again: a blueprint written before the viewer was told to
        # follow the latest time would play the timeline from its start and never give a still frame
        blueprints[None] = layout.blueprint(_opening_tab(path, layout))
    results = []
    with tempfile.TemporaryDirectory(prefix="cpa-snapshot-") as tmp, \
            ViewerPage(setup, width=width, height=height) as page:
        for k, (tab, png) in enumerate(shots):
            served = Path(tmp) / f"tab{k}.rrd"
            _copy_with_blueprint(path, served, f"{layout.application_id}-snapshot-{k}", blueprints[tab])
            with ServedRecording(served, log_path=Path(tmp) / f"rerun{k}.log") as srv:
                page.goto(srv.viewer_url)
                shot = page.shot_until(png, lambda rgb: distinct_colours(rgb) > DRAWN_COLOURS, timeout_s=timeout_s)
            drawn = shot.stable and distinct_colours(load_rgb(shot.png)) > DRAWN_COLOURS
            results.append(ShotResult(shot.png, drawn, shot.seconds, shot.page_errors))
    return results


def _opening_tab(path: Path, layout: RecordingLayout) -> str | None:
    """The last tab the recording's blueprints make active, when the layout has it (else the default)."""
    for tab in reversed(active_tabs(path)):
        try:
            layout.blueprint(tab)
        except ConfigError:
            continue
        return tab
    return None


def _copy_with_blueprint(src: Path, dst: Path, application_id: str, blueprint) -> None:
    """The recording store of ``src`` into ``dst``, under ``application_id`` with ``blueprint`` as its default."""
    import rerun as rr
    from rerun.chunk import RrdReader

    rec = rr.RecordingStream(application_id, recording_id=RrdReader(str(src)).recordings()[0].recording_id)
    rec.save(str(dst), default_blueprint=blueprint)
    rec.send_chunks(RrdReader(str(src)).stream())
    rec.flush()
    rec.disconnect()


def check_tabs(layout: RecordingLayout, tabs: Sequence[str]) -> None:
    """``ConfigError`` naming the recording's tabs when one of ``tabs`` is not among them."""
    for tab in tabs:
        try:
            layout.blueprint(tab)
        except ConfigError as exc:
            hint = ""
            area = next((a for a, lps in (layout.areas or {}).items() if tab in lps), None)
            if area is not None:     # a large plant opens on its overview: its loops' tabs are in the area copies
                hint = (f" (a recording of {len(layout.loops)} loops opens on the plant overview; write the loop's "
                        f"area with `cpa-stream area RECORDING {area}` and photograph that)")
            raise ConfigError(f"--tab: {exc}".replace("active_tab: ", "") + hint) from None
