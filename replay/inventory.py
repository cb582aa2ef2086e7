"""What a record holds before anyone assesses it: topics or columns, counts, time range, sample time.

:func:`inventory` reads an MCAP log (every message, through the damage-tolerant
reader of :mod:`replay.mcap_log`) or a tabular file (:mod:`replay.tabular`) and
returns a :class:`Inventory`: one :class:`SignalInfo` per topic / column with its
message and sample counts, first and last time stamp, and the median sample time
(the ``ts_s`` a loop configuration needs). ``cpa-stream info`` prints it and
``cpa-stream init`` turns it into a loop configuration.

Examples
--------
>>> import os, tempfile
>>> import numpy as np
>>> p = os.path.join(tempfile.mkdtemp(), "x.csv")
>>> _ = open(p, "w").write("t,FIC1.PV,FIC1.OP\\n" + "".join(f"{k},{k % 3},{k % 5}\\n" for k in range(10)))
>>> inv = inventory(p)
>>> [(s.name, s.samples, s.ts_s) for s in inv.signals]
[('FIC1.PV', 10, 1.0), ('FIC1.OP', 10, 1.0)]
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["SignalInfo", "Inventory", "inventory"]


@dataclass(frozen=True)
class SignalInfo:
    """One topic (MCAP) or column (tabular file)."""

    name: str
    messages: int
    samples: int
    t_first: float | None
    t_last: float | None
    ts_s: float | None
    values: np.ndarray = field(repr=False, compare=False, default_factory=lambda: np.empty(0))

    def to_dict(self) -> dict[str, Any]:
        fin = lambda x: None if x is None or not math.isfinite(x) else float(x)  # noqa: E731
        return {"name": self.name, "messages": self.messages, "samples": self.samples, "t_first": fin(self.t_first),
                "t_last": fin(self.t_last), "ts_s": fin(self.ts_s)}


@dataclass(frozen=True)
class Inventory:
    """Every signal of one file, and what reading it lost."""

    path: str
    format: str
    signals: tuple[SignalInfo, ...]
    damage: tuple[str, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        return {"path": self.path, "format": self.format, "signals": [s.to_dict() for s in self.signals],
                "damage": list(self.damage)}


def _median_step(t: np.ndarray) -> float | None:
    steps = np.diff(np.unique(t))
    return float(np.median(steps)) if steps.size else None


def inventory(path: str | Path, *, time_zone: str | None = None) -> Inventory:
    """The :class:`Inventory` of an MCAP log or a CSV / whitespace / Parquet file.

    ``time_zone``: the wall clock of a table's stamps without offset (:func:`replay.tabular.read_table`).
    """
    path = str(path)
    if path.endswith(".mcap"):
        return _mcap(path)
    from replay.tabular import read_table

    table = read_table(path, time_zone=time_zone)
    t = table.t if table.t is not None else None
    ts = None if t is None else _median_step(t)
    signals = tuple(SignalInfo(name, 1, int(v.size), None if t is None else float(t[0]),
                               None if t is None else float(t[-1]), ts, v)
                    for name, v in table.columns.items())
    damage = tuple(table.losses())
    return Inventory(path, table.format, signals, damage)


def _mcap(path: str) -> Inventory:
    from replay.mcap_log import iter_samples

    messages: dict[str, int] = {}
    times: dict[str, list[np.ndarray]] = {}
    values: dict[str, list[np.ndarray]] = {}
    it = iter_samples(path)
    for topic, _log_ns, s in it:
        messages[topic] = messages.get(topic, 0) + 1
        times.setdefault(topic, []).append(np.asarray(s.t, float))
        values.setdefault(topic, []).append(np.asarray(s.v, float))
    signals = []
    for topic in sorted(messages):
        t = np.concatenate(times[topic])
        signals.append(SignalInfo(topic, messages[topic], int(t.size), float(t.min()), float(t.max()),
                                  _median_step(t), np.concatenate(values[topic])))
    report = it.report
    return Inventory(path, "mcap", tuple(signals), (report.summary(),) if report.damaged else ())
