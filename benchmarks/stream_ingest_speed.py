"""Ingest through Zenoh into window buffers: samples/s, batched and one-sample messages.

    OPENBLAS_NUM_THREADS=1 python benchmarks/stream_ingest_speed.py [--samples 2000000] [--singles 100000]

A publisher *process* puts the samples of ``--topics`` loops over loopback TCP
(peer to peer, multicast scouting off, ``CongestionControl.BLOCK``) as fast as it
can; this process receives them with :class:`cpa_stream.bus.zenoh_source.ZenohSource`.

Two receivers, timed in the same run on the same traffic shape:

* **baseline**: the source with a sink that only counts (Zenoh + the Python
  callback: the floor any Python consumer pays);
* **pipeline**: the source feeding :meth:`cpa_stream.stream.Pipeline.feed`
  (decode, align, window buffers, incremental AR, job submission; the
  assessment is a no-op stand-in so only ingest is measured).

Printed: samples/s of each and the ratio pipeline / baseline (1 = ingest costs
nothing over receiving). ``benchmarks/ingest_speed.py`` covers the codec and MCAP
part. Timings on a shared machine are noisy.
"""
from __future__ import annotations

import argparse
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
from cpa_stream.bus.zenoh_session import make_config, open_session  # noqa: E402
from cpa_stream.bus.zenoh_source import ZenohSource  # noqa: E402
from cpa_stream.config import load_config  # noqa: E402
from cpa_stream.stream import Pipeline  # noqa: E402

PUBLISHER = r"""
import sys, time, json, zenoh, numpy as np
sys.path.insert(0, {repo!r})
from cpa_stream.bus.zenoh_session import make_config
from cpa_stream.payload import encode_samples
from recorders.publisher import declare_publishers, wait_matching
port, topics, n, batch = {port}, {topics}, {n}, {batch}
keys = [f"plant/bench/L{{k:03d}}/y" for k in range(topics)]
y = np.random.default_rng(0).standard_normal(n)
t = np.arange(n, dtype=float)
payloads = [encode_samples(t[s:s + batch], y[s:s + batch]) for s in range(0, n, batch)]
with zenoh.open(make_config("peer", connect=[f"tcp/127.0.0.1:{{port}}"], listen=["tcp/127.0.0.1:0"])) as s:
    pubs = declare_publishers(s, keys)
    assert wait_matching(pubs.values(), 20)
    time.sleep(0.3)
    for p in payloads:
        for k in keys:
            pubs[k].put(p)
    sys.stdin.read()  # closing the session drops what is still queued: stay until the receiver has it all
"""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def run_case(topics: int, n: int, batch: int, with_pipeline: bool) -> float:
    """Samples/s received (first to last message) for one receiver kind."""
    port = free_port()
    keys = [f"plant/bench/L{k:03d}/y" for k in range(topics)]
    messages = topics * -(-n // batch)
    marks: list[float] = []
    pipeline = None
    if with_pipeline:
        body = "".join(f'[[loop]]\nname = "L{k:03d}"\nts_s = 1.0\ndelay_samples = 3\ny = "{key}"\n'
                       for k, key in enumerate(keys))
        cfg = load_config(f'[defaults]\nwindow = 1000\nhop = 500\nmax_order = 10\nstationarity = "off"\n{body}')
        pipeline = Pipeline(cfg, assess=lambda y, **kw: None)

    def sink(topic, data, ns):
        if not marks:
            marks.append(time.perf_counter())
        if pipeline is not None:
            pipeline.feed(topic, data, ns)

    with open_session(make_config("peer", listen=[f"tcp/127.0.0.1:{port}"], connect=[])) as session:
        src = ZenohSource(session, sink, ["plant/bench/**"]).start()
        env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
        code = PUBLISHER.format(repo=str(REPO), port=port, topics=topics, n=n, batch=batch)
        pub = subprocess.Popen([sys.executable, "-c", code], env=env, stdin=subprocess.PIPE)
        ok = src.wait_for(messages, timeout_s=600)
        end = time.perf_counter()
        pub.stdin.close()
        pub.wait(60)
        src.stop()
    if pipeline is not None:
        pipeline.close()
    if not ok:
        raise SystemExit(f"only {src.stats.messages} of {messages} messages arrived")
    return topics * n / (end - marks[0])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=2_000_000, help="samples in total, batched case")
    ap.add_argument("--singles", type=int, default=100_000, help="one-sample messages in total")
    ap.add_argument("--topics", type=int, default=10)
    a = ap.parse_args()
    cases = [("batched (1000 samples/msg)", a.samples // a.topics, 1000),
             ("one sample per message", a.singles // a.topics, 1)]
    for label, n, batch in cases:
        base = run_case(a.topics, n, batch, with_pipeline=False)
        pipe = run_case(a.topics, n, batch, with_pipeline=True)
        print(f"{label:28s} {a.topics} topics x {n} samples: baseline {base / 1e6:.3f} M samples/s, "
              f"pipeline {pipe / 1e6:.3f} M samples/s, pipeline / baseline = {pipe / base:.2f}")


if __name__ == "__main__":
    main()
