"""Mismatch specifications: how the true plant ``G`` differs from the model ``Ĝ``.

A scenario is defined by its *model*; a :class:`Mismatch` changes one plant
element ``G_ij`` (or, for a missing interaction, zeroes ``Ĝ_ij`` in the model),
using the vocabulary of docs/methods.md#effect-vocabulary: gain ratio, dead-time change, time-constant
ratio, missing interaction, extra (unmodelled) dynamics, or an outright
replacement of the element.

Text form (for the command line), ``;``-separated items of
``<output>/<input>:key=value,...`` (names) or ``G<i><j>:...`` (1-based indices), or a preset name::

    G21:gain=1.2,dead_time_s=3      y2/u1:tau=1.5     G13:missing
    G21:fopdt=6.1/45/21             shell-example-1

Examples
--------
>>> parse_mismatch("G21:gain=1.2,dead_time_s=3")
(Mismatch(output=1, input=0, gain_ratio=1.2, dead_time_s=3.0, dead_time_samples=0, tau_ratio=1.0, extra_lag_s=0.0, missing_interaction=False, replace=None),)
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

from cpa_stream.errors import InvalidParameterError
from cpa_stream.sim.transfer import ContinuousTF, DiscreteTF, fopdt

__all__ = ["Mismatch", "parse_mismatch", "MISMATCH_PRESETS", "apply_mismatch"]


@dataclass(frozen=True)
class Mismatch:
    """One wrong element. ``output`` / ``input`` are names (``"y2"``) or 0-based indices.

    Attributes
    ----------
    gain_ratio : float
        ``K_G / K_Ĝ``.
    dead_time_s, dead_time_samples : float, int
        Added to the plant's dead time (seconds: continuous elements only).
    tau_ratio : float
        Plant time constants = ratio × the model's (``den(s) → den(ratio·s)``).
    extra_lag_s : float
        An extra first-order lag ``1/(τs + 1)`` in the plant (unmodelled dynamics).
    missing_interaction : bool
        The model has ``Ĝ_ij = 0`` while the plant keeps ``G_ij``.
    replace : ContinuousTF or DiscreteTF, optional
        The plant element outright (applied before the other changes).
    """

    output: str | int
    input: str | int
    gain_ratio: float = 1.0
    dead_time_s: float = 0.0
    dead_time_samples: int = 0
    tau_ratio: float = 1.0
    extra_lag_s: float = 0.0
    missing_interaction: bool = False
    replace: ContinuousTF | DiscreteTF | None = None

    def __post_init__(self):
        for name in ("gain_ratio", "tau_ratio"):
            val = getattr(self, name)
            if not (math.isfinite(val) and val > 0):
                raise InvalidParameterError(f"{name}: expected a finite ratio > 0, got {val!r}")
        if not (math.isfinite(self.extra_lag_s) and self.extra_lag_s >= 0):
            raise InvalidParameterError(f"extra_lag_s: expected a time constant >= 0, got {self.extra_lag_s!r}")
        if int(self.dead_time_samples) != self.dead_time_samples:
            raise InvalidParameterError(f"dead_time_samples: expected an integer, got {self.dead_time_samples!r}")

    @property
    def changes_continuous(self) -> bool:
        return self.dead_time_s != 0 or self.tau_ratio != 1 or self.extra_lag_s != 0


def _modify_continuous(g: ContinuousTF, m: Mismatch) -> ContinuousTF:
    num = np.asarray(g.num, float) * m.gain_ratio
    den = np.asarray(g.den, float)
    den = den * m.tau_ratio ** np.arange(len(den) - 1, -1, -1)
    if m.extra_lag_s:
        den = np.convolve(den, [m.extra_lag_s, 1.0])
    theta = g.dead_time_s + m.dead_time_s
    if theta < 0:
        raise InvalidParameterError(f"dead_time_s: the plant's dead time would become {theta} s (< 0)")
    return ContinuousTF(tuple(num), tuple(den), theta)


def modify_element(g, m: Mismatch, where: str):
    """The plant element after ``m`` (continuous or discrete ``g``; ``None`` = 0)."""
    if m.replace is not None:
        g = m.replace
    if g is None:
        if m.gain_ratio != 1 or m.changes_continuous or m.dead_time_samples:
            raise InvalidParameterError(f"{where}: the element is zero; give the plant element with replace= to add an interaction")
        return None
    if isinstance(g, DiscreteTF):
        if m.changes_continuous:
            raise InvalidParameterError(
                f"{where}: dead_time_s, tau_ratio and extra_lag_s need a continuous-time element; this scenario's is discrete (use gain_ratio, dead_time_samples or replace)"
            )
        g = DiscreteTF(g.num * m.gain_ratio, g.den, g.ts_s)
    else:
        g = _modify_continuous(g, m)
    return g


def apply_mismatch(plant, model, mismatches, outputs, inputs):
    """Return new ``(plant, model)`` element grids with ``mismatches`` applied.

    ``plant`` / ``model`` are lists of lists of elements; the dead-time change in
    whole samples is returned separately per element as ``{(i, j): samples}``
    because it is applied after discretisation.
    """
    plant = [list(r) for r in plant]
    model = [list(r) for r in model]
    extra: dict[tuple[int, int], int] = {}
    for m in mismatches:
        i, j = _index(m.output, outputs, "output"), _index(m.input, inputs, "input")
        where = f"mismatch {outputs[i]}/{inputs[j]}"
        plant[i][j] = modify_element(plant[i][j], m, where)
        if m.dead_time_samples:
            extra[(i, j)] = extra.get((i, j), 0) + int(m.dead_time_samples)
        if m.missing_interaction:
            if plant[i][j] is None:
                raise InvalidParameterError(f"{where}: missing_interaction needs a non-zero plant element G_ij")
            model[i][j] = None
    return plant, model, extra


def _index(key, names, what: str) -> int:
    if isinstance(key, str):
        if key not in names:
            raise InvalidParameterError(f"mismatch {what}: unknown name {key!r}; expected one of {list(names)}")
        return list(names).index(key)
    k = int(key)
    if not 0 <= k < len(names):
        raise InvalidParameterError(f"mismatch {what}: index {k} outside 0..{len(names) - 1}")
    return k


MISMATCH_PRESETS: dict[str, tuple[Mismatch, ...]] = {
    # reference D, Example 1: only (y2, u1) is wrong
    "shell-example-1": (Mismatch("y2", "u1", replace=fopdt(6.1, 45.0, 21.0)),),
    # reference D, Example 2 with the G31 gain 5.0 (as printed, 6.1, is unstable with integral action)
    "shell-example-2": (
        Mismatch("y2", "u1", replace=fopdt(6.1, 45.0, 30.0)),
        Mismatch("y2", "u2", replace=fopdt(6.1, 45.0, 30.0)),
        Mismatch("y3", "u1", replace=fopdt(5.0, 45.0, 30.0)),
    ),
    "shell-example-2-as-printed": (
        Mismatch("y2", "u1", replace=fopdt(6.1, 45.0, 30.0)),
        Mismatch("y2", "u2", replace=fopdt(6.1, 45.0, 30.0)),
        Mismatch("y3", "u1", replace=fopdt(6.1, 45.0, 30.0)),
    ),
}

_KEYS = {
    "gain": ("gain_ratio", float),
    "dead_time_s": ("dead_time_s", float),
    "dead_time_samples": ("dead_time_samples", int),
    "tau": ("tau_ratio", float),
    "extra_lag_s": ("extra_lag_s", float),
}


def _parse_item(item: str) -> Mismatch:
    head, _, body = item.partition(":")
    head = head.strip()
    m = re.fullmatch(r"G(\d)(\d)", head)
    if m:
        out, inp = int(m.group(1)) - 1, int(m.group(2)) - 1
    elif "/" in head:
        out, inp = (s.strip() for s in head.split("/", 1))
    else:
        raise InvalidParameterError(f"mismatch: expected 'G<i><j>:...' or '<output>/<input>:...' or a preset {sorted(MISMATCH_PRESETS)}, got {item!r}")
    kw: dict = {}
    for part in filter(None, (p.strip() for p in body.split(","))):
        key, eq, val = part.partition("=")
        try:
            if key == "missing" and not eq:
                kw["missing_interaction"] = True
            elif key == "fopdt":
                k, tau, theta = (float(x) for x in val.split("/"))
                kw["replace"] = fopdt(k, tau, theta)
            elif key in _KEYS:
                kw[_KEYS[key][0]] = _KEYS[key][1](val)
            else:
                raise InvalidParameterError(
                    f"mismatch: unknown key {key!r} in {item!r}; expected one of {sorted(_KEYS) + ['missing', 'fopdt']}"
                )
        except ValueError as exc:
            if isinstance(exc, InvalidParameterError):
                raise
            raise InvalidParameterError(f"mismatch: cannot read {part!r} in {item!r}") from None
    return Mismatch(out, inp, **kw)


def parse_mismatch(spec) -> tuple[Mismatch, ...]:
    """Normalise a mismatch argument: None, a preset name, a text spec, a Mismatch or a sequence."""
    if spec is None or spec == "":
        return ()
    if isinstance(spec, Mismatch):
        return (spec,)
    if isinstance(spec, str):
        if spec in MISMATCH_PRESETS:
            return MISMATCH_PRESETS[spec]
        return tuple(_parse_item(s) for s in spec.split(";") if s.strip())
    out = []
    for s in spec:
        out.extend(parse_mismatch(s))
    return tuple(out)
