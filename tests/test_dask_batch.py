"""Batch work on a Dask cluster equals the serial run: validate panel / coverage, an archive replay, a lost worker.

The slow tests share one ``LocalCluster`` of two worker processes (one thread each, everything on
127.0.0.1, free ports, no network beyond loopback). The fast ones pin the keying that makes a retried
task harmless (:class:`cpa_stream.tasks.KeyedResults`) and the option errors.
"""
from __future__ import annotations

import json
import os
import signal

import numpy as np
import pytest

from cpa_stream.assess.bootstrap import AssessmentConfig
from cpa_stream.errors import InvalidParameterError
from cpa_stream.tasks import KeyedResults, MissingResultsError, serial_map
from cpa_stream.validation import CoverageStudyConfig, coverage_study
from cpa_stream.validation.panel_study import PanelStudyConfig, panel_study

TIMINGS = {"elapsed_s", "cost_ms", "cost_s", "wall_s"}


def _untimed(doc):
    """The document without its wall-clock fields (the only part a run's machine may change)."""
    if isinstance(doc, dict):
        return {k: _untimed(v) for k, v in doc.items() if k not in TIMINGS}
    if isinstance(doc, list | tuple):
        return [_untimed(v) for v in doc]
    return doc


# ---------------------------------------------------------------- fast: keys, not arrival, decide

def test_a_repeated_key_is_kept_once_and_counted():
    out = KeyedResults([("L", 200, 0, 2), ("L", 200, 2, 4)])
    assert out.add(("L", 200, 2, 4), "second") and out.add(("L", 200, 0, 2), "first")
    assert not out.add(("L", 200, 2, 4), "again")
    assert out.duplicates == 1
    assert list(out.complete().values()) == ["first", "second"]   # the expected order, not the arrival order


def test_a_missing_key_is_an_error_naming_it():
    out = KeyedResults(["a", "b", "c"])
    out.add("b", 1)
    with pytest.raises(MissingResultsError, match=r"2 of 3 task\(s\) returned no result \(first: \['a', 'c'\]\)"):
        out.complete()


def test_unknown_and_twice_expected_keys_are_refused():
    out = KeyedResults(["a"])
    with pytest.raises(KeyError, match="'z' is not one of this batch's 1 keys"):
        out.add("z", 0)
    with pytest.raises(ValueError, match="appears twice"):
        out.expect("a")


def test_serial_map_is_lazy_and_in_order():
    calls = []
    it = serial_map(lambda x: calls.append(x) or x, [("a", (1,)), ("b", (2,))])
    assert calls == []
    assert next(it) == ("a", 1) and calls == [1]


def test_batch_options_are_checked_before_anything_starts():
    from cpa_stream.stream.dask_runner import open_task_map

    with pytest.raises(InvalidParameterError, match="--workers: expected an integer >= 1, got 0"):
        with open_task_map(workers=0):
            pass
    with pytest.raises(InvalidParameterError, match="--scheduler, --workers: give one"):
        with open_task_map(scheduler="tcp://127.0.0.1:1", workers=2):
            pass
    with open_task_map(workers=1) as task_map:
        assert task_map is serial_map


# ---------------------------------------------------------------- slow: a two-worker LocalCluster

@pytest.fixture(scope="module")
def client():
    distributed = pytest.importorskip("distributed")
    from cpa_stream.stream.dask_runner import local_cluster

    with local_cluster(2) as cluster, distributed.Client(cluster) as c:
        c.wait_for_workers(2, timeout=120)
        yield c


def _panel_config(mc: int) -> PanelStudyConfig:
    return PanelStudyConfig(loops=("pi-integrated", "student-t"), n_values=(200,), mc=mc, reps=39,
                            kilian_methods=(), seed=7)


@pytest.mark.slow
def test_panel_on_the_cluster_equals_the_serial_run(client):
    from cpa_stream.stream.dask_runner import DaskTaskMap

    cfg = _panel_config(6)
    serial = panel_study(cfg, chunk_size=2)
    task_map = DaskTaskMap(client)
    spread = panel_study(cfg, chunk_size=2, task_map=task_map)
    assert _untimed(spread) == _untimed(serial)
    assert task_map.duplicates == 0


@pytest.mark.slow
def test_coverage_on_the_cluster_equals_the_serial_run(client):
    from cpa_stream.stream.dask_runner import DaskTaskMap

    cfg = CoverageStudyConfig(n_values=(100, 200), mc=4, assessment=AssessmentConfig(reps=39, order=4), seed=1)
    serial = coverage_study(cfg, chunk_size=1).to_dict()
    spread = coverage_study(cfg, chunk_size=3, task_map=DaskTaskMap(client, max_in_flight=3)).to_dict()
    assert _untimed(spread) == _untimed(serial)


def _busy_workers(client, timeout_s: float = 30.0) -> list[str]:
    """Workers processing a task, waited for: just after a result returns, the next chunk may not have reached
    a worker yet (the scheduler's view lags the submission), so one look can see none busy."""
    import time

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        busy = [addr for addr, keys in client.processing().items() if keys]
        if busy:
            return busy
        time.sleep(0.01)
    return []


@pytest.mark.slow
def test_a_killed_worker_loses_and_doubles_nothing(client, tmp_path):
    """SIGKILL the worker process running a chunk after the first chunk came back; its chunks are run again
    elsewhere, every window arrives once and the document equals the serial run's."""
    from cpa_stream.cli.validate import PanelDirectoryStore
    from cpa_stream.stream.dask_runner import DaskTaskMap

    cfg = _panel_config(8)
    serial = panel_study(cfg, chunk_size=1)
    killed = []

    def kill_one_busy_worker(items, total, label):
        for i, item in enumerate(items):
            if not killed:
                busy = _busy_workers(client)
                if busy:                  # else the work ran out between two polls: the assert below says so
                    pids = client.run(os.getpid, workers=busy[:1])
                    killed.extend(pids.values())
                    os.kill(killed[0], signal.SIGKILL)
            yield item

    store = PanelDirectoryStore(tmp_path, cfg.identity())
    task_map = DaskTaskMap(client, max_in_flight=4)
    spread = panel_study(cfg, chunk_size=1, store=store, progress=kill_one_busy_worker, task_map=task_map)
    assert killed, "no worker was busy after the first result"
    assert _untimed(spread) == _untimed(serial)
    chunks = sorted(p.name for p in tmp_path.glob("*_n200_*.json"))
    assert len(chunks) == 2 * 8 and len(set(chunks)) == len(chunks)
    for loop in cfg.loops:
        cells = [c for c in spread["cells"] if c["loop"] == loop]
        assert all(c["windows"] + c["n_failed"] == 8 for c in cells)
    client.wait_for_workers(2, timeout=120)       # the nanny restarts the killed worker for the next test


def _archive(tmp_path, parts: int = 3, loops: int = 3, samples: int = 300, stray: bool = False):
    """``parts`` consecutive MCAP logs of ``loops`` AR(1) loops, written with the project's own writer
    (``stray``: plus a topic no loop reads)."""
    from recorders.mcap_log import write_signals

    rng = np.random.default_rng(5)
    n = parts * samples
    y = {}
    for k in range(loops):
        e = rng.standard_normal(n)
        y[k] = np.empty(n)
        y[k][0] = e[0]
        for i in range(1, n):
            y[k][i] = 0.6 * y[k][i - 1] + e[i]
    paths = []
    for p in range(parts):
        sl = slice(p * samples, (p + 1) * samples)
        t = np.arange(n, dtype=float)[sl]
        path = tmp_path / f"plant-{p + 1:04d}.mcap"
        signals = {f"plant/a/L{k}/y": (t, y[k][sl]) for k in range(loops)}
        if stray:
            signals["plant/a/X/y"] = (t, y[0][sl])
        write_signals(path, signals, batch_size=50)
        paths.append(str(path))
    loops_toml = tmp_path / "loops.toml"
    loops_toml.write_text('[defaults]\nwindow = 200\nhop = 200\nreps = 39\nstationarity = "off"\n' + "".join(
        f'[[loop]]\nname = "L{k}"\nts_s = 1.0\ndelay_samples = 2\ny = "plant/a/L{k}/y"\n' for k in range(loops)))
    return paths, loops_toml


@pytest.mark.slow
def test_an_archive_replay_on_the_cluster_equals_the_serial_replay(client, tmp_path):
    from replay.archive import replay_archive, replay_logs
    from replay.to_pipeline import replay_config

    from cpa_stream.config import load_config
    from cpa_stream.stream.dask_runner import DaskTaskMap
    from cpa_stream.stream.runner import StreamRunner

    paths, loops_toml = _archive(tmp_path, stray=True)
    config = load_config(loops_toml)
    runner = StreamRunner(replay_config(config))          # today's replay: one pipeline, every log in turn
    read = replay_logs(paths, runner.feed)
    serial = runner.close()
    spread, spread_read = replay_archive(paths, config, shards=3, task_map=DaskTaskMap(client))
    dump = lambda w: json.dumps(_untimed(w), sort_keys=True)  # noqa: E731  (NaN-safe equality)
    assert dump(spread.windows) == dump(serial.windows)
    assert [len(v) for v in spread.windows.values()] == [4, 4, 4]   # 900 samples: windows span the files
    assert [s.to_dict() for s in spread.summary] == [s.to_dict() for s in serial.summary]
    assert spread.stats["loops"] == serial.stats["loops"]
    assert spread.stats["samples_in"] == serial.stats["samples_in"]
    assert spread_read.messages == read.messages
    assert spread.stats["unknown_topics"] == serial.stats["unknown_topics"] == {"plant/a/X/y": 18}  # counted once


@pytest.mark.slow
def test_cli_validate_panel_with_workers_equals_without(tmp_path):
    """The CLI's --workers 2 (its own LocalCluster) against the default single process."""
    from cpa_stream.cli.main import main

    common = ["validate", "panel", "--loops", "pi-integrated", "--n", "200", "--mc", "4", "--reps", "39",
              "--kilian-methods", "", "--chunk-size", "2", "--no-progress"]
    assert main([*common, "--json", str(tmp_path / "a.json")]) == 0
    assert main([*common, "--json", str(tmp_path / "b.json"), "--workers", "2"]) == 0
    a, b = (json.loads((tmp_path / f).read_text()) for f in ("a.json", "b.json"))
    assert _untimed(a) == _untimed(b)


@pytest.mark.slow
def test_cli_replay_of_an_archive_with_workers_equals_without(tmp_path):
    """``replay A B C`` in one process (today's path, every log in turn) and with ``--workers 2``."""
    from cpa_stream.cli.main import main

    paths, loops_toml = _archive(tmp_path)
    docs = {}
    for name, extra in (("serial", []), ("spread", ["--workers", "2"])):
        out = tmp_path / f"{name}.json"
        assert main(["replay", *paths, "--config", str(loops_toml), "--json", str(out),
                     "--save", str(tmp_path / f"{name}.rrd"), *extra]) == 0
        docs[name] = json.loads(out.read_text())
        assert (tmp_path / f"{name}.rrd").stat().st_size > 0
    dump = lambda d: json.dumps(_untimed(d), sort_keys=True)  # noqa: E731
    assert dump(docs["spread"]["loops"]) == dump(docs["serial"]["loops"])
    assert docs["spread"]["summary"] == docs["serial"]["summary"]
    assert [len(log["read"]["per_topic"]) for log in docs["spread"]["replay"]["logs"]] == [3, 3, 3]
    assert docs["spread"]["batch"]["shards"] >= 1
