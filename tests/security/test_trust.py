"""Trust and bad input (issue 9): valid-looking seqs, bad assignments, a store that fails, rejected
counts. Each test first reproduces the input as it was found, then checks the fixed behaviour."""
import json
import sqlite3

import pytest

from orchestrator.run.collector import Collector
from orchestrator.results.store import StoreError, open_store, store_trial
from orchestrator.run.trial import run_local
from orchestrator.run.worker import AssignmentError, check_assignment
from protocol import keys
from protocol.codec import decode, encode
from protocol.config import TrialConfig
from protocol.messages import make
from services.runtime import bus as busmod
from services.runtime.bus import LocalBus
from services.runtime.service import SeqBuffer
from tests.helpers import comparable_result
from tests.helpers import GAZELAB


CFG = TrialConfig(strategy="roundrobin", seed=2, duration_s=60, arm_decisions="on_action_end")   # arm events


@pytest.fixture(scope="module")
def clean():
    return run_local(CFG)


def inject(monkeypatch, part: str, forge, after_seq: int = 5):
    """After the first message on a key containing `part` with seq >= after_seq, publish forge(msg)'s
    payloads as well (as a local process that joined the trial would)."""
    original = busmod.LocalBus.publish
    done = {"n": 0}

    def publish(self, key, payload):
        original(self, key, payload)
        if part in key and not done["n"]:
            msg = decode(payload)
            if msg.get("seq", -1) >= after_seq:
                done["n"] = 1
                for m in forge(msg):
                    original(self, key, encode(m))
    monkeypatch.setattr(busmod.LocalBus, "publish", publish)


def memory_errors(res):
    return [e["error"] for e in res.errors if e["service"] == "memory"]


def test_an_event_at_seq_plus_3_is_rejected_and_the_real_one_applied(monkeypatch, clean):
    # found: memory buffered the forged seq+3 event, then dropped the real one as "came twice"
    # and the trial failed on a 20 s timeout
    inject(monkeypatch, "/sim/event/arm", lambda m: [{**m, "seq": m["seq"] + 3}])
    res = run_local(CFG)
    assert res.summary["status"] == "completed", res.summary["error"]
    assert comparable_result(res) == comparable_result(clean)
    errs = memory_errors(res)
    assert len(errs) == 1 and "outside the window" in errs[0], errs
    assert res.summary["rejected"] == {"memory": 1}


def test_seventy_far_future_events_displace_nothing(monkeypatch, clean):
    # found: 70 events with far-future seqs pushed the real one out of memory's 64-entry buffer,
    # and memory crashed with a TypeError
    inject(monkeypatch, "/sim/event/arm", lambda m: [{**m, "seq": m["seq"] + 1000 + i} for i in range(70)])
    res = run_local(CFG)
    assert res.summary["status"] == "completed", res.summary["error"]
    assert comparable_result(res) == comparable_result(clean)
    assert len(memory_errors(res)) == 70 and res.summary["rejected"]["memory"] == 70


def test_seventy_far_future_beliefs_leave_the_gaze_as_it_was(monkeypatch, clean):
    inject(monkeypatch, "/memory/beliefs/frame", lambda m: [{**m, "seq": m["seq"] + 500 + i} for i in range(70)])
    res = run_local(CFG)
    assert res.summary["status"] == "completed", res.summary["error"]
    assert comparable_result(res) == comparable_result(clean)
    assert res.summary["rejected"]["gaze"] == 70


def test_a_repeat_is_a_repeat_of_what_was_received():
    buf = SeqBuffer(keep=4)
    a = {"seq": 2, "x": 1}
    assert buf.put(a) is None
    assert buf.put(dict(a)) == "seq 2 came twice"
    assert "different content" in buf.put({"seq": 2, "x": 2})
    assert buf.get(2) == a                       # the first is kept
    assert "outside the window" in buf.put({"seq": 4})
    for s in (0, 1, 3):
        assert buf.put({"seq": s}) is None
    assert len(buf) == 4                           # full: nothing is evicted, nothing more is taken
    buf.advance(3)
    assert buf.get(2) is None and buf.get(3) is not None
    assert "outside the window" in buf.put({"seq": 2})
    assert buf.put({"seq": 6}) is None


def assign(**over):
    cfg = TrialConfig(seed=1).to_dict()
    cfg.update(over.pop("config", {}))
    return make("assign", **{"trial": "t1", "role": "sim", "config": cfg, **over})


@pytest.mark.parametrize("msg, kind, why", [
    (assign(config={"seed": -1}), "sim", "seed"),                    # found: crashed the arm worker
    (assign(config={"robot": "/etc/passwd"}), "gaze", "robot"),     # found: read as a robot description
    (assign(config={"robot": "../robots/gazebot"}), "sim", "robot"),
    (assign(config={"seed": 2 ** 64}), "sim", "seed"),
    (assign(config={"noise": float("inf")}), "sim", "noise"),
    (assign(config={"duration_s": 1e9}), "sim", "duration"),
    (assign(config={"fov": [1e-300, 40]}), "sim", "fov"),
    (assign(config={"particles": 10 ** 9}), "memory", "particles"),
    (assign(config={"colour": "red"}), "sim", "unknown"),
    (assign(role="arm-left"), "sim", "cannot take role"),
    (assign(role="root"), "sim", "cannot take role"),
    (assign(role="arm-right"), "arm-left", "cannot take role"),     # each arm its own login (issue 19)
    (assign(trial="a/b"), "sim", "malformed"),
    (assign(trial="**"), "sim", "malformed"),
    ({**assign(), "config": "x"}, "sim", "malformed"),
])
def test_bad_assignments_are_refused_with_a_reason(msg, kind, why):
    if kind != "sim" and msg["role"] == "sim":
        msg = {**msg, "role": {"gaze": "gaze", "memory": "memory"}[kind]}
    with pytest.raises(AssignmentError, match=why):
        check_assignment(msg, kind)


def test_a_good_assignment_passes():
    trial, role, cfg = check_assignment(assign(role="arm-right", config={"seed": 2 ** 63 - 1}), "arm-right")
    assert (trial, role, cfg.seed) == ("t1", "arm-right", 2 ** 63 - 1)
    assert check_assignment(assign(config={"robot": "gazebot"}), "sim")[2].robot == "gazebot"


# -- the store ------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def short():
    cfg = TrialConfig(strategy="random", seed=3, duration_s=20)
    return cfg, run_local(cfg)


def test_a_locked_store_is_waited_for(tmp_path, short):
    cfg, res = short
    db = tmp_path / "r.db"
    open_store(db).close()
    holder = sqlite3.connect(db, isolation_level=None, check_same_thread=False)
    holder.execute("BEGIN IMMEDIATE")
    con = open_store(db, timeout=0.2)
    import threading
    threading.Timer(0.5, holder.rollback).start()          # the other writer finishes during a retry
    store_trial(con, cfg.to_dict(), res.summary, res.events, res.transport, retries=3, pause_s=0.3)
    assert con.execute("SELECT count(*) FROM trials").fetchone()[0] == 1
    holder.close()


def test_a_store_that_stays_locked_names_the_trial(tmp_path, short):
    cfg, res = short
    db = tmp_path / "r.db"
    open_store(db).close()
    holder = sqlite3.connect(db, isolation_level=None)
    holder.execute("BEGIN IMMEDIATE")
    con = open_store(db, timeout=0.1)
    with pytest.raises(StoreError, match=res.summary["trial_id"]):
        store_trial(con, cfg.to_dict(), res.summary, res.events, res.transport, retries=1, pause_s=0.05)
    holder.close()


def test_a_trial_whose_row_cannot_be_written_is_printed_and_exits_3(tmp_path, monkeypatch, capsys):
    # found: the trial ran to its end, then a traceback, no JSON and no row
    from orchestrator import cli
    from orchestrator.results import store
    from orchestrator.run import trial

    db = tmp_path / "r.db"
    real = trial.run_trial

    def run_then_lock(*a, **kw):
        res = real(*a, **kw)
        holder = sqlite3.connect(db, isolation_level=None)
        holder.execute("BEGIN IMMEDIATE")                   # another writer takes the store meanwhile
        run_then_lock.holder = holder
        return res
    monkeypatch.setattr(trial, "run_trial", run_then_lock)
    monkeypatch.setattr(store, "BUSY_TIMEOUT_S", 0.1)
    monkeypatch.setattr(store, "RETRIES", 1)
    monkeypatch.setattr(store, "RETRY_PAUSE_S", 0.05)
    rc = cli.main(["trial", "--duration", "10", "--seed", "4", "--db", str(db)])
    out, err = capsys.readouterr()
    s = json.loads(out)
    assert rc == 3
    assert s["status"] == "completed" and s["seed"] == 4
    assert len(err.strip().splitlines()) == 1 and s["trial_id"] in err and "NOT stored" in err
    run_then_lock.holder.close()


def test_a_duplicated_log_record_is_dropped_and_counted():
    # found: one duplicated log record from outside broke the events' primary key at store time
    bus = LocalBus()
    col = Collector(bus, "tl")
    rec = {"seq": 0, "t": 0.0, "source": "trial", "kind": "start", "data": {}}
    bus.publish(keys.sim_log("tl"), encode(make("log", records=[rec])))
    bus.publish(keys.sim_log("tl"), encode(make("log", records=[dict(rec, data={"forged": True}), dict(rec, seq=1)])))
    bus.drain()
    assert [e["seq"] for e in col.events] == [0, 1] and col.events[0]["data"] == {}
    assert col.rejected() == {"orchestrator": 1}


def test_rejected_counts_reach_the_trials_table(tmp_path, monkeypatch):
    inject(monkeypatch, "/sim/event/arm", lambda m: [{**m, "seq": m["seq"] + 3}])
    cfg = TrialConfig(strategy="roundrobin", seed=2, duration_s=30, arm_decisions="on_action_end")
    res = run_local(cfg)
    con = open_store(tmp_path / "r.db")
    store_trial(con, cfg.to_dict(), res.summary, res.events, res.transport)
    row = con.execute("SELECT rejected, summary FROM trials").fetchone()
    assert json.loads(row[0]) == {"memory": 1} == json.loads(row[1])["rejected"]


OLD_SCHEMA = """
CREATE TABLE trials (trial_id TEXT PRIMARY KEY, sweep TEXT NOT NULL DEFAULT '', task TEXT NOT NULL,
    strategy TEXT NOT NULL, threshold_cm REAL NOT NULL, noise REAL NOT NULL, fov_h REAL NOT NULL,
    fov_v REAL NOT NULL, seed INTEGER NOT NULL, duration_s REAL NOT NULL, status TEXT NOT NULL,
    objects_placed INTEGER, fixations INTEGER, sim_time_s REAL, wall_s REAL, error TEXT, config TEXT NOT NULL,
    summary TEXT, transport TEXT, created TEXT NOT NULL DEFAULT (datetime('now')));
CREATE TABLE events (trial_id TEXT NOT NULL REFERENCES trials(trial_id), seq INTEGER NOT NULL, t REAL NOT NULL,
    source TEXT NOT NULL, kind TEXT NOT NULL, data TEXT NOT NULL, PRIMARY KEY (trial_id, seq));
INSERT INTO trials (trial_id, task, strategy, threshold_cm, noise, fov_h, fov_v, seed, duration_s, status, config,
    summary) VALUES ('old1', 'pickplace', 'random', 1, 1, 60, 40, 1, 300, 'completed', '{}', '{"trial_id": "old1"}');
"""


def test_a_store_of_the_previous_schema_is_read_and_extended(tmp_path, short):
    from orchestrator import cli

    db = tmp_path / "old.db"
    sqlite3.connect(db).executescript(OLD_SCHEMA)
    assert cli.main(["results", "show", "old1", "--db", str(db)]) == 0     # readable as it is
    cfg, res = short
    con = open_store(db)
    store_trial(con, cfg.to_dict(), res.summary, res.events, res.transport)
    rows = con.execute("SELECT trial_id, rejected FROM trials ORDER BY created, trial_id").fetchall()
    assert ("old1", None) in rows and len(rows) == 2


def test_a_foreign_sqlite_file_is_refused_and_left_as_it_was(tmp_path):
    db = tmp_path / "foreign.db"
    sqlite3.connect(db).executescript("CREATE TABLE accounts (id INTEGER, owner TEXT);")
    before = db.read_bytes()
    for write in (True, False):
        with pytest.raises(StoreError, match="without the gazelab schema"):
            open_store(db, write=write)
    assert db.read_bytes() == before
    (tmp_path / "notes.txt").write_text("not a database\n")
    with pytest.raises(StoreError, match="not an SQLite database"):
        open_store(tmp_path / "notes.txt", write=False)


# -- across processes (slow) -----------------------------------------------------------------

def _children(pid: int) -> list[int]:
    import os
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as f:
                    if int(f.read().rsplit(")", 1)[1].split()[1]) == pid:
                        out.append(int(d))
            except (OSError, IndexError, ValueError):
                pass
    return out


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _wait_gone(pids, timeout_s: float) -> list[int]:
    import time
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and any(_alive(p) for p in pids):
        time.sleep(0.1)
    return [p for p in pids if _alive(p)]


@pytest.mark.slow
@pytest.mark.parametrize("sig", ["SIGTERM", "SIGHUP", "SIGINT", "SIGKILL"])
def test_no_orphans_when_the_orchestrator_is_ended(sig, tmp_path):
    # found: after SIGKILL or SIGTERM of the orchestrator, the router and six workers ran on
    import signal
    import subprocess
    import sys
    import time

    p = subprocess.Popen([*GAZELAB, "trial", "--transport", "zenoh", "--duration",
                          "900", "--db", str(tmp_path / "r.db")], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 60
    while len(_children(p.pid)) < 7 and time.monotonic() < deadline:
        time.sleep(0.2)
    kids = _children(p.pid)
    assert len(kids) == 7, kids                        # the router and six workers
    time.sleep(3.0)                                    # the trial is under way
    p.send_signal(getattr(signal, sig))
    p.wait(timeout=30)
    left = _wait_gone(kids, 10.0)
    for k in left:
        import os
        os.kill(k, signal.SIGKILL)
    assert not left, f"{len(left)} processes outlived the orchestrator ({sig})"
    if sig != "SIGKILL":
        assert p.returncode != 0 and len(p.stderr.read().decode().strip().splitlines()) == 1


ORCHESTRATOR = """
import json, sys
import zenoh
from orchestrator.run.trial import run_on_workers
from protocol.config import TrialConfig
from orchestrator.run.security import client_auth
from services.runtime.bus import ZenohBus, zenoh_config
endpoint, workers, secrets = sys.argv[1], json.loads(sys.argv[2]), sys.argv[3]
conf = zenoh_config(connect=endpoint, lease_ms=1000, mode="client", auth=client_auth(secrets, "orchestrator"))
with zenoh.open(conf) as session:
    print("running", flush=True)
    run_on_workers(ZenohBus(session), {r: tuple(w) for r, w in workers.items()},
                   TrialConfig(seed=1, duration_s=900), trial_id="tdead")
"""


@pytest.fixture(scope="module")
def pool():
    """A router and six long-lived workers, as `gazelab router` and `gazelab serve` would run them."""
    import zenoh

    from orchestrator.run.cluster import LocalCluster
    from orchestrator.run.trial import wait_for_workers
    from services.runtime.bus import ZenohBus, zenoh_config

    with LocalCluster(lease_ms=1000, tied=False) as cluster:
        with zenoh.open(cluster.session_config(1000)) as session:
            bus = ZenohBus(session)
            wait_for_workers(bus, cluster.workers, 60, cluster)
            yield cluster, session, bus


@pytest.mark.slow
def test_workers_of_a_killed_orchestrator_return_to_the_pool(pool, tmp_path):
    # found: after an orchestrator crash, long-lived workers stayed assigned to the dead trial and
    # every later trial failed with "workers did not join"
    import signal
    import subprocess
    import sys
    import time

    from orchestrator.run.trial import run_on_workers

    cluster, session, bus = pool
    p = subprocess.Popen([sys.executable, "-c", ORCHESTRATOR, cluster.endpoint, json.dumps(cluster.workers), cluster.secrets],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert p.stdout.readline().strip() == b"running"
    time.sleep(3.0)                                     # assigned and running
    p.send_signal(signal.SIGKILL)
    p.wait(timeout=10)
    res = run_on_workers(bus, cluster.workers, TrialConfig(seed=5, duration_s=30), join_timeout_s=15)
    assert res.summary["status"] == "completed", res.summary["error"]
    assert not cluster.dead()


def _errors_of(bus, trial):
    got = []
    h = bus.subscribe(keys.errors_all(trial), lambda k, p: got.append(decode(p)))
    return got, h


@pytest.mark.slow
def test_bad_assignments_leave_the_worker_up_and_idle(pool):
    # found: seed -1 crashed the arm worker; a robot naming /etc/passwd made the gaze read it, then
    # crash; a valid fake assignment kept a worker busy forever
    import time

    from orchestrator.run.trial import run_on_workers

    cluster, session, bus = pool
    bad = {"arm-left": assign(trial="tbad1", role="arm-left", config={"seed": -1}),
           "gaze": assign(trial="tbad2", role="gaze", config={"robot": "/etc/passwd"}),
           "sim": assign(trial="tbad3", role="sim")}          # valid, but no orchestrator holds tbad3
    watched = {r: _errors_of(bus, m["trial"]) for r, m in bad.items()}
    for role, msg in bad.items():
        bus.publish(keys.worker_assign(*cluster.workers[role]), encode(msg))
    deadline = time.monotonic() + 15
    while not all(g for g, _ in watched.values()) and time.monotonic() < deadline:
        bus.pump(0.05)
    why = {r: [e["error"] for e in g] for r, (g, _) in watched.items()}
    assert "seed" in why["arm-left"][0] and "robot" in why["gaze"][0], why
    assert "no orchestrator" in why["sim"][0], why
    assert not cluster.dead()
    for _, h in watched.values():
        bus.unsubscribe(h)
    res = run_on_workers(bus, cluster.workers, TrialConfig(seed=6, duration_s=30), join_timeout_s=15)
    assert res.summary["status"] == "completed", res.summary["error"]
