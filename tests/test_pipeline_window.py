"""Window/hop bookkeeping: window k covers grid [k·H, k·H + N), independent of batching; AR point per window."""
from __future__ import annotations

import numpy as np
import pytest

from cpa_stream.models.ar import fit_ar
from cpa_stream.errors import InvalidParameterError
from cpa_stream.stream.alignment import GOOD, MISSING, AlignedBlock
from cpa_stream.stream.window import SlidingWindows


def _block(start, y, status=None, resync=False, roles=("y",)):
    y = np.atleast_2d(y)
    st = np.zeros(y.shape, np.int8) if status is None else np.atleast_2d(status).astype(np.int8)
    return AlignedBlock("L", roles, start, 100.0, 0.5, y, st, resync=resync)


@pytest.mark.parametrize("sizes", [[1000], [1] * 1000, [333, 1, 250, 416]], ids=["one", "ones", "mixed"])
def test_window_k_covers_k_hop_to_k_hop_plus_n(sizes):
    y = np.random.default_rng(0).standard_normal(1000)
    sw = SlidingWindows("L", ("y",), window=200, hop=75, max_order=3, ar_order=3)
    wins, pos = [], 0
    for s in sizes:
        wins += sw.push(_block(pos, y[pos : pos + s]))
        pos += s
    assert [w.index for w in wins] == list(range((1000 - 200) // 75 + 1))
    for w in wins:
        assert w.start_index == w.index * 75 and w.n == 200
        np.testing.assert_array_equal(w.values["y"], y[w.start_index : w.start_index + 200])
        assert w.start_s == 100.0 + 0.5 * w.start_index and w.end_s == w.start_s + 100.0
        np.testing.assert_allclose(w.ar_point.ar, fit_ar(w.values["y"], 3).ar[0], atol=1e-10)
    assert sw.emitted == len(wins)


def test_invalid_rows_are_counted_and_block_the_ar_point():
    y = np.random.default_rng(1).standard_normal(300)
    st = np.zeros(300, np.int8)
    y[120], st[120] = np.nan, MISSING
    sw = SlidingWindows("L", ("y",), window=100, hop=50, max_order=2, ar_order=2)
    wins = sw.push(_block(0, y, st))
    bad = {w.index for w in wins if w.invalid}
    assert bad == {1, 2}                                    # windows [50,150) and [100,200) hold row 120
    for w in wins:
        assert w.complete(("y",)) == (w.index not in bad)
        assert (w.ar_point is None) == (w.index in bad)
    assert wins[1].invalid == {"y": {"gap": 1}} and "missing" in wins[1].ar_note


def test_first_block_not_at_zero_and_resync_restart_the_schedule():
    y = np.random.default_rng(2).standard_normal(2000)
    sw = SlidingWindows("L", ("y",), window=100, hop=40, max_order=2)
    wins = sw.push(_block(30, y[:200]))                     # first window at ceil(30/40)*40 = 40
    assert [w.start_index for w in wins] == [40, 80, 120]
    wins = sw.push(_block(1000, y[200:400], resync=True))   # jump: dropped partial window, restart at 1000
    assert sw.dropped == 1 and [w.start_index for w in wins][:2] == [1000, 1040]
    np.testing.assert_array_equal(wins[0].values["y"], y[200:300])


def test_multi_role_snapshots_copy_each_signal():
    rng = np.random.default_rng(3)
    vals = rng.standard_normal((2, 120))
    st = np.zeros((2, 120), np.int8)
    st[1, 5] = MISSING
    sw = SlidingWindows("L", ("y", "u"), window=60, hop=60, max_order=2)
    wins = sw.push(_block(0, vals, st, roles=("y", "u")))
    assert len(wins) == 2 and wins[0].invalid == {"u": {"gap": 1}}
    assert wins[0].complete(("y",)) and not wins[0].complete(("y", "u"))
    assert wins[0].ar_point is not None                     # AR follows y only


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: SlidingWindows("L", ("y",), window=100, hop=101), r"hop: expected 1 <= hop <= window \(100\), got 101"),
        (lambda: SlidingWindows("L", ("y",), window=100, hop=10).push(_block(0, np.zeros((2, 5)), roles=("y", "u"))),
         r"block roles \('y', 'u'\) differ from the windows' roles \('y',\)"),
    ],
)
def test_errors(call, match):
    with pytest.raises(InvalidParameterError, match=match):
        call()
