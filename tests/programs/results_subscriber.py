"""Subscribe ``cpa/**``; once subscribed, declare the liveliness token ``test/results-subscriber``.

When ``--n`` distinct keys have arrived (or the deadline passed) print ``{key: [text, encoding]}``
as one JSON line on stdout, undeclare the token (the publisher's signal that it may close) and exit.
"""
from __future__ import annotations

import json
import threading

import _common

TOKEN = "test/results-subscriber"


def main() -> None:
    p = _common.parser(__doc__)
    p.add_argument("--n", type=int, required=True)
    args = p.parse_args()
    got: dict[str, tuple[str, str]] = {}
    lock = threading.Lock()

    def take(s) -> None:
        with lock:
            got[str(s.key_expr)] = (s.payload.to_bytes().decode(), str(s.encoding))

    with _common.open_session(args) as session:
        sub = session.declare_subscriber("cpa/**", take)
        token = session.liveliness().declare_token(TOKEN)
        _common.say("subscribed")
        deadline_s = 300
        try:
            _common.wait_until(lambda: len(got) >= args.n, deadline_s, f"{args.n} distinct result keys")
        finally:
            with lock:
                print(json.dumps(got), flush=True)
        token.undeclare()
        sub.undeclare()


if __name__ == "__main__":
    main()
