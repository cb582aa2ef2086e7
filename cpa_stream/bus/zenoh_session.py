"""Safe Zenoh session configuration shared by every command that talks to the bus.

Zenoh's built-in default listens on every interface and scouts by UDP multicast.
Nothing here ever relies on it: every configuration built by
:func:`make_config` sets ``scouting/multicast/enabled`` to false (unless a
``--config`` file sets it) and lists explicit endpoints. With no ``--connect`` /
``--listen`` the defaults are loopback-only and depend on the command's *role*,
so that the README's lines meet on one machine without any endpoint given:

=========================  ===============================  ===============================
mode / role                listen                           connect
=========================  ===============================  ===============================
peer, ``station``          ``tcp/127.0.0.1:7447``           (none)
peer, ``dialer``           ``tcp/127.0.0.1:0`` (any port)    ``tcp/127.0.0.1:7447``
client                     (none)                           ``tcp/127.0.0.1:7447``
router                     ``tcp/127.0.0.1:7447``           (none)
=========================  ===============================  ===============================

Stations are the commands that receive (``record``, ``watch``); dialers the
ones that send or ask (``simulate --publish``, ``replay --publish``,
``status``). When a station's default port is already taken (a second station
on the same host, or a ``zenohd``), :func:`open_from_args` opens it as a dialer
instead: it joins the session on ``:7447`` and gossip (over TCP; multicast
stays off) connects the peers to each other. ``7447`` is Zenoh's conventional
router port, so a ``zenohd`` on the same host is found too.

The connect default applies only when ``listen`` is not given either, on the
command line or in the file (a session told where to listen dials nobody unless
told). A peer whose connect endpoint is absent keeps retrying in the background.

A ``--config FILE`` is parsed by Zenoh (:meth:`zenoh.Config.from_file`, JSON5) and
is the user's word: what it sets stays. The safe defaults above are applied to
the keys the parsed file leaves unset (``mode``, ``scouting/multicast/enabled``,
``listen/endpoints``, ``connect/endpoints``, and for a station ``connect/retry``:
:data:`STATION_RETRY`, a reconnect every 0.1 s doubling to 0.5 s, so that a recorder
is back before the workers publish again after a router returns); words in comments
or strings do not count. Zenoh's parser reports an absent ``connect/endpoints`` as ``[]``, the same
as an explicit empty list: both get the connect default (loopback only).
``--mode`` / ``--connect`` / ``--listen`` given on the command line override the
file, as in Zenoh's own tools.

Examples
--------
>>> conf = make_config("peer", connect=["tcp/127.0.0.1:17447"])
>>> conf.get_json("scouting/multicast/enabled")
'false'
"""
from __future__ import annotations

import json
import logging
import re
from collections.abc import Sequence
from pathlib import Path

import zenoh

from cpa_stream.bus.endpoints import DEFAULT_ROUTER_ENDPOINT, MODES, Mode, Role
from cpa_stream.errors import ConfigError, InvalidParameterError

__all__ = ["Mode", "MODES", "Role", "DEFAULT_ROUTER_ENDPOINT", "STATION_RETRY", "make_config", "open_session",
           "open_station"]

log = logging.getLogger(__name__)


_DEFAULT_LISTEN: dict[tuple[str, str], list[str]] = {
    ("peer", "station"): [DEFAULT_ROUTER_ENDPOINT], ("peer", "dialer"): ["tcp/127.0.0.1:0"],
    ("client", "station"): [], ("client", "dialer"): [],
    ("router", "station"): [DEFAULT_ROUTER_ENDPOINT], ("router", "dialer"): [DEFAULT_ROUTER_ENDPOINT]}
_DEFAULT_CONNECT: dict[str, list[str]] = {"peer": [DEFAULT_ROUTER_ENDPOINT], "client": [DEFAULT_ROUTER_ENDPOINT],
                                          "router": []}
#: the reconnect back-off of a receiving command (``record``, ``watch``): Zenoh's own (1 s doubling to 4 s)
#: can leave a recorder out for seconds after a router comes back, and pub/sub has no replay
STATION_RETRY = {"period_init_ms": 100, "period_max_ms": 500, "period_increase_factor": 2}
_ENDPOINT = re.compile(r"^[a-z0-9]+/\S+$")
# What Zenoh's parser reports for a listen/endpoints the file does not set (its per-mode default).
_UNSET_LISTEN = json.loads(zenoh.Config().get_json("listen/endpoints"))


def _check_endpoints(name: str, endpoints: Sequence[str]) -> list[str]:
    if isinstance(endpoints, str):
        endpoints = [endpoints]
    out = list(endpoints)
    for ep in out:
        if not isinstance(ep, str) or not _ENDPOINT.match(ep):
            raise InvalidParameterError(f"{name}: expected Zenoh endpoints like 'tcp/127.0.0.1:7447', got {ep!r}")
    return out


def _file_sets(conf: zenoh.Config, key: str) -> bool:
    """Whether the parsed file gives ``key`` a value (Zenoh's parser leaves unset keys null)."""
    value = json.loads(conf.get_json(key))
    if key == "listen/endpoints":
        return value != _UNSET_LISTEN
    if key == "connect/endpoints":
        return value not in ([], {})
    return value is not None


def _load_file(config_file: str | Path) -> zenoh.Config:
    path = Path(config_file)
    try:
        if not path.is_file():
            raise OSError(f"not a readable file: {path}")
        return zenoh.Config.from_file(str(path))
    except (OSError, zenoh.ZError) as exc:
        raise ConfigError(f"config_file: expected a readable Zenoh JSON5 config, {path} gave: {exc}") from exc


def _build(mode: Mode | None, connect: Sequence[str], listen: Sequence[str], config_file: str | Path | None,
           role: Role) -> tuple[zenoh.Config, bool]:
    """The configuration, and whether it listens on the station default (no endpoint from the user)."""
    if mode is not None and mode not in MODES:
        raise InvalidParameterError(f"mode: expected one of {MODES}, got {mode!r}")
    if role not in ("station", "dialer"):
        raise InvalidParameterError(f"role: expected 'station' or 'dialer', got {role!r}")
    connect = _check_endpoints("connect", connect)
    listen = _check_endpoints("listen", listen)
    conf = _load_file(config_file) if config_file is not None else zenoh.Config()
    sets = {k: config_file is not None and _file_sets(conf, k)
            for k in ("mode", "scouting/multicast/enabled", "listen/endpoints", "connect/endpoints", "connect/retry")}
    if role == "station" and not sets["connect/retry"]:
        conf.insert_json5("connect/retry", json.dumps(STATION_RETRY))
    if mode is None and sets["mode"]:
        mode = json.loads(conf.get_json("mode"))
    else:
        mode = mode or "peer"
        conf.insert_json5("mode", json.dumps(mode))
    if not sets["scouting/multicast/enabled"]:
        conf.insert_json5("scouting/multicast/enabled", "false")
    if connect or sets["connect/endpoints"]:
        role = "dialer"  # told where to connect: it does not also take the station's port
    station_default = role == "station" and mode == "peer" and not listen and not sets["listen/endpoints"]
    if listen or not sets["listen/endpoints"]:
        conf.insert_json5("listen/endpoints", json.dumps(listen or _DEFAULT_LISTEN[(mode, role)]))
    if connect or not sets["connect/endpoints"]:
        # A listener (from --listen or from the file) waits to be connected to, it dials nobody: otherwise a
        # TLS-only file would silently gain a plain-TCP link to 127.0.0.1:7447. A station listens by default.
        listens = bool(listen) or sets["listen/endpoints"] or (role == "station" and mode == "peer")
        conf.insert_json5("connect/endpoints", json.dumps(connect or ([] if listens else _DEFAULT_CONNECT[mode])))
    return conf, station_default


def make_config(
    mode: Mode | None = "peer",
    connect: Sequence[str] = (),
    listen: Sequence[str] = (),
    config_file: str | Path | None = None,
    *,
    role: Role = "dialer",
) -> zenoh.Config:
    """Build a loopback-safe :class:`zenoh.Config` (see the module docstring for the defaults).

    Parameters
    ----------
    mode : {"peer", "client", "router"} or None
        Zenoh session mode; ``None`` takes the file's mode, else ``"peer"``.
    connect, listen : sequence of str
        Endpoints such as ``"tcp/127.0.0.1:7447"``. Empty means "the safe default
        for ``mode`` and ``role``", unless ``config_file`` sets that key.
    config_file : path, optional
        A Zenoh JSON5 configuration file, loaded first; explicit arguments win.
    role : {"dialer", "station"}
        A station (``record``, ``watch``) listens on ``tcp/127.0.0.1:7447`` by default,
        a dialer connects there.

    Returns
    -------
    zenoh.Config

    Raises
    ------
    InvalidParameterError
        Unknown ``mode`` or ``role``, or a malformed endpoint.
    ConfigError
        ``config_file`` cannot be read or Zenoh rejects it.
    """
    return _build(mode, connect, listen, config_file, role)[0]


def open_session(conf: zenoh.Config) -> zenoh.Session:
    """Open a session, turning Zenoh's failure into a :class:`ConfigError` that says why.

    Zenoh's own log goes to stderr when ``RUST_LOG`` is set (``RUST_LOG=zenoh=warn``
    shows transports closed by a peer, lease expiries, reconnections).
    """
    zenoh.try_init_log_from_env()
    try:
        return zenoh.open(conf)
    except zenoh.ZError as exc:
        raise ConfigError(f"zenoh session: could not open with the given endpoints: {exc}") from exc


def open_station(mode: Mode | None, connect: Sequence[str] = (), listen: Sequence[str] = (),
                 config_file: str | Path | None = None, role: Role = "dialer") -> zenoh.Session:
    """Open the session of a command with these options (:func:`make_config`'s).

    A station on its default endpoint whose port is taken joins whoever holds it
    instead (opened as a dialer): a second station on the same host, or a router.
    """
    conf, station_default = _build(mode, connect, listen, config_file, role)
    try:
        return open_session(conf)
    except ConfigError as exc:
        if not (station_default and "in use" in str(exc)):
            raise
    log.warning("%s is taken (another record / watch, or a router): joining the session there as a peer",
                DEFAULT_ROUTER_ENDPOINT)
    return open_session(_build(mode, connect, listen, config_file, "dialer")[0])
