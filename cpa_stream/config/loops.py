"""Loop configuration (docs/formats.md#loop-configuration): a TOML file of ``[defaults]``, ``[[loop]]`` and ``[[group]]``.

Every table is checked strictly: an unknown key is an error naming the key, the
table it sits in and the valid keys; every value is type-checked; a loop may
override any key of ``[defaults]``.

``[[loop]]`` (SISO; Harris index and settling time of ``y``)
    ``name``, ``ts_s``, ``delay_samples`` (Harris horizon ``b``, docs/methods.md#harris-horizon-b) and the
    topic of ``y`` are required; ``u``, ``r``, ``yhat``, ``eps``, ``ud``, ``rd``,
    ``mode`` are optional topics. When ``eps`` and a dither (``ud`` and/or
    ``rd``) are named, every window also carries the ε–dither cross-correlation.
    ``t0_s`` (optional) anchors the sample grid ``t0_s + k·ts_s``; without it the
    first sample the loop receives anchors the grid.

``[[group]]`` (MIMO, for mismatch work)
    ``name``, ``ts_s``, ``outputs`` (list of ``y`` topics), ``inputs`` (list of
    ``u`` topics), ``dither`` (list of input-dither topics, one per input) and
    optional ``eps`` (list of prediction-error topics, one per output). Windows of
    a group carry the ``eps_i × dither_j`` cross-correlation matrix.

Examples
--------
>>> cfg = load_config('''
... [defaults]
... window = 500
... [[loop]]
... name = "FIC101"
... ts_s = 1.0
... delay_samples = 4
... y = "plant/area1/FIC101/y"
... ''')
>>> cfg.loops[0].window, cfg.loops[0].hop, cfg.loops[0].signals
(500, 250, {'y': 'plant/area1/FIC101/y'})
"""
from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Literal

from cpa_stream.assess.intervals import ALL_METHODS, DEFAULT_METHODS
from cpa_stream.config.limits import check_bounds
from cpa_stream.config.names import MAX_NAME_LENGTH, name_problem
from cpa_stream.config.toml import parse_toml
from cpa_stream.errors import ConfigError, PayloadError
from cpa_stream.payload import parse_topic

__all__ = [
    "Defaults",
    "LoopConfig",
    "GroupConfig",
    "PipelineConfig",
    "load_config",
    "config_from_dict",
    "config_from_prefix",
    "LOOP_SIGNALS",
    "MODE_MANUAL",
    "MODE_AUTO",
    "MODE_CASCADE",
    "INTERVAL_METHODS",
]

#: Optional per-loop signal keys (topics), the signal names of docs/formats.md#signals-and-topics.
LOOP_SIGNALS: tuple[str, ...] = ("y", "u", "r", "yhat", "eps", "ud", "rd", "mode")
INTERVAL_METHODS: tuple[str, ...] = ALL_METHODS  # one list: cpa_stream.assess.intervals owns it
Model = Literal["ar", "arma", "auto"]
Difference = Literal["never", "auto", "always"]
Stationarity = Literal["adf_kpss", "off"]
Backlog = Literal["coalesce", "keep_all"]
AssessOn = Literal["auto", "pv", "error"]
Process = Literal["self_regulating", "integrating"]
#: mode codes of a ``mode`` signal (docs/formats.md#signals-and-topics): 0 manual, 1 automatic, 2 cascade
MODE_MANUAL, MODE_AUTO, MODE_CASCADE = 0, 1, 2


@dataclass(frozen=True)
class Defaults:
    """Settings every loop inherits (``[defaults]``, docs/formats.md#defaults-table) unless it overrides them.

    Attributes
    ----------
    window, hop : int
        Samples per assessment window and between window starts (``1 <= hop <= window``).
    reps : int
        Bootstrap replicates.
    order : "aic" or int
        AR order, or AIC selection over ``1..max_order``.
    max_order : int
    level : float
        Interval level in (0, 1).
    model : {"auto", "ar", "arma"}
        Model class of the assessment (:class:`cpa_stream.assess.bootstrap.AssessmentConfig`); ``"auto"``
        chooses AR or ARMA per window (docs/methods-model-class.md).
    methods : tuple of str
        Interval methods to report (subset of :data:`INTERVAL_METHODS`).
    seed : int
        Base seed; each window's seed derives from it, the loop name and the window start.
    threshold : float
        Settling threshold ``ε_s`` (docs/methods.md#settling-time).
    difference : {"never", "auto", "always"}
        ``auto`` differences windows the stationarity rule calls ``unit_root``.
    stationarity : {"adf_kpss", "off"}
    xcorr_lags : int
        Lags ``0..L`` of the ε–dither cross-correlation.
    reorder_samples : int
        A grid row is final once every signal of the loop is this many samples past it.
    max_skew_samples : int
        Memory bound: a row is final, missing signals marked, once any signal is this far past it.
    max_backlog : int
        Pending windows per loop before the scheduler coalesces to the newest.
    backlog : {"coalesce", "keep_all"}
        ``keep_all`` never skips a window (replay); ``coalesce`` keeps live output current.
    assess_on : {"auto", "pv", "error"}
        Signal the indices are computed on: ``error`` the control error ``r − y`` (needs
        an ``r`` signal), ``pv`` the measurement ``y``; ``auto`` the error when the loop has
        a set-point, else the PV (docs/methods.md#set-point-and-mode).
    auto_modes : tuple of int
        Codes of a ``mode`` signal in which the loop is controlling (default automatic
        and cascade); a window with any other sample is not assessed.
    diagnostics : bool
        Compute the per-window diagnosis (data validity is always checked).
    op_limits : (float, float) or None
        OP limits for the saturation check; None: the OP's own extremes when it rests there.
    process : {"self_regulating", "integrating"}
        ``integrating`` for a level (or any process whose PV integrates the valve): the
        stiction diagnosis then judges the PV's shape instead of Horch's OP–PV test and fits
        the valve size on the position, not its change (docs/methods.md#stiction-size).
    """

    window: int = 1000
    hop: int = 250
    reps: int = 1000
    order: int | Literal["aic"] = "aic"
    max_order: int = 20
    level: float = 0.95
    model: Model = "auto"
    methods: tuple[str, ...] = DEFAULT_METHODS
    seed: int = 0
    threshold: float = 0.3
    difference: Difference = "never"
    stationarity: Stationarity = "adf_kpss"
    xcorr_lags: int = 20
    reorder_samples: int = 16
    max_skew_samples: int = 5000
    max_backlog: int = 4
    backlog: Backlog = "coalesce"
    assess_on: AssessOn = "auto"
    auto_modes: tuple[int, ...] = (MODE_AUTO, MODE_CASCADE)
    diagnostics: bool = True
    op_limits: tuple[float, float] | None = None
    process: Process = "self_regulating"


_DEFAULT_KEYS: tuple[str, ...] = tuple(f.name for f in fields(Defaults))


@dataclass(frozen=True)
class LoopConfig(Defaults):
    """One SISO loop: its topics and its (possibly overridden) settings.

    ``signals`` maps each configured signal name (``y``, ``u``, …) to its topic.
    """

    name: str = ""
    ts_s: float = 1.0
    delay_samples: int = 1
    signals: dict[str, str] = field(default_factory=dict)
    t0_s: float | None = None

    @property
    def kind(self) -> str:
        return "loop"


@dataclass(frozen=True)
class GroupConfig(Defaults):
    """One MIMO group: ordered output, input, dither and eps topics."""

    name: str = ""
    ts_s: float = 1.0
    outputs: tuple[str, ...] = ()
    inputs: tuple[str, ...] = ()
    dither: tuple[str, ...] = ()
    eps: tuple[str, ...] = ()
    t0_s: float | None = None

    @property
    def kind(self) -> str:
        return "group"

    @property
    def signals(self) -> dict[str, str]:
        """Role → topic, roles ``y:i``, ``u:j``, ``ud:j``, ``eps:i`` (0-based)."""
        out: dict[str, str] = {}
        for role, topics in (("y", self.outputs), ("u", self.inputs), ("ud", self.dither), ("eps", self.eps)):
            out.update({f"{role}:{i}": t for i, t in enumerate(topics)})
        return out


@dataclass(frozen=True)
class PipelineConfig:
    """A whole configuration: the defaults table, the loops and the MIMO groups."""

    defaults: Defaults
    loops: list[LoopConfig]
    groups: list[GroupConfig] = field(default_factory=list)

    @property
    def units(self) -> list[LoopConfig | GroupConfig]:
        """Loops then groups: everything the pipeline windows."""
        return [*self.loops, *self.groups]


# ---------------------------------------------------------------- value checks

def _type_name(v: Any) -> str:
    return f"{type(v).__name__} {v!r}"


def _check_value(key: str, v: Any, where: str) -> Any:
    """Check one defaults-table key; return the normalised value."""
    def bad(expected: str) -> ConfigError:
        return ConfigError(f"{where}: {key!r} must be {expected}, got {_type_name(v)}")

    is_int = isinstance(v, int) and not isinstance(v, bool)
    is_num = (is_int or isinstance(v, float)) and not isinstance(v, bool)
    if key in ("window", "hop", "reps", "max_order", "max_backlog"):
        if not is_int or v < 1:
            raise bad("an integer >= 1")
    elif key in ("xcorr_lags", "reorder_samples", "max_skew_samples", "seed"):
        if not is_int or v < 0:
            raise bad("an integer >= 0")
    elif key == "order":
        if not (v == "aic" or (is_int and v >= 1)):
            raise bad('"aic" or an integer >= 1')
    elif key == "level":
        if not is_num or not 0 < v < 1:
            raise bad("a number in (0, 1)")
        v = float(v)
    elif key == "threshold":
        if not is_num or not (math.isfinite(v) and v > 0):
            raise bad("a finite number > 0")
        v = float(v)
    elif key == "methods":
        if not isinstance(v, list | tuple) or not v or any(m not in INTERVAL_METHODS for m in v):
            raise bad(f"a non-empty list of {', '.join(map(repr, INTERVAL_METHODS))}")
        v = tuple(v)
    elif key == "auto_modes":
        if not isinstance(v, list | tuple) or not v or any(isinstance(m, bool) or not isinstance(m, int) for m in v):
            raise bad(f"a non-empty list of integer mode codes (manual {MODE_MANUAL}, automatic {MODE_AUTO}, "
                      f"cascade {MODE_CASCADE})")
        v = tuple(v)
    elif key == "diagnostics":
        if not isinstance(v, bool):
            raise bad("true or false")
    elif key == "op_limits":
        if (not isinstance(v, list | tuple) or len(v) != 2
                or any(isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x) for x in v)
                or not v[0] < v[1]):
            raise bad("a pair [low, high] of finite numbers with low < high")
        v = (float(v[0]), float(v[1]))
    else:
        choices = {"model": ("ar", "arma", "auto"), "difference": ("never", "auto", "always"),
                   "assess_on": ("auto", "pv", "error"), "process": ("self_regulating", "integrating"),
                   "stationarity": ("adf_kpss", "off"), "backlog": ("coalesce", "keep_all")}[key]
        if v not in choices:
            raise bad("one of " + ", ".join(map(repr, choices)))
    return v


def _check_defaults(values: Mapping[str, Any], where: str, base: Defaults) -> dict[str, Any]:
    out = {k: _check_value(k, v, where) for k, v in values.items()}
    merged = {**{k: getattr(base, k) for k in _DEFAULT_KEYS}, **out}
    if merged["hop"] > merged["window"]:
        raise ConfigError(f"{where}: 'hop' ({merged['hop']}) must be <= 'window' ({merged['window']})")
    need = 2 * merged["max_order"] + 2
    if merged["window"] < need:
        raise ConfigError(
            f"{where}: 'window' ({merged['window']}) must be >= 2*max_order + 2 = {need} to fit the AR model"
        )
    if merged["order"] != "aic" and merged["order"] > merged["max_order"]:
        raise ConfigError(f"{where}: 'order' ({merged['order']}) must be <= 'max_order' ({merged['max_order']})")
    check_bounds(merged, where)
    return out


def _unknown(table: Mapping[str, Any], valid: Iterable[str], where: str) -> None:
    valid = tuple(valid)
    for key in table:
        if key not in valid:
            raise ConfigError(f"{where}: unknown key {key!r} (valid: {', '.join(valid)})")


def _req(table: Mapping[str, Any], key: str, where: str) -> Any:
    if key not in table:
        raise ConfigError(f"{where}: missing required key {key!r}")
    return table[key]


def _topic(v: Any, key: str, where: str) -> str:
    if not isinstance(v, str) or not v or any(c in v for c in "*$?#") or v.startswith("/") or v.endswith("/"):
        raise ConfigError(f"{where}: {key!r} must be a concrete key expression (non-empty string, no wildcards), "
                          f"got {_type_name(v)}")
    return v


def _common(table: Mapping[str, Any], where: str) -> tuple[str, float, float | None]:
    name = _req(table, "name", where)
    if not isinstance(name, str):
        raise ConfigError(f"{where}: 'name' must be a string, got {_type_name(name)}")
    problem = name_problem(name)
    if problem is not None:  # the name is one Zenoh key chunk (cpa/<name>/...) and one resume-log field
        raise ConfigError(f"{where}: 'name' {name[:MAX_NAME_LENGTH]!r}: {problem}")
    ts = _req(table, "ts_s", where)
    if isinstance(ts, bool) or not isinstance(ts, int | float) or not (math.isfinite(ts) and ts > 0):
        raise ConfigError(f"{where}: 'ts_s' must be a positive number of seconds, got {_type_name(ts)}")
    t0 = table.get("t0_s")
    if t0 is not None and (isinstance(t0, bool) or not isinstance(t0, int | float) or not math.isfinite(t0)):
        raise ConfigError(f"{where}: 't0_s' must be a finite number of seconds, got {_type_name(t0)}")
    return name, float(ts), None if t0 is None else float(t0)


# ---------------------------------------------------------------- tables

_LOOP_OWN = ("name", "ts_s", "delay_samples", "dead_time_s", "t0_s", *LOOP_SIGNALS)
_GROUP_OWN = ("name", "ts_s", "outputs", "inputs", "dither", "eps", "t0_s")


def _entry(table: Any, index: int, kind: str, own: tuple[str, ...]) -> str:
    """Check one ``[[loop]]`` / ``[[group]]`` table's shape and keys; return how errors name it."""
    where = f"{kind} #{index + 1}"
    if not isinstance(table, dict):
        raise ConfigError(f"{where}: expected a table ([[{kind}]]), got {_type_name(table)}")
    if isinstance(table.get("name"), str):
        where = f"{kind} {table['name']!r}"
    _unknown(table, (*own, *_DEFAULT_KEYS), where)
    return where


def _parse_loop(table: Any, index: int, base: Defaults) -> LoopConfig:
    where = _entry(table, index, "loop", _LOOP_OWN)
    name, ts, t0 = _common(table, where)
    delay = _delay_samples(table, ts, where)
    if isinstance(delay, bool) or not isinstance(delay, int) or delay < 1:
        raise ConfigError(f"{where}: 'delay_samples' must be an integer >= 1 (b counts the ZOH sample), "
                          f"got {_type_name(delay)}")
    _req(table, "y", where)
    signals = {k: _topic(table[k], k, where) for k in LOOP_SIGNALS if k in table}
    if "eps" in signals and not ({"ud", "rd"} & set(signals)):
        raise ConfigError(f"{where}: 'eps' needs a dither to correlate with: add 'ud' or 'rd'")
    over = _check_defaults({k: table[k] for k in _DEFAULT_KEYS if k in table}, where, base)
    check_bounds({**_base_dict(base), **over, "delay_samples": delay}, where)
    return replace(LoopConfig(), **{**_base_dict(base), **over}, name=name, ts_s=ts, delay_samples=delay,
                   signals=signals, t0_s=t0)


def _delay_samples(table: Mapping[str, Any], ts_s: float, where: str) -> Any:
    """``delay_samples``, or the Harris horizon of a dead time in seconds: b = floor(dead_time_s / ts_s) + 1."""
    if "dead_time_s" not in table:
        return _req(table, "delay_samples", where)
    if "delay_samples" in table:
        raise ConfigError(f"{where}: give 'delay_samples' or 'dead_time_s', not both")
    dead = table["dead_time_s"]
    if isinstance(dead, bool) or not isinstance(dead, int | float) or not (math.isfinite(dead) and dead >= 0):
        raise ConfigError(f"{where}: 'dead_time_s' must be a number of seconds >= 0, got {_type_name(dead)}")
    return int(math.floor(dead / ts_s + 1e-9)) + 1


def _topic_list(table: Mapping[str, Any], key: str, where: str, required: bool) -> tuple[str, ...]:
    v = _req(table, key, where) if required else table.get(key, [])
    if not isinstance(v, list) or (required and not v):
        raise ConfigError(f"{where}: {key!r} must be a {'non-empty ' if required else ''}list of topics, "
                          f"got {_type_name(v)}")
    return tuple(_topic(t, f"{key}[{i}]", where) for i, t in enumerate(v))


def _parse_group(table: Any, index: int, base: Defaults) -> GroupConfig:
    where = _entry(table, index, "group", _GROUP_OWN)
    name, ts, t0 = _common(table, where)
    outputs = _topic_list(table, "outputs", where, True)
    inputs = _topic_list(table, "inputs", where, True)
    dither = _topic_list(table, "dither", where, True)
    eps = _topic_list(table, "eps", where, False)
    if len(dither) != len(inputs):
        raise ConfigError(f"{where}: 'dither' must list one topic per input ({len(inputs)}), got {len(dither)}")
    if eps and len(eps) != len(outputs):
        raise ConfigError(f"{where}: 'eps' must list one topic per output ({len(outputs)}), got {len(eps)}")
    over = _check_defaults({k: table[k] for k in _DEFAULT_KEYS if k in table}, where, base)
    return replace(GroupConfig(), **{**_base_dict(base), **over}, name=name, ts_s=ts, outputs=outputs,
                   inputs=inputs, dither=dither, eps=eps, t0_s=t0)


def _base_dict(base: Defaults) -> dict[str, Any]:
    return {k: getattr(base, k) for k in _DEFAULT_KEYS}


def config_from_dict(doc: Mapping[str, Any]) -> PipelineConfig:
    """Validate an already-parsed TOML document (see :func:`load_config`)."""
    _unknown(doc, ("defaults", "loop", "group"), "config")
    raw_defaults = doc.get("defaults", {})
    if not isinstance(raw_defaults, dict):
        raise ConfigError(f"config: 'defaults' must be a table, got {_type_name(raw_defaults)}")
    _unknown(raw_defaults, _DEFAULT_KEYS, "[defaults]")
    defaults = replace(Defaults(), **_check_defaults(raw_defaults, "[defaults]", Defaults()))
    for key in ("loop", "group"):
        if not isinstance(doc.get(key, []), list):
            raise ConfigError(f"config: {key!r} must be an array of tables ([[{key}]]), got {_type_name(doc[key])}")
    loops = [_parse_loop(t, i, defaults) for i, t in enumerate(doc.get("loop", []))]
    groups = [_parse_group(t, i, defaults) for i, t in enumerate(doc.get("group", []))]
    if not loops and not groups:
        raise ConfigError("config: no [[loop]] or [[group]] table: nothing to assess")
    seen: set[str] = set()
    for unit in [*loops, *groups]:
        if unit.name in seen:
            raise ConfigError(f"config: name {unit.name!r} is used by more than one loop/group")
        seen.add(unit.name)
    return PipelineConfig(defaults=defaults, loops=loops, groups=groups)


def load_config(path_or_text: str | Path) -> PipelineConfig:
    """Read and validate a loop configuration (docs/formats.md#loop-configuration).

    Parameters
    ----------
    path_or_text : str or Path
        A path to a TOML file, or the TOML text itself (a ``str`` containing a newline
        or a ``[`` is read as text).

    Raises
    ------
    ConfigError
        Malformed TOML (also: nested too deeply, not UTF-8), unknown keys, wrong types,
        missing required keys, a path that cannot be read.
    FileNotFoundError
        A path that does not exist.
    """
    if isinstance(path_or_text, Path) or ("\n" not in path_or_text and "[" not in path_or_text):
        text, origin = _read_text(path_or_text), str(path_or_text)
    else:
        text, origin = path_or_text, "<text>"
    return config_from_dict(parse_toml(text, f"config {origin}"))


def _read_text(path: str | Path) -> str:
    """The file's text; FileNotFoundError stays itself, every other failure is a ConfigError."""
    try:
        return Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise
    except UnicodeDecodeError as exc:
        raise ConfigError(f"config {path}: expected UTF-8 text, invalid byte at offset {exc.start}") from None
    except (OSError, ValueError) as exc:  # a directory, no permission, a name too long, a NUL byte
        raise ConfigError(f"config {str(path)[:80]!r}: cannot be read as a file: {exc}") from None


def config_from_prefix(
    topics: Iterable[str],
    *,
    ts_s: float,
    delay_samples: int,
    prefix: str = "plant",
    defaults: Defaults | None = None,
) -> tuple[PipelineConfig, tuple[str, ...]]:
    """Build loop configs from topics seen on ``<prefix>/**`` (``watch`` without ``--config``).

    Topics are grouped by ``<prefix>/<area...>/<loop>``; every group with a ``y``
    becomes a loop named by its ``<loop>`` level (or ``area/loop`` with ``/``
    replaced by ``.`` when two areas share a loop name). Sample time and Harris
    horizon cannot be read from topic names, so the caller gives them.

    Returns
    -------
    config : PipelineConfig
    ignored : tuple of str
        Topics not used: other prefixes, unknown signals, groups without ``y``.

    Examples
    --------
    >>> cfg, ignored = config_from_prefix(
    ...     ["plant/a1/FIC1/y", "plant/a1/FIC1/u", "plant/a1/TIC2/u", "other/x/y"], ts_s=1.0, delay_samples=3)
    >>> [(lp.name, sorted(lp.signals)) for lp in cfg.loops], ignored
    ([('FIC1', ['u', 'y'])], ('other/x/y', 'plant/a1/TIC2/u'))
    """



    base = defaults or Defaults()
    found: dict[tuple[str, str], dict[str, str]] = {}
    ignored: list[str] = []
    for topic in sorted(set(topics)):
        try:
            tp = parse_topic(topic)
        except PayloadError:
            ignored.append(topic)
            continue
        if tp.prefix != prefix:
            ignored.append(topic)
            continue
        found.setdefault((tp.area, tp.loop), {})[tp.signal] = topic
    names = [loop for (_, loop) in found]
    loops = []
    for (area, loop), sig in sorted(found.items()):
        if "y" not in sig:
            ignored.extend(sig.values())
            continue
        name = loop if names.count(loop) == 1 else f"{area}/{loop}".replace("/", ".")
        if name_problem(name) is not None:  # a tag whose loop level cannot name a loop: not assessed, reported
            ignored.extend(sig.values())
            continue
        doc = {"name": name, "ts_s": ts_s, "delay_samples": delay_samples, **sig}
        if "eps" in sig and not ({"ud", "rd"} & set(sig)):
            doc.pop("eps")
            ignored.append(sig["eps"])
        loops.append(_parse_loop(doc, len(loops), base))
    if not loops:
        raise ConfigError(f"topics: no '{prefix}/<area...>/<loop>/y' among {len(set(topics))} topic(s)")
    return PipelineConfig(defaults=base, loops=loops), tuple(sorted(ignored))
