"""Publish the recorder tests' messages (``recorder_messages.payload``) on its ``TOPICS``, alternating.

Waits until the recorder's subscriber matches every publisher, prints ``publishing``, puts messages
``start, start+1, ...`` (``--n`` of them, or with ``--forever`` until killed, paced by ``--period``
like a live plant), prints ``sent N``, then

* by default lingers until the recorder leaves (it stops at ``--max-messages``): nothing is cut in flight;
* with ``--hold``, keeps its session open until the test releases it (closes stdin), so the test can
  first see the messages in the recorder's file.
"""
from __future__ import annotations

import time

import _common


def main() -> None:
    p = _common.parser(__doc__)
    p.add_argument("--start", type=int, default=0)
    p.add_argument("--n", type=int, default=None)
    p.add_argument("--forever", action="store_true", help="put until killed")
    p.add_argument("--period", type=float, default=0.002, help="seconds between puts with --forever (plant pace)")
    p.add_argument("--malformed-at", type=int, default=-1, help="send garbage instead of message I")
    p.add_argument("--delete-first", action="store_true", help="put a delete on the first topic before publishing")
    p.add_argument("--hold", action="store_true", help="after sending, hold the session open until released")
    args = p.parse_args()
    if args.forever == (args.n is not None):
        p.error("give exactly one of --n and --forever")

    from recorder_messages import TOPICS, payload

    from recorders.publisher import declare_publishers

    with _common.open_session(args) as session:
        pubs = declare_publishers(session, TOPICS)
        _common.wait_until(lambda: all(p.matching_status.matching for p in pubs.values()), _common.START_S,
                           "the recorder's subscriber to match every topic")
        _common.say("publishing")
        if args.delete_first:
            session.delete(TOPICS[0])
        i = args.start
        while args.forever or i < args.start + args.n:
            pubs[TOPICS[i % 2]].put(b"garbage, not JSON" if i == args.malformed_at else payload(i))
            i += 1
            if args.forever:
                time.sleep(args.period)
        _common.say("sent", i - args.start)
        if args.hold:
            _common.hold()
        else:
            _common.wait_until(lambda: not any(p.matching_status.matching for p in pubs.values()), _common.START_S,
                               "the recorder to leave (it stops after --max-messages)")


if __name__ == "__main__":
    main()
