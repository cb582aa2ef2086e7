"""The session modes and the default loopback endpoint, without importing zenoh (the CLI's parser reads them)."""
from __future__ import annotations

from typing import Literal

__all__ = ["Mode", "MODES", "Role", "DEFAULT_ROUTER_ENDPOINT", "DEFAULT_GRACE_S"]

Mode = Literal["peer", "client", "router"]
#: a station (record, watch) listens where dialers (publishers, status) connect
Role = Literal["station", "dialer"]
MODES: tuple[str, ...] = ("peer", "client", "router")
#: where a router (or the recorder, listening) waits on this machine; never a non-loopback address by default
DEFAULT_ROUTER_ENDPOINT = "tcp/127.0.0.1:7447"
#: seconds a publisher or recorder waits for a match before it warns that nobody is there
DEFAULT_GRACE_S = 5.0
