"""The worker pool (orchestrator/run/pool.py, docs/deploy.md 'The worker pool'): its bookkeeping with
fakes, and (slow) sweeps across separate `gazelab serve` processes under faults: a worker
SIGKILLed, another SIGSTOPped and continued, a worker restarted, the router restarted, the
orchestrator SIGKILLed and resumed, results fetched over Zenoh while the sweep runs."""
import json
import os
import signal
import sqlite3
import subprocess
import time

import pytest

from orchestrator.run.cluster import WorkerProcesses
from orchestrator.run.pool import NEEDED, SET_MEMORY_MB, TRIALS_PER_CORE, Pool, Retries, default_sets
from orchestrator.run.services import ROLES
from tests.helpers import GAZELAB, stored_trials, without_trial_id


# -- bookkeeping (fast) --------------------------------------------------------------------------

def join_sets(pool, n, tag=""):
    for i in range(n):
        for kind, k in NEEDED.items():
            for j in range(k):
                pool.joined(kind, f"{kind}{tag}-{i}-{j}")


def test_a_trial_is_formed_from_one_idle_worker_per_role_and_only_from_a_full_set():
    pool = Pool()
    join_sets(pool, 1)
    pool.left("arm-right", "arm-right-0-0")          # one arm short of a set
    assert pool.form("t1") is None and pool.sets_idle() == 0
    pool.joined("arm-right", "arm-right-0-0")
    ws = pool.form("t1")
    assert set(ws) == set(ROLES)
    assert ws["arm-left"][0] == "arm-left" and ws["arm-right"][0] == "arm-right"   # each arm its own login
    assert all(pool.busy[w] == "t1" for w in ws.values())
    assert pool.form("t2") is None                   # all busy
    pool.joined("sim", "late-sim")                   # a new worker alone makes no set
    assert pool.form("t2") is None


def test_a_one_arm_task_takes_one_arm_worker():
    from orchestrator.run.services import roles
    pool = Pool()
    join_sets(pool, 1)
    ws = pool.form("tj", roles("johansson"))
    assert set(ws) == set(roles("johansson")) and "arm-left" not in ws
    assert len(pool.idle["arm-left"]) == 1 and pool.form("tp") is None


def test_as_many_trials_at_once_as_full_sets_and_no_worker_twice():
    pool = Pool()
    join_sets(pool, 3)
    sets = [pool.form(f"t{i}") for i in range(4)]
    assert sets[3] is None and all(sets[:3])
    used = [w for s in sets[:3] for w in s.values()]
    assert len(used) == len(set(used)) == 18
    pool.free(sets[1])
    assert pool.sets_idle() == 1 and set(pool.form("t9").values()) == set(sets[1].values())


def test_a_worker_whose_token_went_is_not_used_until_it_declares_it_again():
    pool = Pool()
    join_sets(pool, 2)
    ws = pool.form("t1")
    lost = ws["memory"]
    pool.left(*lost)                                 # lost mid-trial
    pool.free(ws)                                    # the trial's end frees only the living
    assert lost not in pool.alive and lost[1] not in pool.idle["memory"]
    assert pool.sets_idle() == 1                     # the other set; the five freed lack a memory
    s2 = pool.form("t2")
    assert lost not in s2.values() and pool.form("t3") is None
    pool.joined(*lost)                               # restarted (or continued): rejoins, idle
    assert pool.form("t3") is not None and pool.busy[lost] == "t3"
    pool.joined(*lost)                               # a repeated declaration while busy keeps it busy
    assert lost[1] not in pool.idle["memory"]


def test_a_local_pool_has_two_sets_per_core_as_memory_allows(monkeypatch):
    import orchestrator.run.pool as pool

    assert TRIALS_PER_CORE == 2
    assert default_sets(cores=2, available_mb=20_000) == 4
    monkeypatch.setattr(pool, "_available_mb", lambda: None)          # no /proc/meminfo: the cores only
    assert default_sets(cores=16) == 32
    monkeypatch.undo()
    # half the available memory at SET_MEMORY_MB a set bounds it, and there is always one set
    assert default_sets(cores=16, available_mb=4 * SET_MEMORY_MB) == 2
    assert default_sets(cores=8, available_mb=100) == 1
    assert default_sets() >= 1


def test_retries_count_faults_only_and_not_those_lost_to_a_router_outage():
    book = Retries(limit=2)
    assert book.decide("h1", None, outage=False) == "store"              # completed or failed by itself
    assert book.decide("h1", "lost sim", outage=True) == "retry-free"     # the router was away
    assert book.decide("h1", "lost sim", outage=False) == "retry"
    assert book.decide("h1", "lost gaze", outage=False) == "retry"
    assert book.decide("h1", "lost gaze", outage=True) == "retry-free"    # still free after the limit
    assert book.decide("h1", "lost arm", outage=False) == "store"         # the limit: stored as failed
    assert book.decide("h2", "lost arm", outage=False) == "retry"         # per trial
    assert Retries(limit=0).decide("h", "lost", outage=False) == "store"


def test_the_router_watch_counts_each_time_the_session_lost_its_router():
    from orchestrator.run.pool import RouterWatch

    class Info:
        up = True

        def routers_zid(self):
            return ["r"] if self.up else []

    class Session:
        info = Info()

    s = Session()
    w = RouterWatch(s).start()
    try:
        def wait(cond):
            deadline = time.monotonic() + 10
            while not cond():
                assert time.monotonic() < deadline
                time.sleep(0.01)
        assert w.connected and w.outages == 0
        s.info.up = False
        wait(lambda: not w.connected)
        s.info.up = True
        wait(lambda: w.connected)
        s.info.up = False
        wait(lambda: not w.connected)
        assert w.outages == 2
    finally:
        w.stop()


def test_an_old_store_gains_the_attempts_table(tmp_path):
    from orchestrator.results.store import open_store, record_attempt
    db = tmp_path / "old.db"
    con = sqlite3.connect(db)
    con.execute("CREATE TABLE trials (trial_id TEXT PRIMARY KEY, sweep TEXT, task TEXT, strategy TEXT, "
                "threshold_cm REAL, noise REAL, fov_h REAL, fov_v REAL, seed INTEGER, status TEXT, config TEXT, "
                "summary TEXT)")
    con.commit()
    con.close()
    con = open_store(db)
    ws = {"sim": ("sim", "s1")}
    assert record_attempt(con, "sw", "h", "ta", ws, "lost sim", "retried", 1.0) == 1
    assert record_attempt(con, "sw", "h", "tb", ws, None, "stored", 2.0) == 2
    assert record_attempt(con, "sw", "other", "tc", ws, None, "stored", 2.0) == 1
    assert con.execute("SELECT workers FROM attempts WHERE trial_id='ta'").fetchone()[0] == '{"sim": "sim/s1"}'
    con.close()


@pytest.mark.parametrize("args, why", [
    (["sweep", "quick", "--router", "tcp/127.0.0.1:7447"], "--router is for --transport zenoh"),
    (["sweep", "quick", "--transport", "zenoh", "--router", "nowhere"], "is not an endpoint"),
    (["sweep", "quick", "--transport", "zenoh", "--retries", "-1"], "outside [0, 100]"),
    (["sweep", "quick", "--transport", "zenoh", "--insecure"], "--insecure is for --router"),
    (["up", "nosuchsweep"], "nosuchsweep"),
    (["up", "--workers", "0"], "outside [1, 256]"),
])
def test_bad_pool_arguments_exit_2_with_one_line(args, why, capsys, tmp_path):
    from orchestrator.cli import main
    assert main([*args, "--db", str(tmp_path / "r.db")]) == 2
    err = capsys.readouterr().err
    assert why in err and len(err.strip().splitlines()) == 1, err


# -- separate processes (slow) -------------------------------------------------------------------

ENV = dict(os.environ, PYTHONWARNINGS="ignore", OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")


def gz(*args, **kw):
    return subprocess.Popen([*GAZELAB, *args], env=ENV, text=True, **kw)


class Cluster(WorkerProcesses):
    """A router and named workers as separate processes, each worker's stdout read into `lines`."""

    def __init__(self, tmp_path):
        super().__init__(tmp_path, lease_ms=1000, capture=True, command=GAZELAB, env=ENV)

    def start_sets(self, n):
        super().start_sets(n, NEEDED)

    def said(self, name, text):
        return [ln for ln in self.lines[name] if text in ln]

    def wait_said(self, name, text, n=1, timeout=120):
        deadline = time.monotonic() + timeout
        while len(self.said(name, text)) < n:
            assert time.monotonic() < deadline, f"{name} never said {text!r} ({n}x): {self.lines[name][-5:]}"
            time.sleep(0.05)

    def sweep(self, db, *extra):
        return gz("sweep", "quick", "--transport", "zenoh", "--router", self.endpoint, "--secrets", self.secrets,
                  "--db", str(db), "--quiet", *extra, stdout=subprocess.PIPE, stderr=subprocess.PIPE)


@pytest.fixture
def cluster(tmp_path):
    c = Cluster(tmp_path)
    yield c
    c.close()




def wait_stored(db, n, proc, timeout=180):
    deadline = time.monotonic() + timeout
    while stored_trials(db) < n:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, f"fewer than {n} trials stored in {timeout} s"
        time.sleep(0.1)


def rows(db, sql):
    con = sqlite3.connect(db)
    try:
        return con.execute(sql).fetchall()
    finally:
        con.close()


def check_each_trial_once(db, n):
    hashes = [h for (h,) in rows(db, "SELECT config_hash FROM trials WHERE sweep='quick'")]
    assert len(hashes) == n and len(set(hashes)) == n
    assert rows(db, "SELECT DISTINCT status FROM trials") == [("completed",)]


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_a_worker_killed_and_another_frozen_mid_trial_still_store_each_trial_once(cluster, tmp_path):
    from orchestrator.results.store import trial_events
    from orchestrator.run.trial import run_local
    from protocol.config import TrialConfig

    db = tmp_path / "r.db"
    cluster.start_sets(2)
    # 6 trials of 900 simulated s (several wall seconds each), two at once
    sweep = cluster.sweep(db, "--trials", "1", "--duration", "900")
    try:
        cluster.wait_said("sim-0-0", "joined trial")
        time.sleep(1.0)
        cluster.procs["sim-0-0"].send_signal(signal.SIGKILL)          # killed mid-trial
        # the next memory worker to join a trial (another trial: the killed one's joined before)
        mem = ("memory-0-0", "memory-1-0")
        seen = {m: len(cluster.said(m, "joined trial")) for m in mem}
        deadline = time.monotonic() + 120
        while not any(len(cluster.said(m, "joined trial")) > seen[m] for m in mem):
            assert time.monotonic() < deadline, "no trial after the kill"
            time.sleep(0.05)
        name = next(m for m in mem if len(cluster.said(m, "joined trial")) > seen[m])
        time.sleep(1.0)
        frozen = cluster.procs[name]
        frozen.send_signal(signal.SIGSTOP)                             # frozen mid-trial, past its 1 s lease
        time.sleep(4.0)
        frozen.send_signal(signal.SIGCONT)                             # continued: drops its stale trial
        cluster.wait_said(name, "left trial")
        cluster.start("sim-0-0", "sim")                                # restarted: rejoins the pool
        out, err = sweep.communicate(timeout=200)
    finally:
        if sweep.poll() is None:
            sweep.kill()
    assert sweep.returncode == 0, err
    check_each_trial_once(db, 6)
    lost = rows(db, "SELECT trial_id, config_hash, reason, workers FROM attempts WHERE outcome='retried'")
    assert len(lost) == 2, lost                        # exactly the two faults, nothing else disturbed
    assert {("sim-0-0" in r[2]) + 2 * (name in r[2]) for r in lost} == {1, 2}   # one each
    assert all("liveliness token went away" in r[2] for r in lost)
    assert not rows(db, f"SELECT * FROM trials WHERE trial_id IN ({','.join(repr(r[0]) for r in lost)})")
    # the frozen worker, continued, left its stale trial; the restarted one ran trials again
    assert cluster.said(name, "its orchestrator's liveliness token")
    # a retried trial's event log is the same seed's run in one process
    (tid, cfg), = rows(db, f"SELECT trial_id, config FROM trials WHERE config_hash='{lost[0][1]}'")
    ref = run_local(TrialConfig.from_dict(json.loads(cfg)))
    con = sqlite3.connect(db)
    got = trial_events(con, tid)
    con.close()
    assert without_trial_id(got) == without_trial_id(ref.events)


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_a_restarted_worker_rejoins_and_serves_trials(cluster, tmp_path):
    db = tmp_path / "r.db"
    cluster.start_sets(1)
    sweep = cluster.sweep(db, "--trials", "1", "--duration", "300")
    try:
        wait_stored(db, 2, sweep)
        gaze = cluster.procs["gaze-0-0"]
        gaze.terminate()
        gaze.wait(timeout=10)
        n = len(cluster.said("gaze-0-0", "joined trial"))
        cluster.start("gaze-0-0", "gaze")                  # the same id, a new process
        cluster.wait_said("gaze-0-0", "joined trial", n + 1)
        out, err = sweep.communicate(timeout=200)
    finally:
        if sweep.poll() is None:
            sweep.kill()
    assert sweep.returncode == 0, err
    check_each_trial_once(db, 6)


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_a_router_restart_mid_sweep_loses_nothing(cluster, tmp_path):
    db = tmp_path / "r.db"
    cluster.start_sets(1)
    sweep = cluster.sweep(db, "--trials", "2", "--duration", "300", "--retries", "0")
    try:
        wait_stored(db, 2, sweep)
        cluster.router.kill()
        cluster.router.wait()
        time.sleep(2.0)
        cluster.start_router()                              # the same endpoint and secrets
        out, err = sweep.communicate(timeout=200)
    finally:
        if sweep.poll() is None:
            sweep.kill()
    # --retries 0: the attempt lost to the outage must not have counted as a retry
    assert sweep.returncode == 0, err
    check_each_trial_once(db, 12)
    lost = rows(db, "SELECT reason FROM attempts WHERE outcome='retried'")
    assert lost and all(r.startswith("router outage: ") for (r,) in lost), (lost, err)
    assert "waiting for the router" in err


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_results_over_zenoh_during_a_sweep_then_orchestrator_killed_and_resumed(cluster, tmp_path):
    db = tmp_path / "r.db"
    cluster.start_sets(1)
    sweep = cluster.sweep(db, "--trials", "2", "--duration", "300")
    try:
        wait_stored(db, 1, sweep)
        fetch = gz("results", "fetch", "gazelab/@results/sweep/quick", "--connect", cluster.endpoint,
                   "--secrets", cluster.secrets, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        out, err = fetch.communicate(timeout=60)
        assert fetch.returncode == 0, err
        reply = json.loads(out)
        assert reply["ok"] and 1 <= len(reply["result"]["trials"]) <= stored_trials(db)
        assert sweep.poll() is None                          # answered by the running sweep
        wait_stored(db, 3, sweep)
        sweep.send_signal(signal.SIGKILL)                    # the orchestrator dies mid-sweep
        sweep.wait()
    finally:
        if sweep.poll() is None:
            sweep.kill()
    before = {t for (t,) in rows(db, "SELECT trial_id FROM trials")}
    assert 3 <= len(before) < 12
    again = cluster.sweep(db, "--trials", "2", "--duration", "300", "--resume")
    out, err = again.communicate(timeout=200)
    assert again.returncode == 0, err
    check_each_trial_once(db, 12)
    assert before <= {t for (t,) in rows(db, "SELECT trial_id FROM trials")}
    assert f"{len(before)} stored before" in out


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_gazelab_up_runs_the_sweep_on_its_own_local_pool(tmp_path):
    db = tmp_path / "up.db"
    p = gz("up", "--trials", "1", "--duration", "60", "--workers", "2", "--db", str(db), "--quiet",
           stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=tmp_path)
    out, err = p.communicate(timeout=200)
    assert p.returncode == 0, err
    check_each_trial_once(db, 6)
    assert f"results: {db}" in out
    assert rows(db, "SELECT DISTINCT transport FROM trials") == [("zenoh",)]
