"""A plant tag publisher: one sample per message, ``t = i`` for i in [start, start + n), at a plant-like pace.

Waits (up to a deadline) until a subscriber matches, then puts; every 50 messages it prints
``sent I MATCHING`` (MATCHING is the publisher's matching status at that moment, so a test can see
an outage and the reconnection). After the last put, a delivery barrier (a ``get`` round trip
through the router) makes sure every put reached the router before it prints ``done`` and closes.
The pause between puts models the plant's real-time rate (and keeps the stream going while a test
kills things); it is not synchronisation.
"""
from __future__ import annotations

import time

import _common


def main() -> None:
    p = _common.parser(__doc__)
    p.add_argument("--topic", required=True)
    p.add_argument("--start", type=int, default=0)
    p.add_argument("--n", type=int, required=True)
    p.add_argument("--period", type=float, default=0.003, help="seconds between puts (plant pace)")
    args = p.parse_args()

    import numpy as np

    from cpa_stream.bus.worker import delivery_barrier
    from cpa_stream.payload import encode_samples
    from recorders.publisher import declare_publishers

    with _common.open_session(args) as session:
        pub = declare_publishers(session, [args.topic])[args.topic]
        _common.wait_until(lambda: pub.matching_status.matching, _common.START_S, f"a subscriber of {args.topic}")
        rng = np.random.default_rng(args.start)
        for i in range(args.start, args.start + args.n):
            pub.put(encode_samples([float(i)], [float(rng.standard_normal())]))
            if i % 50 == 0:
                _common.say("sent", i, pub.matching_status.matching)
            time.sleep(args.period)
        _common.wait_until(lambda: delivery_barrier(session, "plant", timeout_s=10), _common.START_S,
                           "a delivery barrier round trip through the router")
        _common.say("done")


if __name__ == "__main__":
    main()
