"""A batch run and a live run of the same samples cut the same windows, for any batch size.

Regression for issue 13 item 1: a contiguous batch longer than ``resync_samples``
(5 000 by default) was taken for a clock jump, so ``assess`` on a 12 000-row file
resynced and dropped the window being filled. Only a time stamp that leaves the
grid (a hole of more than ``resync_samples`` slots) is a jump.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as st

from cpa_stream.stream.alignment import LoopAligner
from cpa_stream.stream.window import SlidingWindows

SCALE = int(os.environ.get("CPA_FUZZ_SCALE", "1"))
ROOT = Path(__file__).resolve().parents[1]
LIVE_BATCH = 60          # what the recorder and the simulator publish per message


def _windows(t, signals: dict[str, np.ndarray], batch: int, *, window=500, hop=250, max_skew=5000):
    """Feed every signal in slices of ``batch`` samples, interleaved as a live source would."""
    roles = tuple(signals)
    al = LoopAligner("L", 1.0, roles, t0_s=0.0, reorder_samples=16, max_skew_samples=max_skew)
    sw = SlidingWindows("L", roles, window=window, hop=hop, max_order=4)
    snaps = []
    for lo in range(0, len(t), batch):
        for role in roles:
            for blk in al.add(role, t[lo : lo + batch], signals[role][lo : lo + batch]):
                snaps += sw.push(blk)
    for blk in al.flush():
        snaps += sw.push(blk)
    out = [(s.index, s.start_index, {r: s.values[r].tobytes() for r in roles}, s.invalid,
            None if s.ar_point is None else round(float(s.ar_point.sigma2), 9)) for s in snaps]
    return out, al.stats, sw.dropped


def _series(n: int, holes: list[tuple[int, int]], seed: int, roles=("y", "u")):
    rng = np.random.default_rng(seed)
    keep = np.ones(n, bool)
    for at, width in holes:
        keep[at % n : at % n + width] = False
    t = np.arange(n, dtype=float)[keep]
    return t, {r: rng.standard_normal(t.size) for r in roles}


_batch = st.integers(0, 6).flatmap(lambda e: st.integers(max(1, 10**e // 10 * (e > 0)), 10**e))


@settings(max_examples=30 * SCALE, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(n=st.one_of(st.integers(600, 5_000), st.integers(5_000, 14_000)), batch=_batch, seed=st.integers(0, 2**16),
       holes=st.lists(st.tuples(st.integers(0, 14_000), st.integers(1, 4_000)), max_size=3),
       two=st.booleans())
@example(n=12_000, batch=12_000, seed=0, holes=[], two=False)
@example(n=12_000, batch=10**6, seed=1, holes=[(3000, 2000)], two=True)
@pytest.mark.slow   # a property test over batch sizes 1..10**6
def test_any_batch_size_gives_the_live_windows(n, batch, seed, holes, two):
    # holes that add up to a resync_samples (5 000) stretch, or to that many empty slots inside one live
    # batch, are clock jumps by design (a resync): not what this property is about
    assume(sum(w for _, w in holes) < 5_000 - LIVE_BATCH)
    t, sig = _series(n, holes, seed, ("y", "u") if two else ("y",))
    if batch == 1 and t.size > 3000:              # one add per sample: keep the example cheap
        t, sig = t[:3000], {r: v[:3000] for r, v in sig.items()}
    live, live_stats, live_dropped = _windows(t, sig, LIVE_BATCH)
    got, stats, dropped = _windows(t, sig, batch)
    assert got == live
    assert stats.resyncs == live_stats.resyncs == 0 and dropped == live_dropped == 0
    assert dict(stats.late) == {} and dict(stats.gaps) == dict(live_stats.gaps)


@pytest.mark.parametrize("two", [False, True], ids=["y", "y+u"])
def test_a_million_sample_batch_is_not_a_clock_jump(two):
    t, sig = _series(1_000_000, [], 7, ("y", "u") if two else ("y",))
    live, _, _ = _windows(t, sig, 5_000, window=20_000, hop=20_000)
    got, stats, dropped = _windows(t, sig, 1_000_000, window=20_000, hop=20_000)
    assert len(got) == 50 and got == live
    assert stats.resyncs == 0 and dropped == 0 and dict(stats.late) == {}


def test_a_hole_past_resync_inside_one_batch_is_still_a_jump():
    al = LoopAligner("L", 1.0, ("y",), t0_s=0.0, reorder_samples=0, resync_samples=100)
    t = np.r_[np.arange(50.0), 1_000.0 + np.arange(50.0)]
    blocks = al.add("y", t, np.ones(t.size)) + al.flush()
    assert al.stats.resyncs == 1 and sum(len(b) for b in blocks) == 100 and blocks[-1].resync


def test_a_sparse_hostile_batch_cannot_build_a_giant_block():
    al = LoopAligner("L", 1.0, ("y",), t0_s=0.0, reorder_samples=0, resync_samples=100)
    t = np.arange(0.0, 100.0 * 1000, 100.0)          # 1 000 samples, 99 empty slots between each
    blocks = al.add("y", t, np.ones(t.size)) + al.flush()
    assert max(len(b) for b in blocks) <= 2 * t.size + 100 + 1
    assert al.stats.samples["y"] == 1000 and sum(int((b.status == 0).sum()) for b in blocks) == 1000


def _cli(*argv, cwd=None):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OPENBLAS_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, "-m", "cpa_stream.cli.main", *map(str, argv)], capture_output=True,
                          text=True, env=env, cwd=cwd, timeout=300)


@pytest.mark.parametrize(("window", "expected"), [(None, 1), (4000, 3)], ids=["whole-series", "window-4000"])
def test_assess_of_a_clean_12000_row_csv_keeps_every_window(tmp_path, window, expected):
    rng = np.random.default_rng(0)
    y = np.convolve(rng.standard_normal(12_000), [1, 0.5], mode="same")
    p = tmp_path / "clean.csv"
    p.write_text("t,y\n" + "\n".join(f"{k}.0,{v!r}" for k, v in enumerate(y.tolist())))
    out = tmp_path / "r.json"
    args = ["assess", p, "--column", "y", "--delay", 2, "--reps", 50, "--stationarity", "off", "--json", out, "--quiet"]
    r = _cli(*args, *(["--window", window] if window else []))
    assert r.returncode == 0, r.stderr
    assert "resync" not in r.stderr and "window_dropped" not in r.stderr
    wins = json.loads(out.read_text())["loops"][0]["windows"]
    assert len(wins) == expected and all(w["harris"] for w in wins)
