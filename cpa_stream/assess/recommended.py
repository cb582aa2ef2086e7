"""The interval each window record names as its own (``harris.method``, ``settling_time.method``).

Chosen from the validation panel (``docs/validation.md#the-default-and-why``), not from
one loop; the viewer draws it and the verdict uses it. A run that did not
compute the recommended method names the first of a fixed fallback order.
Kept apart from :mod:`cpa_stream.assess.intervals` so that :mod:`cpa_stream.assess.results`
can use it without importing the interval code.

Examples
--------
>>> recommended_method({"normal": (1.0, 2.0)}, "xi")
'normal'
"""
from __future__ import annotations

__all__ = ["RECOMMENDED", "recommended_method"]

#: recommended interval method per statistic
RECOMMENDED: dict[str, str] = {"xi": "basic_log", "eta": "basic_log", "settling_time": "bc_percentile"}
_FALLBACK = ("bc_percentile", "percentile", "normal")


def recommended_method(ci, statistic: str) -> str | None:
    """The recommended method of ``statistic`` if ``ci`` (a mapping keyed by method) has it, else a fallback."""
    for m in (RECOMMENDED.get(statistic), *_FALLBACK):
        if m is not None and m in ci:
            return m
    return next(iter(ci), None)
