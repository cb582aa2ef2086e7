"""Per-window validity checks: each bad-data pattern gives its code and a one-line reason."""
from __future__ import annotations

import json

import numpy as np
import pytest

from cpa_stream.assess.validity import check_validity
from cpa_stream.errors import InvalidParameterError

RNG = np.random.default_rng(7)
CLEAN = np.cumsum(RNG.standard_normal(1000)) * 0.05 + RNG.standard_normal(1000)


def test_clean_window_has_no_findings():
    res = check_validity(CLEAN, op=RNG.standard_normal(1000) + 50, t=np.arange(1000) * 10.0)
    assert res.findings == () and res.assessable and res.reason == ""


@pytest.mark.parametrize("value", [3.5e-44, 0.0, -1e-40])
def test_dead_tag(value):
    res = check_validity(np.full(300, value))
    assert res.codes() == ("dead_value",) and not res.assessable
    assert res.reason.startswith("dead tag")


def test_frozen_and_near_constant():
    assert check_validity(np.full(300, 42.5)).codes() == ("frozen",)
    assert check_validity(np.full(300, 42.5) + 1e-12 * np.arange(300) / 300).codes() == ("frozen",)
    assert check_validity(np.r_[np.full(700, 3.0), CLEAN[:300]]).codes()[0] == "frozen_span"


def test_compression_repeated_values():
    held = np.repeat(CLEAN[::4], 4)                       # a sample-and-hold historian export
    res = check_validity(held)
    f = {x.code: x for x in res.findings}
    assert f["compressed"].value == pytest.approx(0.75, abs=0.01) and res.assessable


def test_interpolated_between_compressed_points():
    x = np.interp(np.arange(1000), np.arange(0, 1000, 10), CLEAN[::10])
    assert "interpolated" in check_validity(x).codes()


def test_quantised():
    res = check_validity(np.round(CLEAN / 2) * 2)
    assert "quantised" in res.codes()


def test_op_saturation_given_and_inferred():
    op = np.clip(RNG.standard_normal(1000) * 10 + 90, 0, 100)   # ~16 % at 100
    f = check_validity(CLEAN, op=op, op_limits=(0, 100)).findings
    assert [x.code for x in f] == ["op_saturated"] and f[0].severity == "warning"
    wound_up = np.r_[RNG.standard_normal(200) + 50, np.full(800, 80.0)]
    res = check_validity(np.full(1000, 0.01) + 1e-3 * RNG.standard_normal(1000), op=wound_up)
    assert "op_saturated" in res.codes() and res.reason.startswith("not controlling: OP at its high limit 80")
    stuck = check_validity(CLEAN, op=np.full(1000, 100.0))          # one value all window: no side to name
    assert [x.code for x in stuck.findings if x.code == "op_saturated"] == ["op_saturated"]
    assert stuck.reason.startswith("not controlling: OP constant at 100 for the whole window")
    assert "low limit" not in stuck.reason


def test_spikes_counted():
    x = CLEAN.copy()
    x[[100, 500, 900]] += 40
    f = {x.code: x for x in check_validity(x).findings}
    assert f["spikes"].value == 3


def test_time_stamps():
    t = np.insert(np.arange(1000) * 10.0, 10, 90.0)[:1000]   # one stamp written twice
    t[500:] += 30.0                                        # 3 samples missing
    f = {x.code: x for x in check_validity(CLEAN, t=t).findings}
    assert f["duplicate_stamps"].value == 1 and f["missing_stamps"].value == 3
    t2 = np.arange(1000.0)
    t2[300] = 5.0
    assert not check_validity(CLEAN, t=t2).assessable


def test_nonfinite_share():
    x = CLEAN.copy()
    x[:10] = np.nan
    res = check_validity(x)
    assert res.codes()[0] == "nonfinite" and not res.assessable
    assert check_validity(x, max_nonfinite_share=0.05).assessable


def test_to_dict_json_safe_and_errors():
    d = check_validity(np.full(50, 1.0)).to_dict()
    assert json.loads(json.dumps(d, allow_nan=False)) == d
    with pytest.raises(InvalidParameterError, match="unknown"):
        check_validity(CLEAN, frozen_rtoll=1)
    with pytest.raises(InvalidParameterError, match="like y"):
        check_validity(CLEAN, op=np.zeros(3))
