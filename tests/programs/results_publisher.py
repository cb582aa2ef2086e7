"""Wait for the liveliness token ``test/results-subscriber``, then publish N loops' harris/settling_time/window.

Prints ``{key: text}`` of the bus's latest documents as one JSON line on stdout, then keeps its
session open until the subscriber's token is gone (it has taken everything) before closing.
"""
from __future__ import annotations

import json

import _common
from results_subscriber import TOKEN


def main() -> None:
    p = _common.parser(__doc__)
    p.add_argument("--n", type=int, required=True)
    args = p.parse_args()

    from cpa_stream.bus.results_bus import ResultsBus

    def subscriber_alive(session) -> bool:
        return any(r.ok is not None for r in session.liveliness().get(TOKEN, timeout=1))

    with _common.open_session(args) as session:
        # the subscriber's declarations travel ahead of its liveliness token
        _common.wait_until(lambda: subscriber_alive(session), _common.START_S, f"the liveliness token {TOKEN}")
        with ResultsBus(session) as bus:
            for i in range(args.n):
                for index in ("harris", "settling_time", "window"):
                    bus.publish(f"L{i}", index, {"i": i, "index": index})
            print(json.dumps({k: v.decode() for k, v in bus.latest.items()}), flush=True)
            _common.wait_until(lambda: not subscriber_alive(session), 300, "the subscriber to take everything and leave",
                               poll_s=0.05)


if __name__ == "__main__":
    main()
