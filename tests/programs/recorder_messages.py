"""The recorder tests' messages, shared by ``tests/test_recorder.py`` and ``recorder_publisher.py``.

A module of its own so the publisher child imports only this (and the payload encoder), not
the test module with everything it imports.
"""
from __future__ import annotations

from cpa_stream.payload import encode_samples

TOPICS = ("plant/area1/FIC101/y", "plant/area1/FIC101/u")


def payload(i: int) -> bytes:
    """The i-th test message: unique bytes, plant time i/10 s."""
    return encode_samples([i / 10, i / 10 + 0.05], [i * 1.5, -i * 0.25])
