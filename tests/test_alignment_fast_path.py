"""The aligner's in-order fast path gives what its general path gives, block for block and count for count."""
from __future__ import annotations

import numpy as np
import pytest

from cpa_stream.config import load_config
from cpa_stream.stream import Pipeline
from cpa_stream.stream.alignment import LoopAligner


def _run(batches, general: bool):
    al = LoopAligner("L", 1.0, ("y", "u"), t0_s=0.0, reorder_samples=3, max_skew_samples=40, resync_samples=50)
    if general:
        al._in_step = lambda k: False                  # force the general path
    out = []
    for role, t, v, q in batches:
        out += al.add(role, t, v, q)
    out += al.flush()
    blocks = [(b.start_index, b.resync, b.values.tobytes(), b.status.tobytes()) for b in out]
    st = al.stats
    return blocks, (dict(st.samples), dict(st.late), dict(st.duplicates), dict(st.gaps), dict(st.bad_quality),
                    dict(st.non_finite), st.resyncs, st.rows), al.notes


@pytest.mark.parametrize("seed", range(12))
def test_fast_path_equals_general_path(seed):
    rng = np.random.default_rng(seed)
    pos = {"y": 0, "u": 0}
    batches = []
    for _ in range(300):
        role = "y" if rng.random() < 0.5 else "u"
        n = int(rng.integers(1, 12))
        start = pos[role] + int(rng.choice([0, 0, 0, 1, 3, -2, 60]))   # in order, small gaps, late, jumps
        t = start + np.arange(n, dtype=float) + rng.uniform(-0.3, 0.3, n)
        if rng.random() < 0.1:
            t = t[::-1].copy()                                           # out of order inside the batch
        v = rng.standard_normal(n)
        v[rng.random(n) < 0.05] = np.nan
        q = rng.integers(0, 2, n) if rng.random() < 0.2 else None
        if q is not None:
            v[q != 0] = np.nan
        else:
            v[~np.isfinite(v)] = 0.0
        batches.append((role, t, v, q))
        pos[role] = max(pos[role], start + n)
    assert _run(batches, general=False) == _run(batches, general=True)


def test_totals_are_the_stats_without_the_loop_table():
    cfg = load_config('[defaults]\nwindow = 60\nhop = 30\nmax_order = 10\nstationarity = "off"\n'
                      '[[loop]]\nname = "L1"\nts_s = 1.0\ndelay_samples = 2\ny = "plant/a/L1/y"\n')
    with Pipeline(cfg, assess=lambda y, **kw: 0.0, mode="inline") as p:
        p.feed("plant/a/L1/y", (np.arange(100.0), np.ones(100)))
        p.feed("plant/a/L1/y", b"not json")
        stats, totals = p.stats(), p.totals()
    assert totals == {k: v for k, v in stats.items() if k != "loops"} and totals["samples_in"] == 100


def _one_signal(steps, reorder: int, use_run: bool):
    """A one-signal aligner fed ``steps``; in-step good runs through ``add_run`` when ``use_run``."""
    al = LoopAligner("L", 1.0, ("y",), t0_s=0.0, reorder_samples=reorder, max_skew_samples=reorder + 7,
                     resync_samples=30)
    out = []
    for k0, v, q in steps:
        if use_run and q is None and np.isfinite(v).all() and al.anchored and al.run_step(k0):
            out += al.add_run(k0, v)
        else:
            out += al.add("y", k0 + np.arange(v.size, dtype=float), v, q)
        if use_run and out and out[-1].all_good:
            assert not out[-1].status.any()
    out += al.flush()
    st = al.stats
    return ([(b.start_index, b.resync, b.all_good, b.values.tobytes(), b.status.tobytes()) for b in out],
            (dict(st.samples), dict(st.late), dict(st.duplicates), dict(st.gaps), dict(st.bad_quality),
             dict(st.non_finite), st.resyncs, st.rows), al.notes, al.pending_rows)


@pytest.mark.parametrize("seed", range(8))
def test_add_run_equals_add_samples(seed):
    """``add_run`` (the burst feed's path, its pending rows known good or looked at) gives ``add``'s blocks,
    with the pending buffer's start moving and compacting over many rows, holes, bad samples and resyncs."""
    rng = np.random.default_rng(100 + seed)
    reorder = int(rng.choice([0, 1, 4, 16]))
    steps, pos = [], 0
    for _ in range(400):
        n = int(rng.integers(1, 40))
        start = pos + int(rng.choice([0] * 12 + [1, 3, -2, 45]))      # mostly in step; holes, late, jumps
        v = rng.standard_normal(n)
        if rng.random() < 0.05:
            v[rng.integers(n)] = np.nan
        q = rng.integers(0, 2, n) if rng.random() < 0.05 else None
        steps.append((start, v, q))
        pos = max(pos, start + n)
    assert _one_signal(steps, reorder, True) == _one_signal(steps, reorder, False)
