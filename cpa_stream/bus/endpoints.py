"""The session modes and the default loopback endpoint, without importing zenoh (the CLI's parser reads them)."""
from __future__ import annotations

from typing import Literal

__all__ = ["Mode", "MODES", "DEFAULT_ROUTER_ENDPOINT"]

Mode = Literal["peer", "client", "router"]
MODES: tuple[str, ...] = ("peer", "client", "router")
#: where a router (or the recorder, listening) waits on this machine; never a non-loopback address by default
DEFAULT_ROUTER_ENDPOINT = "tcp/127.0.0.1:7447"
