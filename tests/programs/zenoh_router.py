"""A Python session in router mode on tcp/127.0.0.1:PORT; prints ``router up`` once open, holds until released/killed."""
from __future__ import annotations

import _common


def main() -> None:
    args = _common.parser(__doc__).parse_args()
    args.mode = "router"
    with _common.open_session(args):
        _common.say("router up")
        _common.hold()


if __name__ == "__main__":
    main()
