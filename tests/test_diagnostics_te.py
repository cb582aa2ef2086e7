"""Diagnostics on the Tennessee Eastman reactor temperature loop (XMEAS 9 with XMV 10), rows 161:960.

Pins what the methods say on third-party data, failures included (docs/diagnostics.md):
at 3-minute samples the IDV(14) sticky-valve cycle is ~2.2 samples long, below what
the shape-based stiction tests can resolve, so they answer "undetermined" with the
reason instead of a verdict.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cpa_stream.diagnostics.diagnosis import diagnose_window
from cpa_stream.diagnostics.oscillation import detect_oscillation
from cpa_stream.assess.validity import check_validity

DATA = Path(__file__).parent / "data" / "tennessee-eastman"


@pytest.fixture(scope="module", params=["d00_te.dat", "d14_te.dat"])
def te(request):
    d = np.loadtxt(DATA / request.param)[160:960]
    return request.param, d[:, 8], d[:, 50]


def test_te_windows_are_valid_and_quantisation_is_seen(te):
    name, pv, op = te
    res = check_validity(pv, op=op, t=np.arange(pv.size) * 180.0, ts_s=180.0)
    assert res.assessable
    # the files keep 5 significant digits: XMEAS(9) ~ 120.40 moves in steps of 0.01
    assert ("quantised" in res.codes()) == (name == "d00_te.dat")


def test_idv14_cycle_is_at_the_nyquist_limit(te):
    name, pv, _ = te
    osc = detect_oscillation(120.40 - pv, ts_s=180.0)
    assert not osc.oscillating
    if name == "d14_te.dat":
        assert osc.period_samples == pytest.approx(2.2, abs=0.1) and "Nyquist" in osc.reason


def test_te_diagnosis_gives_a_reason_not_a_null(te):
    name, pv, op = te
    d = diagnose_window(pv, op=op, sp=np.full(pv.size, 120.40), name="TIC-XMEAS9", ts_s=180.0, delay_samples=2,
                        xi=28.0 if name == "d14_te.dat" else 1.21)
    assert d.assessable and d.items and all(i.message for i in d.items)
    if name == "d14_te.dat":   # not "retune: sluggish": the cycle is too fast to diagnose at 3-min samples
        assert d.codes()[0] == "fast_cycle" and "sluggish" not in d.codes()
        assert d.primary.startswith("sample faster")
    else:
        assert "fast_cycle" not in d.codes()
