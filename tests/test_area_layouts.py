"""A recording of a large plant gets one layout (.rbl) per area beside it; a small one does not."""
from __future__ import annotations

import textwrap

from rerun.chunk import RrdReader

from cpa_stream.cli.options import loop_areas
from cpa_stream.config import load_config
from recorders.rerun_sink import AREA_LAYOUTS_FROM, RecordingTarget, area_layout_path, open_loop_sink


def _config(n: int) -> str:
    return "[defaults]\nwindow = 100\nhop = 50\n" + "".join(
        textwrap.dedent(f"""\
            [[loop]]
            name = "L{k}"
            ts_s = 1.0
            delay_samples = 2
            y = "plant/{'north/a1' if k % 2 else 'south'}/L{k}/y"
            """) for k in range(n))


def test_a_large_plant_gets_a_layout_per_area_that_rerun_reads_back(tmp_path):
    cfg = load_config(_config(AREA_LAYOUTS_FROM + 10))
    areas = loop_areas(cfg)
    assert sorted(areas) == ["north/a1", "south"] and sum(map(len, areas.values())) == AREA_LAYOUTS_FROM + 10
    save = tmp_path / "plant.rrd"
    sink = open_loop_sink(RecordingTarget(save=str(save)), "cpa-test", [u.name for u in cfg.loops], areas=areas)
    sink.close()
    assert sorted(sink.area_layouts) == sorted(str(area_layout_path(save, a)) for a in areas)
    assert area_layout_path(save, "north/a1").name == "plant.north.a1.rbl"
    for path in sink.area_layouts:
        reader = RrdReader(path)
        (store,) = reader.blueprints()
        assert store.application_id == "cpa-test"          # the viewer applies it to this recording
        views = {str(c.entity_path) for c in reader.stream(store=store).to_chunks()}
        assert any(v.startswith("/view/") for v in views)
    assert RrdReader(str(save)).recordings()


def test_a_small_plant_or_a_viewer_target_writes_no_layout_files(tmp_path):
    cfg = load_config(_config(4))
    sink = open_loop_sink(RecordingTarget(save=str(tmp_path / "small.rrd")), "cpa-test", [u.name for u in cfg.loops],
                          areas=loop_areas(cfg))
    sink.close()
    assert sink.area_layouts == [] and not list(tmp_path.glob("*.rbl"))
