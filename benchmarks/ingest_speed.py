"""Ingest-path speed: payload codec and MCAP log I/O, as ratios to baselines timed in the same run.

    OPENBLAS_NUM_THREADS=1 python benchmarks/ingest_speed.py [--batch 1000] [--messages 2000]

Baselines: ``json.loads`` / ``json.dumps`` of the same payload (the codec's floor),
mcap's own ``Writer`` and indexed ``make_reader`` (what our writer/reader wrap).
A ratio near 1 means the wrapper costs little over what it wraps.
"""
from __future__ import annotations

import argparse
import io
import json
import sys
import time
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from mcap.writer import CompressionType, IndexType, Writer

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from cpa_stream.payload import decode_samples, encode_samples  # noqa: E402
from recorders.mcap_log import McapLogWriter  # noqa: E402
from replay.mcap_log import iter_raw, iter_samples  # noqa: E402

TOPIC = "plant/area1/FIC101/y"


def best_of(fn, repeat=5) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=1000, help="samples per message")
    ap.add_argument("--messages", type=int, default=2000, help="messages in the log")
    a = ap.parse_args()
    rng = np.random.default_rng(0)
    t, v = np.arange(a.batch) * 0.1, rng.standard_normal(a.batch)
    raw = encode_samples(t, v)
    obj = json.loads(raw)
    k = 200
    base_dec = best_of(lambda: [json.loads(raw) for _ in range(k)]) / k
    dec = best_of(lambda: [decode_samples(raw) for _ in range(k)]) / k
    base_enc = best_of(lambda: [json.dumps(obj, separators=(",", ":")) for _ in range(k)]) / k
    enc = best_of(lambda: [encode_samples(t, v) for _ in range(k)]) / k
    print(f"decode {a.batch}-sample batch: {dec * 1e6:8.1f} us  ({a.batch / dec / 1e6:.2f} M samples/s), "
          f"json.loads {base_dec * 1e6:.1f} us, ratio {dec / base_dec:.2f}")
    print(f"encode {a.batch}-sample batch: {enc * 1e6:8.1f} us, json.dumps {base_enc * 1e6:.1f} us, ratio {enc / base_enc:.2f}")

    small = [encode_samples([i * 0.1], [float(i)]) for i in range(a.messages)]

    def ours() -> bytes:
        buf = io.BytesIO()
        with McapLogWriter(buf) as w:
            for i, p in enumerate(small):
                w.write(TOPIC, p, i, i)
        return buf.getvalue()

    def theirs() -> None:
        w = Writer(io.BytesIO(), compression=CompressionType.ZSTD, index_types=IndexType.CHUNK)
        w.start()
        sid = w.register_schema("s", "jsonschema", b"{}")
        cid = w.register_channel(TOPIC, "json", sid)
        for i, p in enumerate(small):
            w.add_message(cid, log_time=i, data=p, publish_time=i)
        w.finish()

    data = ours()
    n = a.messages
    tw, tb = best_of(ours, 3), best_of(theirs, 3)
    print(f"write {n} msgs: {n / tw / 1e3:7.1f} k msg/s, mcap Writer {n / tb / 1e3:.1f} k msg/s, ratio {tw / tb:.2f}")
    tr = best_of(lambda: sum(1 for _ in iter_raw(io.BytesIO(data))), 3)
    tm = best_of(lambda: sum(1 for _ in make_reader(io.BytesIO(data)).iter_messages()), 3)
    ts = best_of(lambda: sum(1 for _ in iter_samples(io.BytesIO(data))), 3)
    print(f"read raw {n} msgs: {n / tr / 1e3:7.1f} k msg/s, mcap make_reader {n / tm / 1e3:.1f} k msg/s, ratio {tr / tm:.2f}")
    print(f"read + decode:  {n / ts / 1e3:7.1f} k msg/s")


if __name__ == "__main__":
    main()
