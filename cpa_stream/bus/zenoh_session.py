"""Safe Zenoh session configuration shared by every command that talks to the bus.

Zenoh's built-in default listens on every interface and scouts by UDP multicast.
Nothing here ever relies on it: every configuration built by
:func:`make_config` sets ``scouting/multicast/enabled`` to false and lists
explicit endpoints. With no ``--connect`` / ``--listen`` the defaults are
loopback-only:

========  ===============================  ===============================
mode      listen                           connect
========  ===============================  ===============================
peer      ``tcp/127.0.0.1:0`` (any port)    ``tcp/127.0.0.1:7447``
client    (none)                           ``tcp/127.0.0.1:7447``
router    ``tcp/127.0.0.1:7447``           (none)
========  ===============================  ===============================

The connect default applies only when ``listen`` is not given either, on the
command line or in the file (a session told where to listen dials nobody unless told). ``7447`` is Zenoh's
conventional router port, so ``cpa-stream record`` with no
options finds a ``zenohd`` (or a ``--mode router`` cpa-stream) on the same host.
A peer whose connect endpoint is absent keeps retrying in the background.

A ``--config FILE`` is loaded with :meth:`zenoh.Config.from_file` and is the
user's word: multicast scouting and listen endpoints are left as the file sets
them. Keys the file does not mention at all (checked on its text) still get the
safe defaults above, so a file that only sets, say, ``mode`` stays loopback-only.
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
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Literal

import zenoh

from cpa_stream.bus.endpoints import DEFAULT_ROUTER_ENDPOINT, MODES, Mode
from cpa_stream.errors import ConfigError, InvalidParameterError

__all__ = ["Mode", "MODES", "DEFAULT_ROUTER_ENDPOINT", "make_config", "open_session"]


_DEFAULT_LISTEN: dict[str, list[str]] = {"peer": ["tcp/127.0.0.1:0"], "client": [], "router": [DEFAULT_ROUTER_ENDPOINT]}
_DEFAULT_CONNECT: dict[str, list[str]] = {"peer": [DEFAULT_ROUTER_ENDPOINT], "client": [DEFAULT_ROUTER_ENDPOINT], "router": []}
_ENDPOINT = re.compile(r"^[a-z0-9]+/\S+$")


def _check_endpoints(name: str, endpoints: Sequence[str]) -> list[str]:
    if isinstance(endpoints, str):
        endpoints = [endpoints]
    out = list(endpoints)
    for ep in out:
        if not isinstance(ep, str) or not _ENDPOINT.match(ep):
            raise InvalidParameterError(f"{name}: expected Zenoh endpoints like 'tcp/127.0.0.1:7447', got {ep!r}")
    return out


def _mentions(text: str, key: str) -> bool:
    return re.search(rf"\b{key}\b", text) is not None


def make_config(
    mode: Mode | None = "peer",
    connect: Sequence[str] = (),
    listen: Sequence[str] = (),
    config_file: str | Path | None = None,
) -> zenoh.Config:
    """Build a loopback-safe :class:`zenoh.Config` (see the module docstring for the defaults).

    Parameters
    ----------
    mode : {"peer", "client", "router"} or None
        Zenoh session mode; ``None`` takes the file's mode, else ``"peer"``.
    connect, listen : sequence of str
        Endpoints such as ``"tcp/127.0.0.1:7447"``. Empty means "the safe default
        for ``mode``", unless ``config_file`` sets that key.
    config_file : path, optional
        A Zenoh JSON5 configuration file, loaded first; explicit arguments win.

    Returns
    -------
    zenoh.Config

    Raises
    ------
    InvalidParameterError
        Unknown ``mode`` or a malformed endpoint.
    ConfigError
        ``config_file`` cannot be read or Zenoh rejects it.
    """
    if mode is not None and mode not in MODES:
        raise InvalidParameterError(f"mode: expected one of {MODES}, got {mode!r}")
    connect = _check_endpoints("connect", connect)
    listen = _check_endpoints("listen", listen)
    text = ""
    if config_file is not None:
        path = Path(config_file)
        try:
            text = path.read_text()
            conf = zenoh.Config.from_file(str(path))
        except (OSError, zenoh.ZError) as exc:
            raise ConfigError(f"config_file: expected a readable Zenoh JSON5 config, {path} gave: {exc}") from exc
    else:
        conf = zenoh.Config()
    if mode is None and _mentions(text, "mode"):
        mode = json.loads(conf.get_json("mode"))
    else:
        mode = mode or "peer"
        conf.insert_json5("mode", json.dumps(mode))
    if not _mentions(text, "multicast"):
        conf.insert_json5("scouting/multicast/enabled", "false")
    if listen or not _mentions(text, "listen"):
        conf.insert_json5("listen/endpoints", json.dumps(listen or _DEFAULT_LISTEN[mode]))
    if connect or not _mentions(text, "connect"):
        # A listener (from --listen or from the file) waits to be connected to, it dials nobody: otherwise a
        # TLS-only file would silently gain a plain-TCP link to 127.0.0.1:7447.
        listens = bool(listen) or _mentions(text, "listen")
        conf.insert_json5("connect/endpoints", json.dumps(connect or ([] if listens else _DEFAULT_CONNECT[mode])))
    return conf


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
