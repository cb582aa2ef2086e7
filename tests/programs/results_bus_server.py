"""A ResultsBus holding N window records (every fifth incomplete) plus one verbatim-chunk key.

Prints ``ready COUNT`` once its queryable is declared and every record published; answers
queries until the file ``--stop`` exists (or the deadline), then prints its state as one JSON
line on stdout: ``{"latest": {key: text}, "queries": Q, "replies": R}``.
"""
from __future__ import annotations

import json
from pathlib import Path

import _common


def record(i: int) -> dict:
    return {"loop": f"L{i}", "window": 7, "complete": i % 5 != 0, "seed": i,
            "assessment": None if i % 5 == 0 else {
                "start_s": 0.0, "end_s": 99.0, "n": 100, "stationary": True, "order": 2,
                "harris": {"xi": 1.0 + i / 1000}, "settling_time": {"value": i % 9}}}


def main() -> None:
    p = _common.parser(__doc__)
    p.add_argument("--n", type=int, required=True)
    p.add_argument("--stop", type=Path, required=True, help="serve until this file exists")
    args = p.parse_args()

    from cpa_stream.bus.results_bus import ResultsBus

    with _common.open_session(args) as session, ResultsBus(session) as bus:
        for i in range(args.n):
            bus.publish_record(record(i))
        bus.publish("@verb", "window", {"odd": True})
        _common.say("ready", len(bus.latest))
        _common.wait_until(args.stop.exists, 600, f"the stop file {args.stop}", poll_s=0.05)
        print(json.dumps({"latest": {k: v.decode() for k, v in bus.latest.items()}, "queries": bus.queries,
                          "replies": bus.replies}), flush=True)


if __name__ == "__main__":
    main()
