"""Put 200 one-sample messages on ``plant/a/L1/y``, a delete of it, and one message on ``plant/b/OTHER/u``.

Before the first put it waits until both publishers match: ``plant/b/OTHER/u`` only matches the
receiver's ``plant/**`` subscriber, so both of the receiver's overlapping subscriptions are known.
Prints ``sent`` and holds its session open until released (the test first sees every message arrive).
"""
from __future__ import annotations

import _common


def main() -> None:
    args = _common.parser(__doc__).parse_args()

    import zenoh

    with _common.open_session(args) as session:
        block = zenoh.CongestionControl.BLOCK
        pub = session.declare_publisher("plant/a/L1/y", congestion_control=block)
        other = session.declare_publisher("plant/b/OTHER/u", congestion_control=block)
        _common.wait_until(lambda: pub.matching_status.matching and other.matching_status.matching, _common.START_S,
                           "the receiver's subscribers of plant/a/L1/y and plant/**")
        for k in range(200):
            pub.put(('{"t":%d,"v":1}' % k).encode())
        session.delete("plant/a/L1/y")
        other.put(b'{"t":0,"v":0}')
        _common.say("sent")
        _common.hold()


if __name__ == "__main__":
    main()
