"""Query a ResultsBus with each selector; print ``{selector: [[key, text], ...]}`` as one JSON line on stdout.

First waits until this session has met the bus's queryable (a ``get`` of ``cpa/L0/window`` answered).
"""
from __future__ import annotations

import json

import _common


def main() -> None:
    p = _common.parser(__doc__)
    p.add_argument("selectors", nargs="+")
    args = p.parse_args()

    import zenoh

    with _common.open_session(args) as session:
        _common.wait_until(lambda: [r for r in session.get("cpa/L0/window", timeout=2) if r.ok is not None],
                           _common.START_S, "the results bus to answer cpa/L0/window")
        # A reply channel deeper than the replies: with Zenoh's default FIFO (256) a get of 300 replies hung past
        # its timeout in ~1 run in 10 on this machine (0 in 90 with this one), whichever bus answered.
        got = {sel: sorted((str(r.ok.key_expr), r.ok.payload.to_bytes().decode())
                           for r in session.get(sel, timeout=30, handler=zenoh.handlers.FifoChannel(1 << 16))
                           if r.ok is not None)
               for sel in args.selectors}
        print(json.dumps(got), flush=True)


if __name__ == "__main__":
    main()
