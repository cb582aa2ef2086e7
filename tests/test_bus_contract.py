"""The bus contract (issue 13, "Zenoh and trust"): defaults that meet, warnings when nobody is there, trust.

Every multi-process test runs real Zenoh sessions in separate processes over
loopback and waits on conditions (stderr lines, exits), not on sleeps.

* the README's historian journey, ``record --key 'plant/**' --out LOG.mcap`` and
  ``simulate … --publish``, both **without endpoints**, records every message;
  a second station on the same host joins the first instead of failing;
* a publisher with no subscriber, a recorder with no publisher, warn; ``status``
  with no peer says so and exits 2;
* a Zenoh config file is parsed: words in its comments change nothing;
* ``status`` survives hostile worker documents;
* ``watch`` resumes from its own ``--state`` log only, unless ``--resume-from-bus``,
  and then never past the data's own time; ``lost_windows`` is reported with no
  history source even before a window is published;
* ``replay`` / ``assess`` topic filters are Zenoh key expressions, as in ``watch``.
"""
from __future__ import annotations

import json
import signal
import textwrap
import uuid

import numpy as np
import pytest
import zenoh
from helpers_zenoh import free_port, peer_code, spawn

from cpa_stream.bus.worker_document import WorkerDocumentError, parse_worker_document
from cpa_stream.bus.zenoh_session import DEFAULT_ROUTER_ENDPOINT, STATION_RETRY, make_config
from cpa_stream.cli.main import main
from cpa_stream.errors import InvalidParameterError


def _get(conf, key):
    return json.loads(conf.get_json(key))


# ---------------------------------------------------------------- defaults and config files (no session)

def test_stations_listen_where_dialers_connect_by_default():
    station, dialer = make_config(None, role="station"), make_config(None)
    assert _get(station, "listen/endpoints") == [DEFAULT_ROUTER_ENDPOINT] == _get(dialer, "connect/endpoints")
    assert _get(station, "connect/endpoints") == [] and _get(dialer, "listen/endpoints") == ["tcp/127.0.0.1:0"]
    assert _get(station, "scouting/multicast/enabled") is False is _get(dialer, "scouting/multicast/enabled")
    # told where to connect, a station does not also take the port
    told = make_config(None, connect=["tcp/127.0.0.1:17001"], role="station")
    assert _get(told, "listen/endpoints") == ["tcp/127.0.0.1:0"]


def test_stations_reconnect_quickly_unless_the_file_says_otherwise(tmp_path):
    # a recorder must be back before the workers publish again after a router returns (no replay in pub/sub)
    for conf in (make_config("client", role="station"), make_config("client", connect=["tcp/127.0.0.1:17003"],
                                                                    role="station")):
        assert _get(conf, "connect/retry") == {**STATION_RETRY, "period_increase_factor": 2.0}
    assert _get(make_config("client"), "connect/retry") is None                  # a dialer keeps Zenoh's
    f = tmp_path / "z.json5"
    f.write_text('{ connect: { retry: { period_init_ms: 2000, period_max_ms: 8000 } } }')
    assert _get(make_config("client", config_file=f, role="station"), "connect/retry")["period_max_ms"] == 8000


def test_words_in_a_config_files_comments_do_not_turn_the_safe_defaults_off(tmp_path):
    f = tmp_path / "z.json5"
    f.write_text('{\n  // multicast: we never want multicast; listen and connect come from the CLI\n'
                 '  /* "listen": { endpoints: ["tcp/0.0.0.0:7447"] } */\n  mode: "peer",\n}\n')
    for role in ("station", "dialer"):
        conf = make_config(None, config_file=f, role=role)
        assert _get(conf, "scouting/multicast/enabled") is False
        eps = _get(conf, "listen/endpoints") + _get(conf, "connect/endpoints")
        assert eps and all("127.0.0.1" in e for e in eps), eps


def test_what_a_config_file_sets_is_kept(tmp_path):
    f = tmp_path / "z.json5"
    f.write_text('{ scouting: { multicast: { enabled: true } }, listen: { endpoints: ["tcp/127.0.0.1:17002"] } }')
    conf = make_config(None, config_file=f, role="station")
    assert _get(conf, "scouting/multicast/enabled") is True                # the user's word
    assert _get(conf, "listen/endpoints") == ["tcp/127.0.0.1:17002"] and _get(conf, "connect/endpoints") == []


# ---------------------------------------------------------------- the README journey, real processes

def _load(path):
    from replay.mcap_log import load_signals

    signals, report = load_signals(path)
    assert not report.stopped_early, report.summary()
    return signals, report


@pytest.mark.slow
def test_the_readme_historian_journey_records_every_message_with_default_endpoints(tmp_path):
    """``record --key 'plant/**' --out LOG.mcap`` + ``simulate … --publish``, no endpoint given anywhere."""
    area = f"journey{uuid.uuid4().hex[:8]}"      # other runs on this host may use the default port too
    out, out2 = tmp_path / "LOG.mcap", tmp_path / "LOG2.mcap"
    rec = spawn(["cpa_stream.cli.main", "record", "--key", "plant/**", "--out", str(out), "--json", "-"])
    rec2 = None
    try:
        rec.wait_for("cpa-stream record: recording", timeout=30)
        # a second station on the same host: the port is taken, it joins the first one instead of failing
        rec2 = spawn(["cpa_stream.cli.main", "record", "--key", f"plant/{area}/**", "--out", str(out2), "--json", "-"])
        rec2.wait_for("cpa-stream record: recording", timeout=30)
        sim = spawn(["cpa_stream.cli.main", "simulate", "harris-example", "--duration", "600", "--seed", "1",
                     "--publish", "--speed", "0", "--wait-subscribers", "20", "--area", area, "--json", "-"])
        rc, sout, serr = sim.finish(timeout=120)
        assert rc == 0, serr
        published = json.loads(sout)["published"]
        assert published["messages"] > 0 and published["unmatched_topics"] == []
        for p in (rec, rec2):
            p.popen.send_signal(signal.SIGINT)
        rrc, rout, rerr = rec.finish(timeout=30)
        rrc2, rout2, rerr2 = rec2.finish(timeout=30)
    finally:
        rec.kill()
        if rec2 is not None:
            rec2.kill()
    assert (rrc, rrc2) == (0, 0), rerr + rerr2
    signals, report = _load(out)
    mine = {t: n for t, n in report.per_topic.items() if t.startswith(f"plant/{area}/")}
    assert sum(mine.values()) == published["messages"]                  # every message, none lost
    assert sorted(mine) == sorted(json.loads(sout)["topics"])
    assert len(signals[f"plant/{area}/harris-example/y"].t) == json.loads(sout)["n_samples"]
    assert "is taken" in rerr2                                          # it said how it joined
    assert json.loads(rout2)["messages"] > 0


@pytest.mark.slow
def test_a_publisher_with_nobody_listening_warns_and_lists_what_went_nowhere(tmp_path):
    port = free_port()                          # nobody listens there
    sim = spawn(["cpa_stream.cli.main", "simulate", "harris-example", "--duration", "600", "--publish",
                 "--speed", "200", "--match-grace", "0.5", "-e", f"tcp/127.0.0.1:{port}", "--json", "-"])
    sim.wait_for(r"no subscriber matched any of 7 key\(s\) after 0.5 s", timeout=60)
    rc, out, err = sim.finish(timeout=60)
    assert rc == 0, err
    js = json.loads(out)
    assert sorted(js["published"]["unmatched_topics"]) == sorted(js["topics"])
    assert "no subscriber matched 7 of 7 topic(s)" in err


@pytest.mark.slow
def test_a_recorder_that_receives_nothing_says_whether_any_peer_is_there(tmp_path):
    port = free_port()
    rec = spawn(["cpa_stream.cli.main", "record", "--out", str(tmp_path / "x.mcap"), "-l", f"tcp/127.0.0.1:{port}",
                 "--match-grace", "0.5", "--duration", "30"])
    try:
        rec.wait_for(r"no message on 'plant/\*\*' after 0.5 s and no Zenoh peer connected", timeout=30)
    finally:
        rec.popen.send_signal(signal.SIGINT)
        rc, _, err = rec.finish(timeout=30)
    assert rc == 0, err


@pytest.mark.slow
def test_status_with_no_reachable_peer_says_so_and_exits_2():
    port = free_port()
    st = spawn(["cpa_stream.cli.main", "status", "-e", f"tcp/127.0.0.1:{port}", "--timeout", "1", "--json", "-"])
    rc, out, err = st.finish(timeout=60)
    assert rc == 2, err
    assert f"no Zenoh peer or router reachable (tcp/127.0.0.1:{port}) within 1 s" in err and out == ""


# ---------------------------------------------------------------- hostile worker documents

HOSTILE = {
    "deep": b"[" * 200_000 + b"]" * 200_000,
    "loops-list": b'{"worker": "x", "loops": [1, 2]}',
    "window-str": b'{"worker": "y", "loops": {"A": {"window": "3", "hop_s": 1}}}',
    "entry-list": b'{"worker": "z", "loops": {"A": [1]}}',
    "no-worker": b'{"loops": {}}',
    "stats-list": b'{"worker": "s", "loops": {}, "stats": [1]}',
    "not-json": b"\xff\xfe",
    "lost-str": b'{"worker": "l", "loops": {}, "lost_windows": {"A": "many"}}',
}


@pytest.mark.parametrize("case", sorted(HOSTILE))
def test_a_hostile_worker_document_is_refused_with_a_reason(case):
    with pytest.raises(WorkerDocumentError):
        parse_worker_document(HOSTILE[case])


HOSTILE_WORKERS = """
import json
docs = {docs!r}
docs["deep"] = b"[" * 200_000 + b"]" * 200_000
qs = []
for name, data in docs.items():
    key = "cpa/@workers/" + name
    qs.append(session.declare_queryable(key, lambda q, key=key, data=data: q.reply(key, data)))
    qs.append(session.liveliness().declare_token(key))
good = {{"worker": "good", "shard": "1/1", "loops": {{"FIC1": {{"window": 4, "end_s": 10.0, "published_s": 1e12,
         "state": "ok", "hop_s": 5.0, "window_s": 10.0}}}}}}
qs.append(session.declare_queryable("cpa/@workers/good",
          lambda q: q.reply("cpa/@workers/good", json.dumps(good).encode())))
print("ready", file=sys.stderr, flush=True)
time.sleep(60)
"""


@pytest.mark.slow
def test_status_survives_hostile_worker_documents_and_names_them():
    port = free_port()
    docs = {k: v for k, v in HOSTILE.items() if k != "deep"}      # "deep" is built in the process (argv limit)
    code = peer_code(listen_port=port) + HOSTILE_WORKERS.format(docs=docs)
    evil = spawn(code)
    try:
        evil.wait_for("ready", timeout=30)
        st = spawn(["cpa_stream.cli.main", "status", "-e", f"tcp/127.0.0.1:{port}", "--timeout", "3", "--json", "-"])
        rc, out, err = st.finish(timeout=60)
    finally:
        evil.kill()
    assert rc == 0, err
    js = json.loads(out)
    assert sorted(js["malformed"]) == sorted(f"cpa/@workers/{k}" for k in HOSTILE)
    assert [r["loop"] for r in js["loops"]] == ["FIC1"] and js["loops"][0]["worker"] == "good"
    assert "Traceback" not in err and "ignoring a malformed worker document on cpa/@workers/deep" in err


# ---------------------------------------------------------------- watch: whom it trusts when resuming

LOOPS = textwrap.dedent("""\
    [defaults]
    window = 100
    hop = 50
    reps = 39
    max_order = 4
    stationarity = "off"
    backlog = "keep_all"
    methods = ["percentile"]
    [[loop]]
    name = "L1"
    ts_s = 1.0
    t0_s = 0.0
    delay_samples = 2
    y = "plant/t/L1/y"
    [[loop]]
    name = "L2"
    ts_s = 1.0
    t0_s = 0.0
    delay_samples = 2
    y = "plant/t/L2/y"
    """)

# answers cpa/*/window like a live results bus: L1 with a window far past any data, L2 with a plausible one
CLAIMS = """
import json
claims = {"cpa/L1/window": {"loop": "L1", "window": 10 ** 9}, "cpa/L2/window": {"loop": "L2", "window": 2}}
def answer(q):
    for key, doc in claims.items():
        if zenoh.KeyExpr(key).intersects(q.key_expr):
            q.reply(key, json.dumps(doc).encode())
qa = session.declare_queryable("cpa/**", answer)
print("ready", file=sys.stderr, flush=True)
time.sleep(120)
"""

DATA = """
import numpy as np
from recorders.publisher import declare_publishers, wait_matching
from cpa_stream.payload import encode_samples
keys = ["plant/t/L1/y", "plant/t/L2/y"]
pubs = declare_publishers(session, keys)
assert wait_matching(pubs.values(), 30), "no subscriber"
rng = np.random.default_rng(3)
t = np.arange({t0}, {t1}, dtype=float)
for s in range(0, len(t), 10):
    for k in keys:
        pubs[k].put(encode_samples(t[s:s + 10], rng.standard_normal(len(t[s:s + 10]))))
print("published", file=sys.stderr, flush=True)
time.sleep(1.0)
"""


def _watch(tmp_path, name: str, extra: list[str], *, t0: int = 0, t1: int = 600, claims: bool = True):
    cfg = tmp_path / "loops.toml"
    cfg.write_text(LOOPS)
    pc, pw = free_port(), free_port()
    procs = []
    try:
        connect = []
        if claims:
            evil = spawn(peer_code(listen_port=pc) + CLAIMS)
            procs.append(evil)
            evil.wait_for("ready", timeout=30)
            connect = ["-e", f"tcp/127.0.0.1:{pc}"]
        w = spawn(["cpa_stream.cli.main", "watch", "--config", str(cfg), "-l", f"tcp/127.0.0.1:{pw}", *connect,
                   "--history-timeout", "3", "--save", str(tmp_path / f"{name}.rrd"),
                   "--json", str(tmp_path / f"{name}.json"), *extra])
        procs.append(w)
        w.wait_for("cpa-stream watch: watching", timeout=60)
        pub = spawn(peer_code(connect_ports=[pw]) + DATA.format(t0=t0, t1=t1))
        procs.append(pub)
        rc, _, err = pub.finish(timeout=90)
        assert rc == 0, err
        return w, procs
    except BaseException:
        for p in procs:
            p.kill()
        raise


def _stop(w, procs, tmp_path, name):
    try:
        w.popen.send_signal(signal.SIGINT)
        rc, out, err = w.finish(timeout=90)
    finally:
        for p in procs:
            p.kill()
    assert rc == 0, err
    return json.loads((tmp_path / f"{name}.json").read_text()), err


def _published_windows(js, loop):
    return [w["window"] for lp in js["loops"] if lp["loop"] == loop for w in lp["windows"]]


@pytest.mark.slow
def test_a_fresh_watch_ignores_the_bus_and_with_resume_from_bus_never_goes_past_the_data(tmp_path):
    # default: the bus is not asked; every window of both loops is published
    w, procs = _watch(tmp_path, "plain", [])
    js, err = _stop(w, procs, tmp_path, "plain")
    assert js["worker"]["resumed"] == {} and js["worker"]["ignored_claims"] == {}
    assert js["worker"]["suppressed_windows"] == 0
    assert _published_windows(js, "L1") == list(range(11)) == _published_windows(js, "L2")
    per_window = js["results_bus"]["published"] / 22                        # documents per window record
    assert per_window == 3                                                  # window, harris, settling_time

    # opted in: L2's plausible claim (window 2 ended at t = 199) is taken, L1's (window 1e9) is not
    w, procs = _watch(tmp_path, "bus", ["--resume-from-bus"])
    js, err = _stop(w, procs, tmp_path, "bus")
    worker = js["worker"]
    assert worker["resumed"] == {"L2": 2} and worker["bus_claims"] == {"L2": 2}
    assert list(worker["ignored_claims"]) == ["L1"] and worker["ignored_claims"]["L1"]["window"] == 10 ** 9
    assert worker["ignored_claims"]["L1"]["data_s"] is not None            # checked against the data received
    assert worker["suppressed_windows"] == 3                                # L2 windows 0..2, recomputed, not sent
    assert js["results_bus"]["published"] == (11 + 8) * per_window          # L1 every window, L2 windows 3..10
    assert "ignoring the bus's resume point window 1000000000" in err and "ignored bus claims ['L1']" in err


@pytest.mark.slow
def test_lost_windows_are_reported_after_a_resume_with_no_history_even_before_a_window(tmp_path):
    state = tmp_path / "w.state"
    state.write_text("L1\t3\nL2\t3\n")
    # the restarted worker's data starts at t = 1000 (window 20); 60 samples: not one whole window
    w, procs = _watch(tmp_path, "lost", ["--state", str(state), "--no-results"], t0=1000, t1=1060, claims=False)
    js, err = _stop(w, procs, tmp_path, "lost")
    assert js["worker"]["resumed"] == {"L1": 3, "L2": 3}
    assert js["worker"]["lost_windows"] == {"L1": 16, "L2": 16}             # windows 4..19: no history, no data
    assert "windows 4..19 cannot be computed after the restart" in err


# ---------------------------------------------------------------- topic filters: Zenoh's semantics, as in watch

TOPICS = ["plant/a/L1/y", "plant/a/L1/u", "plant/a/b/L2/y", "plant/c/L3/y", "plantx/a/L1/y", "plant/a"]
FILTERS = ["plant/**", "plant/*/L1/*", "plant/**/y", "**/y", "plant/a/**", "plant/a$*/**", "plant/a/L1/y"]


def test_replay_filters_keep_exactly_what_a_watch_subscriber_receives():
    from cpa_stream.bus.zenoh_source import ZenohSource
    from replay.topic_filter import topic_matcher

    with zenoh.open(make_config("peer", listen=["tcp/127.0.0.1:0"], connect=[])) as s:
        for f in FILTERS:
            got = []
            with ZenohSource(s, lambda topic, data, ns: got.append(topic), [f], handler="callback") as src:
                for t in TOPICS:
                    s.put(t, b"{}")
                s.put("plant/end", b"{}")
                src.wait_for(sum(zenoh.KeyExpr(f).includes(t) for t in [*TOPICS, "plant/end"]), timeout_s=5)
            keep = topic_matcher([f])
            assert sorted(set(got) - {"plant/end"}) == sorted(t for t in TOPICS if keep(t)), f


@pytest.mark.parametrize("bad", ["plant//y", "plant/**/**", "plant/a/", "plant/a?x", "plant/#"])
def test_a_filter_watch_refuses_is_refused_by_replay_and_assess(bad, tmp_path):
    from cpa_stream.bus.zenoh_source import ZenohSource
    from recorders.mcap_log import write_signals
    from replay.topic_filter import topic_matcher

    with zenoh.open(make_config("peer", listen=["tcp/127.0.0.1:0"], connect=[])) as s:
        with pytest.raises(InvalidParameterError):
            ZenohSource(s, lambda *a: None, [bad]).start()
    with pytest.raises(InvalidParameterError, match=r"is not a valid Zenoh key expression"):
        topic_matcher([bad])
    log = tmp_path / "l.mcap"
    write_signals(log, {"plant/a/L/y": (np.arange(300.0), np.random.default_rng(1).standard_normal(300))})
    cfg = tmp_path / "c.toml"
    cfg.write_text('[defaults]\nwindow = 100\nhop = 100\nmax_order = 4\nreps = 19\n'
                   '[[loop]]\nname = "L"\nts_s = 1.0\ndelay_samples = 2\ny = "plant/a/L/y"\n')
    assert main(["replay", str(log), "--config", str(cfg), "--topics", bad, "--save", str(tmp_path / "r.rrd")]) == 2
    assert main(["assess", str(log), "--topic", bad, "--delay", "2"]) == 2


def test_assess_topic_may_be_a_key_expression_that_selects_one_topic(tmp_path, capsys):
    from recorders.mcap_log import write_signals

    log = tmp_path / "l.mcap"
    rng = np.random.default_rng(2)
    write_signals(log, {"plant/a/L/y": (np.arange(600.0), rng.standard_normal(600)),
                        "plant/a/M/y": (np.arange(600.0), rng.standard_normal(600))})
    assert main(["assess", str(log), "--topic", "plant/*/L/y", "--delay", "2", "--window", "300", "--reps", "39",
                 "--json", "-"]) == 0
    assert main(["assess", str(log), "--topic", "plant/*/*/y", "--delay", "2"]) == 2
    assert "matches 2 topics" in capsys.readouterr().err


def test_last_published_ignores_hostile_replies_instead_of_raising():
    from cpa_stream.bus.worker import last_published

    replies = {"cpa/A/window": b'{"loop": "A", "window": 1e400}', "cpa/B/window": b"[" * 100_000,
               "cpa/C/window": b'{"loop": "C", "window": true}', "cpa/D/window": b'{"loop": ["D"], "window": 1}',
               "cpa/E/window": b'{"loop": "E", "window": -5}', "cpa/F/window": b'{"loop": "F", "window": 7}'}

    def answer(q):
        for key, data in replies.items():
            q.reply(key, data)

    with zenoh.open(make_config("peer", listen=["tcp/127.0.0.1:0"], connect=[])) as s:
        qa = s.declare_queryable("cpa/**", answer)
        try:
            assert last_published(s, "ABCDEF", timeout_s=3) == {"F": 7}
        finally:
            qa.undeclare()
