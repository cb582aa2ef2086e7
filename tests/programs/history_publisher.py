"""The plant historian of the scale test: publishes loops' ``y`` in batches and answers ``_time`` history queries.

Each loop k (index i) is an AR(1) ``lfilter([1], [1, -0.5], rng(100 + i).standard_normal(N))`` on
``plant/s/<k>/y``. It waits for the file ``--go`` (the test creates it once every worker is
subscribed), then until every publisher matches, prints ``publishing``, puts the batches with
``--pause`` seconds between them (the plant's pace: the test kills a worker mid-stream), prints
``published`` and keeps answering history queries until released. With ``--gate K:FILE`` (repeatable)
it stops before batch K, prints ``gate K``, and goes on once FILE exists (the test changes the fleet there).
"""
from __future__ import annotations

import time
from pathlib import Path

import _common


def main() -> None:
    p = _common.parser(__doc__)
    p.add_argument("--loops", nargs="+", required=True)
    p.add_argument("--n", type=int, required=True)
    p.add_argument("--batch", type=int, required=True)
    p.add_argument("--pause", type=float, required=True, help="seconds between batches (plant pace)")
    p.add_argument("--go", type=Path, required=True, help="start publishing once this file exists")
    p.add_argument("--gate", action="append", default=[], metavar="K:FILE",
                   help="before batch K (0-based), wait for FILE")
    args = p.parse_args()

    import numpy as np
    import zenoh
    from scipy.signal import lfilter

    from cpa_stream.bus.history import HistoryServer
    from cpa_stream.payload import encode_samples

    with _common.open_session(args) as session:
        hist = HistoryServer(session, "plant/**")
        ys = {k: lfilter([1.0], [1.0, -0.5], np.random.default_rng(100 + i).standard_normal(args.n))
              for i, k in enumerate(args.loops)}
        pubs = {k: session.declare_publisher(f"plant/s/{k}/y", congestion_control=zenoh.CongestionControl.BLOCK)
                for k in args.loops}
        _common.wait_until(args.go.exists, 600, f"the go file {args.go}", poll_s=0.02)
        _common.wait_until(lambda: all(p.matching_status.matching for p in pubs.values()), _common.START_S,
                           "a subscriber for every loop's tag")
        gates = {int(k): Path(f) for k, f in (g.split(":", 1) for g in args.gate)}
        _common.say("publishing")
        for b, s in enumerate(range(0, args.n, args.batch)):
            if b in gates:
                _common.say(f"gate {b}")
                _common.wait_until(gates[b].exists, 600, f"the gate file {gates[b]}", poll_s=0.02)
            t = np.arange(s, s + args.batch, dtype=float)
            for k in args.loops:
                hist.add(f"plant/s/{k}/y", t, ys[k][s:s + args.batch])
                pubs[k].put(encode_samples(t, ys[k][s:s + args.batch]))
            time.sleep(args.pause)
        _common.say("published")
        _common.hold()                 # keep answering history queries until the test ends


if __name__ == "__main__":
    main()
