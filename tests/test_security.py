"""Security: nobody is let in by default, TLS / mutual TLS work, limits hold, nothing executes data.

* the Zenoh config every command builds is loopback-only with multicast scouting
  off (captured at ``zenoh.open``), and a running recorder's sockets say the same;
* TLS and mutual-TLS endpoints from a Zenoh config file work end to end, with
  certificates generated here by the ``openssl`` CLI; a client without a
  certificate gets nothing through;
* payload and batch limits; ``tomllib`` configs; no ``eval`` / ``exec`` / ``pickle``;
  no writable storage; received ``put`` s on ``cpa/**`` change nothing;
* Rerun servers bound to 127.0.0.1.
"""
from __future__ import annotations

import ast
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh
from helpers_zenoh import REPO, free_port, peer_code, spawn

from cpa_stream.bus.zenoh_session import make_config
from cpa_stream.cli.main import COMMANDS, main
from cpa_stream.payload import MAX_PAYLOAD_BYTES, encode_samples

psutil = pytest.importorskip("psutil")

LOOPBACK = ("127.0.0.1", "localhost", "[::1]", "::1")
SOURCE_DIRS = ("cpa_stream", "recorders", "replay")


def _get(conf, key):
    return json.loads(conf.get_json(key))


def _host(endpoint: str) -> str:
    addr = endpoint.split("/", 1)[1].split("#")[0]
    return addr.rsplit(":", 1)[0]


def assert_safe(conf) -> None:
    assert _get(conf, "scouting/multicast/enabled") is False
    for key in ("listen/endpoints", "connect/endpoints"):
        eps = _get(conf, key)
        eps = [e for v in eps.values() for e in v] if isinstance(eps, dict) else eps
        assert all(_host(e) in LOOPBACK for e in eps), (key, eps)


# ---------------------------------------------------------------- what every command builds

class _Captured(Exception):
    pass


def _command_argv(tmp_path) -> dict[str, list[str]]:
    log = tmp_path / "l.mcap"
    from recorders.mcap_log import write_signals

    write_signals(log, {"plant/a/L/y": (np.arange(10.0), np.zeros(10))})
    return {
        "record": ["record", "--out", str(tmp_path / "r.mcap"), "--duration", "0.1"],
        "watch": ["watch", "--key", "plant/**", "--ts", "1", "--delay", "2", "--duration", "0.1",
                  "--save", str(tmp_path / "w.rrd")],
        "replay": ["replay", str(log), "--publish", "--speed", "0"],
        "simulate": ["simulate", "harris-example", "--duration", "10", "--publish", "--speed", "0"],
        "demo": ["demo", "--out", str(tmp_path / "d.rrd"), "--duration", "600"],
    }


@pytest.mark.parametrize("command", ["record", "watch", "replay", "simulate", "demo"])
def test_every_bus_command_builds_a_loopback_only_config_without_multicast(command, tmp_path, monkeypatch):
    if command not in COMMANDS:
        pytest.skip(f"{command} is not a command")
    seen = []

    def fake_open(conf, *a, **kw):
        seen.append(conf)
        raise _Captured

    monkeypatch.setattr(zenoh, "open", fake_open)
    try:
        main(_command_argv(tmp_path)[command])
    except (_Captured, SystemExit):
        pass
    assert seen, f"{command} never opened a Zenoh session"
    for conf in seen:
        assert_safe(conf)


def _listening(pid: int) -> list:
    proc = psutil.Process(pid)
    return [c for c in proc.net_connections(kind="inet") if c.status == psutil.CONN_LISTEN or c.type == 2]


def test_a_running_recorder_with_defaults_only_binds_loopback_and_no_multicast_socket(tmp_path):
    rec = spawn(["cpa_stream.cli.main", "record", "--out", str(tmp_path / "x.mcap"), "--duration", "20"])
    try:
        rec.wait_for("cpa-stream record: recording", timeout=20)
        time.sleep(0.5)
        socks = _listening(rec.popen.pid)
        assert socks, "the recorder listens somewhere (its peer endpoint)"
        assert all(c.laddr.ip in ("127.0.0.1", "::1") for c in socks), socks
        assert not [c for c in socks if c.type == 2 and c.laddr.port == 7446]  # no UDP scouting socket
    finally:
        rec.kill()


# ---------------------------------------------------------------- TLS and mutual TLS

@pytest.fixture(scope="module")
def certs(tmp_path_factory):
    openssl = shutil.which("openssl")
    if openssl is None:
        pytest.skip("openssl CLI not installed")
    d = tmp_path_factory.mktemp("certs")
    ec = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes"]

    def run(*args):
        subprocess.run([openssl, *args], cwd=d, check=True, capture_output=True, timeout=30)

    run("req", "-x509", *ec, "-keyout", "ca.key", "-out", "ca.pem", "-days", "2", "-subj", "/CN=cpa-test-ca")
    (d / "san.ext").write_text("subjectAltName=DNS:localhost,IP:127.0.0.1\n")
    for name in ("server", "client"):
        run("req", *ec, "-keyout", f"{name}.key", "-out", f"{name}.csr", "-subj", "/CN=localhost")
        run("x509", "-req", "-in", f"{name}.csr", "-CA", "ca.pem", "-CAkey", "ca.key", "-CAcreateserial",
            "-out", f"{name}.pem", "-days", "2", "-extfile", "san.ext")
    # a second CA whose client certificate the server must refuse
    run("req", "-x509", *ec, "-keyout", "rogue.key", "-out", "rogue.pem", "-days", "2", "-subj", "/CN=localhost")
    return d


def _server_file(d: Path, port: int, mtls: bool) -> Path:
    tls = {"listen_private_key": str(d / "server.key"), "listen_certificate": str(d / "server.pem")}
    if mtls:
        tls.update(root_ca_certificate=str(d / "ca.pem"), enable_mtls=True)
    f = d / f"server-{port}.json5"
    f.write_text(json.dumps({"mode": "peer", "listen": {"endpoints": [f"tls/127.0.0.1:{port}"]},
                             "transport": {"link": {"tls": tls}}}))
    return f


def _client_conf(d: Path, port: int, key: str | None, cert: str | None, ca: str = "ca.pem"):
    tls = {"root_ca_certificate": str(d / ca)}
    if key:
        tls.update(connect_private_key=str(d / key), connect_certificate=str(d / cert), enable_mtls=True)
    f = d / f"client-{port}-{key}.json5"
    f.write_text(json.dumps({"mode": "peer", "connect": {"endpoints": [f"tls/127.0.0.1:{port}"]},
                             "transport": {"link": {"tls": tls}}}))
    return make_config(None, config_file=f)


def _publish(conf, n: int, start: int, wait_s: float) -> bool:
    from recorders.publisher import declare_publishers, wait_matching

    with zenoh.open(conf) as s:
        pubs = declare_publishers(s, ["plant/a/L/y"])
        if not wait_matching(pubs.values(), wait_s):
            return False
        for i in range(start, start + n):
            pubs["plant/a/L/y"].put(encode_samples([float(i)], [float(i)]))
        time.sleep(0.3)
    return True


def _tls_recorder(tmp_path, certs, mtls: bool, n: int):
    port = free_port()
    f = _server_file(certs, port, mtls)
    conf = make_config(None, config_file=f)
    assert _get(conf, "connect/endpoints") == [], "a TLS listener must not also dial plain TCP :7447"
    rec = spawn(["cpa_stream.cli.main", "record", "--out", str(tmp_path / "tls.mcap"), "--zenoh-config", str(f),
                 "--max-messages", str(n), "--duration", "30", "--json", "-"])
    rec.wait_for("cpa-stream record: recording", timeout=20)
    return port, rec


def _recorded(tmp_path) -> list[float]:
    from replay.mcap_log import load_signals

    signals, report = load_signals(tmp_path / "tls.mcap")
    assert not report.stopped_early
    return signals["plant/a/L/y"].t.tolist() if signals else []


def test_tls_endpoint_from_a_zenoh_config_file_records_everything(tmp_path, certs):
    port, rec = _tls_recorder(tmp_path, certs, mtls=False, n=20)
    try:
        assert _publish(_client_conf(certs, port, None, None), 20, 0, 15)
        rc, out, err = rec.finish(timeout=30)
    finally:
        rec.kill()
    assert rc == 0, err
    assert _recorded(tmp_path) == [float(i) for i in range(20)]


def test_mutual_tls_lets_in_only_clients_with_a_certificate_from_the_ca(tmp_path, certs):
    port, rec = _tls_recorder(tmp_path, certs, mtls=True, n=10)
    try:
        plain = make_config("peer", connect=[f"tcp/127.0.0.1:{port}"], listen=["tcp/127.0.0.1:0"])
        assert not _publish(plain, 3, 300, 1.0)                                              # plain TCP
        assert not _publish(_client_conf(certs, port, None, None), 5, 100, 1.0)              # no certificate
        assert not _publish(_client_conf(certs, port, "rogue.key", "rogue.pem"), 5, 200, 1.0)  # wrong CA
        assert _publish(_client_conf(certs, port, "client.key", "client.pem"), 10, 0, 15)
        rc, out, err = rec.finish(timeout=30)
    finally:
        rec.kill()
    assert rc == 0, err
    assert _recorded(tmp_path) == [float(i) for i in range(10)]  # nothing from the refused clients


# ---------------------------------------------------------------- limits

def test_payload_and_batch_limits_hold_in_the_pipeline():
    from cpa_stream.config import load_config
    from cpa_stream.stream import Pipeline

    cfg = load_config('[defaults]\nwindow = 100\nhop = 100\nmax_order = 4\n[[loop]]\nname = "L"\nts_s = 1.0\n'
                      'delay_samples = 2\ny = "plant/a/L/y"\n')
    events = []
    with Pipeline(cfg, assess=lambda y, **kw: None, on_result=lambda r: None, on_event=events.append,
                  mode="inline") as p:
        p.feed("plant/a/L/y", b" " * (MAX_PAYLOAD_BYTES + 1))
        p.feed("plant/a/L/y", b'{"t":[' + b"0," * 1_000_000 + b'0],"v":[0]}')
        assert p.stats()["bad_messages"] == 2 and p.stats()["samples_in"] == 0
    msgs = [e.message for e in events if e.kind == "bad_message"]
    assert f"exceed max_bytes={MAX_PAYLOAD_BYTES}" in msgs[0] and "exceeds max_samples=1000000" in msgs[1]


# ---------------------------------------------------------------- nothing executes data

def _sources() -> list[Path]:
    return sorted(p for d in SOURCE_DIRS for p in (REPO / d).rglob("*.py"))


def _calls_and_imports(path: Path):
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            f = node.func
            name = f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else ""
            yield "call", name, node
        elif isinstance(node, ast.Import):
            for a in node.names:
                yield "import", a.name.split(".")[0], node
        elif isinstance(node, ast.ImportFrom) and node.module:
            yield "import", node.module.split(".")[0], node


def test_no_eval_exec_or_pickle_anywhere_in_the_package():
    bad = []
    for path in _sources():
        where = path.relative_to(REPO)
        for kind, name, node in _calls_and_imports(path):
            if kind == "call" and isinstance(node.func, ast.Name) and name in {"eval", "exec", "compile", "__import__"}:
                bad.append(f"{where}:{node.lineno} {name}()")
            if kind == "import" and name in {"pickle", "marshal", "shelve", "dill", "cloudpickle", "yaml"}:
                bad.append(f"{where}:{node.lineno} import {name}")
            if kind == "call" and any(k.arg == "allow_pickle" and not (isinstance(k.value, ast.Constant)
                                                                      and k.value.value is False)
                                      for k in node.keywords):
                bad.append(f"{where}:{node.lineno} allow_pickle")
    assert len(_sources()) > 30 and not bad, bad


def test_config_and_model_files_are_parsed_with_tomllib():
    text = {p.relative_to(REPO).as_posix(): p.read_text() for p in _sources()}
    assert "tomllib.loads" in text["cpa_stream/config/toml.py"]           # the one TOML loader
    assert "parse_toml" in text["cpa_stream/config/loops.py"] and "parse_toml" in text["cpa_stream/config/model_file.py"]
    other_parsers = {"toml", "tomli", "json5", "pyjson5", "yaml", "configparser"}
    bad = [f"{p.relative_to(REPO)} imports {name}" for p in _sources()
           for kind, name, _ in _calls_and_imports(p) if kind == "import" and name in other_parsers]
    assert not bad, bad


def _handlers_reading_query_payload(path: Path) -> list[str]:
    """Query handlers (functions given to ``declare_queryable``) that touch their query's ``payload``."""
    tree = ast.parse(path.read_text())
    handlers = {a.attr if isinstance(a, ast.Attribute) else getattr(a, "id", None)
                for n in ast.walk(tree) if isinstance(n, ast.Call) and getattr(n.func, "attr", "") == "declare_queryable"
                for a in n.args[1:2]}
    bad = []
    for fn in ast.walk(tree):
        if isinstance(fn, ast.FunctionDef) and fn.name in handlers:
            params = {a.arg for a in fn.args.args} - {"self"}
            bad += [fn.name for n in ast.walk(fn) if isinstance(n, ast.Attribute) and n.attr == "payload"
                    and isinstance(n.value, ast.Name) and n.value.id in params]
    return bad


def test_no_writable_storage_and_every_queryable_is_read_only():
    """No storage; a module that answers queries never subscribes and never reads what a query carries."""
    with_queryable = []
    for path in _sources():
        src = path.read_text()
        where = path.relative_to(REPO).as_posix()
        names = {name for kind, name, _ in _calls_and_imports(path) if kind == "call"}
        assert not any(n.startswith("declare_storage") for n in names) and "storage_manager" not in src, where
        if "declare_queryable" in names:
            with_queryable.append(where)
            assert "declare_subscriber" not in names, f"{where} answers queries and also subscribes"
            assert not _handlers_reading_query_payload(path), f"{where} reads what a query carries"
    assert "cpa_stream/bus/results_bus.py" in with_queryable


def test_puts_and_query_payloads_on_cpa_change_no_result(tmp_path):
    """The results queryable answers from memory; puts by others and query payloads are ignored."""
    from cpa_stream.bus.results_bus import ResultsBus

    port = free_port()
    with zenoh.open(make_config("peer", listen=[f"tcp/127.0.0.1:{port}"], connect=[])) as s, ResultsBus(s) as bus:
        bus.publish("FIC101", "harris", {"xi": 1.5})
        other = spawn(peer_code(connect_ports=[port]) + """
import json
time.sleep(1.0)
session.put("cpa/FIC101/harris", b'{"xi": 99}')
session.put("cpa/EVIL/harris", b'{"xi": 0}')
session.delete("cpa/FIC101/harris")
time.sleep(0.3)
r = [(str(x.ok.key_expr), x.ok.payload.to_bytes().decode()) for x in session.get("cpa/**", payload=b"DROP", timeout=5)
     if x.ok is not None]
print(json.dumps(r))
session.close()
""")
        rc, out, err = other.finish(timeout=30)
    assert rc == 0, err
    assert json.loads(out.strip().splitlines()[-1]) == [["cpa/FIC101/harris", '{"xi":1.5}']]
    assert bus.latest == {"cpa/FIC101/harris": b'{"xi":1.5}'}


# ---------------------------------------------------------------- Rerun servers

SERVE = r"""
import sys, time, argparse
sys.path.insert(0, {repo!r})
from recorders.rerun_sink import RecordingTarget, open_recording
rec = open_recording(RecordingTarget(serve=True), "cpa-stream-test")
print("serving", file=sys.stderr, flush=True)
time.sleep(30)
"""


def test_rerun_serve_binds_loopback_only():
    """--serve: every listening socket of the serving process and its children is on loopback."""
    proc = spawn(SERVE.format(repo=str(REPO)))
    try:
        proc.wait_for("serving", timeout=30)
        time.sleep(0.5)
        tree = [psutil.Process(proc.popen.pid), *psutil.Process(proc.popen.pid).children(recursive=True)]
        socks = [c for p in tree for c in p.net_connections(kind="inet") if c.status == psutil.CONN_LISTEN]
        assert socks and all(c.laddr.ip in ("127.0.0.1", "::1") for c in socks), socks
    finally:
        proc.kill()
    # the server child must not outlive a parent killed with SIGKILL (no orphan holding the ports)
    gone, alive = psutil.wait_procs(tree[1:], timeout=10)
    assert not alive, alive


def test_command_line_rerun_servers_are_told_to_bind_loopback():
    """Every place that starts a Rerun server process passes --bind 127.0.0.1 (Rerun's server defaults to 0.0.0.0)."""
    offenders = []
    for path in _sources():
        src = path.read_text()
        if "serve-web" in src or "serve-grpc" in src or "rr.server.Server(" in src:
            if "127.0.0.1" not in src:
                offenders.append(str(path.relative_to(REPO)))
    assert not offenders, offenders


def test_a_config_file_that_sets_listen_dials_nobody(tmp_path):
    """Regression: the file's listener got a plain-TCP connect to 127.0.0.1:7447 added behind its back."""
    f = tmp_path / "z.json5"
    f.write_text('{ listen: { endpoints: ["tcp/127.0.0.1:17010"] } }')
    assert _get(make_config(None, config_file=f), "connect/endpoints") == []
    assert _get(make_config(None, config_file=f, connect=["tcp/127.0.0.1:17011"]), "connect/endpoints") == [
        "tcp/127.0.0.1:17011"]
