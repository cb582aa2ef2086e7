"""Grid alignment: jitter, gaps, NaN, bad quality, out-of-order, late, duplicates, skew bound, resync, grid start."""
from __future__ import annotations

import numpy as np
import pytest

from cpa_stream.errors import InvalidParameterError, PayloadError
from cpa_stream.stream.alignment import (
    BAD_QUALITY,
    GOOD,
    MISSING,
    NON_FINITE,
    LoopAligner,
)


def _collect(blocks):
    """Concatenate emitted blocks and check they are consecutive."""
    assert blocks, "nothing emitted"
    for a, b in zip(blocks, blocks[1:]):
        assert b.start_index == a.start_index + len(a)
    return (blocks[0].start_index, np.concatenate([b.values for b in blocks], axis=1),
            np.concatenate([b.status for b in blocks], axis=1))


@pytest.mark.parametrize("t0_s, jitter", [(10.0, 0.249), (None, 0.124)], ids=["configured-t0", "first-sample-t0"])
def test_jitter_up_to_half_sample_lands_on_the_grid(t0_s, jitter):
    # ts/2 = 0.25 s around the true grid; anchored on a jittered first sample, the margin halves
    rng = np.random.default_rng(0)
    k = np.arange(400)
    t = 10.0 + k * 0.5 + rng.uniform(-jitter, jitter, k.size)
    al = LoopAligner("L", 0.5, ("y",), t0_s=t0_s, reorder_samples=0)
    blocks = al.add("y", t, k.astype(float)) + al.flush()
    start, vals, stat = _collect(blocks)
    assert start == 0 and (stat == GOOD).all()
    np.testing.assert_array_equal(vals[0], k)              # every value in its own slot
    assert blocks[0].times_s[1] == pytest.approx((t0_s or t[0]) + 0.5)
    assert al.stats.duplicates["y"] == 0 and al.stats.gaps["y"] == 0


def test_jitter_beyond_half_sample_is_a_duplicate_and_a_gap_not_a_shift():
    al = LoopAligner("L", 1.0, ("y",), t0_s=0.0, reorder_samples=0)
    _, vals, stat = _collect(al.add("y", [0.0, 1.0, 1.6, 3.0], [0, 1, 2, 3.0]) + al.flush())
    assert stat[0].tolist() == [GOOD, GOOD, GOOD, GOOD] and vals[0].tolist() == [0, 1, 2, 3]
    al = LoopAligner("L", 1.0, ("y",), t0_s=0.0, reorder_samples=0)
    _, vals, stat = _collect(al.add("y", [0.0, 1.0, 1.4, 3.0], [0, 1, 2, 3.0]) + al.flush())
    assert stat[0].tolist() == [GOOD, GOOD, MISSING, GOOD] and al.stats.duplicates["y"] == 1


def test_gaps_nan_and_bad_quality_are_marked_not_interpolated():
    al = LoopAligner("L", 1.0, ("y",), reorder_samples=0)
    t = np.array([0, 1, 2, 4, 5, 6, 7.0])                 # slot 3 missing
    v = np.array([1, 2, np.nan, 4, 5, 6, 7.0])            # slot 2 non-finite
    q = np.array([0, 0, 0, 0, 3, 0, 0])                   # slot 5 bad quality
    _, vals, stat = _collect(al.add("y", t, v, q) + al.flush())
    assert stat[0].tolist() == [GOOD, GOOD, NON_FINITE, MISSING, GOOD, BAD_QUALITY, GOOD, GOOD]
    assert np.isnan(vals[0, [2, 3, 5]]).all()             # no value invented or kept for bad slots
    assert vals[0, [0, 1, 4, 6, 7]].tolist() == [1, 2, 4, 6, 7]
    assert (al.stats.gaps["y"], al.stats.non_finite["y"], al.stats.bad_quality["y"]) == (1, 1, 1)


def test_out_of_order_within_horizon_is_put_in_place_late_is_counted():
    al = LoopAligner("L", 1.0, ("y",), reorder_samples=6)
    out = al.add("y", [0, 1, 2, 4, 5, 6, 7, 8], [0, 1, 2, 4, 5, 6, 7, 8])
    out += al.add("y", [3.0], [3.0])                        # rows <= 8 - 6 final: slot 3 still open
    assert al.stats.late["y"] == 0
    out += al.add("y", [9, 10, 11, 12], [9, 10, 11, 12])
    out += al.add("y", [1.0], [99.0])                       # slot 1 is final already: late
    assert al.stats.late["y"] == 1 and al.notes[-1]["kind"] == "late"
    _, vals, stat = _collect(out + al.flush())
    assert vals[0].tolist() == list(range(13)) and (stat == GOOD).all()


def test_duplicates_keep_first_in_batch_and_across_batches():
    al = LoopAligner("L", 1.0, ("y",), reorder_samples=5)
    out = al.add("y", [0, 1, 1.1, 2], [10, 11, 99, 12])    # 1.1 → slot 1 again
    out += al.add("y", [2.2, 3], [98, 13])                  # slot 2 again, next batch
    assert al.stats.duplicates["y"] == 2
    assert [n["kind"] for n in al.notes] == ["duplicate", "duplicate"]
    _, vals, _ = _collect(out + al.flush())
    assert vals[0].tolist() == [10, 11, 12, 13]


def test_rows_wait_for_all_signals_then_skew_bound_releases_them():
    al = LoopAligner("L", 1.0, ("y", "u"), reorder_samples=0, max_skew_samples=50)
    assert al.add("y", np.arange(40.0), np.arange(40.0)) == []   # u not seen yet: held
    assert al.pending_rows == 40
    blocks = al.add("u", np.arange(10.0), np.arange(10.0))
    assert _collect(blocks)[2].shape[1] == 10                  # rows final once both passed them
    blocks = al.add("y", np.arange(40.0, 70.0), np.arange(40.0, 70.0))
    blocks += al.add("y", np.arange(70.0, 100.0), np.arange(70.0, 100.0))
    start, vals, stat = _collect(blocks)                       # u stalled: the skew bound releases rows
    assert start == 10 and start + vals.shape[1] - 1 == 99 - 50
    assert (stat[1] == MISSING).all() and (stat[0] == GOOD).all()
    assert al.pending_rows <= 51                               # memory bound


def test_batched_signals_with_different_batch_sizes_align_identically():
    rng = np.random.default_rng(1)
    t = np.arange(500.0)
    y, u = rng.standard_normal(500), rng.standard_normal(500)

    def run(by, bu):
        al = LoopAligner("L", 1.0, ("y", "u"), t0_s=0.0, reorder_samples=2, max_skew_samples=600)
        out = []
        iy = iu = 0
        while iy < 500 or iu < 500:
            if iy < 500:
                out += al.add("y", t[iy : iy + by], y[iy : iy + by]); iy += by
            if iu < 500:
                out += al.add("u", t[iu : iu + bu], u[iu : iu + bu]); iu += bu
        return _collect(out + al.flush())

    a, b = run(1, 1), run(100, 37)
    assert a[0] == b[0] and np.array_equal(a[1], b[1]) and np.array_equal(a[2], b[2])
    assert np.array_equal(a[1], np.vstack([y, u]))


def test_clock_jump_resyncs_without_building_a_huge_block():
    al = LoopAligner("L", 1.0, ("y",), reorder_samples=0, max_skew_samples=10, resync_samples=100)
    out = al.add("y", np.arange(20.0), np.ones(20))
    out2 = al.add("y", 1e6 + np.arange(5.0), np.ones(5))
    blocks = out + out2 + al.flush()
    assert sum(len(b) for b in blocks) == 25                   # no million-row block of NaN
    assert blocks[-1].resync and blocks[-1].start_index == 1_000_000
    assert al.stats.resyncs == 1 and al.stats.gaps["y"] == 1_000_000 - 20
    assert any(n["kind"] == "resync" for n in al.notes)


def test_samples_before_the_anchor_are_late():
    al = LoopAligner("L", 1.0, ("y",), reorder_samples=0)
    al.add("y", [5.0, 6.0], [1.0, 2.0])
    al.add("y", [3.0], [0.0])
    assert al.stats.late["y"] == 1


# ---------------------------------------------------------------- grid start


@pytest.mark.parametrize("offset", [37, 12_345], ids=["within-resync", "beyond-resync"])
def test_with_t0_the_grid_starts_at_the_first_samples_slot_without_gaps(offset):
    al = LoopAligner("L", 0.5, ("y", "u"), t0_s=100.0, reorder_samples=0, resync_samples=1000)
    t = 100.0 + (offset + np.arange(50)) * 0.5
    blocks = al.add("y", t, np.ones(50)) + al.add("u", t, np.ones(50)) + al.flush()
    start, vals, stat = _collect(blocks)
    assert start == offset and vals.shape == (2, 50) and (stat == GOOD).all()      # absolute slot, no gap rows
    assert al.stats.gaps == {} and al.stats.resyncs == 0 and not blocks[0].resync and al.stats.rows == 50
    assert blocks[0].times_s[0] == t[0]


def test_a_gap_after_the_first_sample_is_still_a_gap():
    al = LoopAligner("L", 1.0, ("y",), t0_s=0.0, reorder_samples=0)
    blocks = al.add("y", [500.0, 501.0, 504.0], [1.0, 2.0, 3.0]) + al.flush()
    start, _, stat = _collect(blocks)
    assert start == 500 and stat[0].tolist() == [GOOD, GOOD, MISSING, MISSING, GOOD] and al.stats.gaps["y"] == 2


def test_another_signals_earlier_samples_move_the_start_back_until_a_row_is_final():
    al = LoopAligner("L", 1.0, ("y", "u"), t0_s=0.0, reorder_samples=2, max_skew_samples=600)
    out = al.add("y", 300.0 + np.arange(10), np.arange(10.0))
    out += al.add("u", 295.0 + np.arange(15), np.arange(15.0))      # u's history reaches 5 slots further back
    start, vals, stat = _collect(out + al.flush())
    assert start == 295 and al.stats.late == {} and al.stats.gaps == {"y": 5}    # y's 5 missing rows are gaps
    assert stat[0, :5].tolist() == [MISSING] * 5 and vals[1].tolist() == list(range(15))
    al.add("u", [200.0], [0.0])                                     # rows are final now: late, not a new start
    assert al.stats.late["u"] == 1


def test_samples_before_a_configured_anchor_are_still_late():
    al = LoopAligner("L", 1.0, ("y",), t0_s=10.0, reorder_samples=0)
    blocks = al.add("y", [7.0, 8.0, 10.0, 11.0], [1.0, 1.0, 1.0, 1.0]) + al.flush()
    assert blocks[0].start_index == 0 and al.stats.late["y"] == 2 and al.stats.gaps == {}


def test_without_t0_the_first_sample_is_slot_zero_as_before():
    al = LoopAligner("L", 1.0, ("y", "u"), reorder_samples=0)
    out = al.add("y", [50.0, 51.0, 52.0], [1.0, 2.0, 3.0]) + al.add("u", [48.0, 49.0, 50.0, 52.0], [1.0] * 4)
    start, _, stat = _collect(out + al.flush())
    assert (start, al.t0_s, al.stats.late["u"]) == (0, 50.0, 2) and stat[1].tolist() == [GOOD, MISSING, GOOD]


@pytest.mark.parametrize(
    "call, exc, match",
    [
        (lambda: LoopAligner("L", 0.0, ("y",)), InvalidParameterError, r"ts_s: expected a sample time > 0 seconds, got 0.0"),
        (lambda: LoopAligner("L", 1.0, ("y",), reorder_samples=5, max_skew_samples=2), InvalidParameterError,
         r"max_skew_samples \(2\) must be >= reorder_samples \(5\)"),
        (lambda: LoopAligner("L", 1.0, ("y",)).add("u", [0.0], [1.0]), InvalidParameterError,
         r"role: expected one of \('y',\), got 'u'"),
        (lambda: LoopAligner("L", 1.0, ("y",)).add("y", [0.0, 1.0], [1.0]), PayloadError,
         r"samples: t, v \(and q\) must be 1-D and equally long, got \(2,\), \(1,\)"),
        (lambda: LoopAligner("L", 1.0, ("y",)).add("y", [0.0, np.nan], [1.0, 2.0]), PayloadError,
         r"samples: 1 non-finite time stamp\(s\)"),
    ],
)
def test_errors(call, exc, match):
    with pytest.raises(exc, match=match):
        call()
