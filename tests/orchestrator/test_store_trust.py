"""Issue 19, findings 4-8, tried from outside as a user would: each test runs `gazelab` in processes
of its own (tests/helpers.py) and fails on the code before the issue.

  4  two sweeps on one store store each trial once (UNIQUE index, the sweep's lock)
  5  a huge grid is refused at once, with its count, before anything is built
  6  Ctrl-C ends a sweep with 130 and the exact --resume command; a killed router is restarted
  7  a damaged store is refused by every command that reads or resumes it; a file-size limit is named
  8  `results query` writes no file anywhere; `results export` to a bad path is one line

The sweeps run the kinematic driver (robots/kinematic): physics is not under test here.
"""
import os
import random
import re
import signal
import sqlite3
import subprocess
import time

import pytest

from orchestrator.results.store import SCHEMA_VERSION, open_store, store_trial
from orchestrator.run.cluster import end_processes
from orchestrator.run.sweep import MAX_TRIALS, SweepTooLarge, resolve
from protocol.config import TrialConfig
from tests.helpers import GAZELAB, gazelab


def sweep_file(tmp_path, name="kq", trials=2, duration=3.0, strategies=("rug",)):
    f = tmp_path / f"{name}.toml"
    f.write_text(f'name = "{name}"\nstrategies = {list(strategies)!r}\ntrials = {trials}\nduration_s = {duration}\n'
                 '[fixed]\ndriver = "kinematic"\n'.replace("'", '"'))
    return f


def counts(db) -> tuple[int, int]:
    """(rows, distinct (sweep, configuration, seed)) of the store's trials."""
    con = sqlite3.connect(db)
    try:
        return con.execute("SELECT count(*), count(DISTINCT sweep || config_hash) FROM trials").fetchone()
    finally:
        con.close()


def one_line(p) -> str:
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in p.stderr, p.stderr
    return lines[0]


# -- finding 4: two sweeps at once -------------------------------------------------------------

@pytest.mark.slow
def test_two_identical_sweeps_at_once_on_one_store_store_each_trial_once(tmp_path):
    f, db = sweep_file(tmp_path), tmp_path / "r.db"
    procs = [subprocess.Popen([*GAZELAB, "sweep", str(f), "--db", str(db), "--quiet"], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(2)]
    outs = [p.communicate(timeout=300) for p in procs]
    rcs = sorted(p.returncode for p in procs)
    assert rcs == [0, 2], outs
    refused = outs[[p.returncode for p in procs].index(2)][1].strip().splitlines()
    assert len(refused) == 1 and ("already running" in refused[0] or "already has" in refused[0]), refused
    assert counts(db) == (2, 2)                   # 1 strategy x 2 trials, each once
    # resuming it twice at once: the same, nothing run twice
    procs = [subprocess.Popen([*GAZELAB, "sweep", str(f), "--db", str(db), "--quiet", "--resume"],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for _ in range(2)]
    [p.communicate(timeout=300) for p in procs]
    assert counts(db) == (2, 2)


def test_the_store_refuses_a_second_copy_of_a_trial_itself(tmp_path):
    """A constraint, not a check that races: an INSERT of the same sweep, configuration and seed
    fails in SQLite whoever makes it (here a plain sqlite3 connection)."""
    db = tmp_path / "r.db"
    con = open_store(db)
    cfg = TrialConfig(strategy="rug", seed=1, sweep="s").to_dict()
    store_trial(con, cfg, {"trial_id": "tone", "status": "completed", "objects_placed": 3}, [], "local")
    con.close()
    con = sqlite3.connect(db)
    assert con.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
    with pytest.raises(sqlite3.IntegrityError, match="UNIQUE"):
        con.execute("INSERT INTO trials SELECT 'tcopy' || trial_id, sweep, task, strategy, threshold_cm, noise, fov_h, "
                    "fov_v, seed, duration_s, status, objects_placed, fixations, sim_time_s, wall_s, error, config, "
                    "summary, transport, created, experiment, config_hash, rejected, interference FROM trials")
    con.close()


def test_an_older_store_with_second_copies_is_migrated_keeping_them_apart(tmp_path):
    db = tmp_path / "old.db"
    con = open_store(db)
    con.execute("DROP INDEX trials_one_per_trial")            # a store of schema 3, before the index
    con.execute("PRAGMA user_version=3")
    cfg = TrialConfig(strategy="rug", seed=1, sweep="s").to_dict()
    for tid in ("tfirst", "tsecond"):
        store_trial(con, cfg, {"trial_id": tid, "status": "completed", "objects_placed": 3}, [], "local")
    con.close()
    p = gazelab("results", "query", "SELECT count(*) FROM trials", "--db", db)     # a read leaves it as it is
    assert p.returncode == 0 and p.stdout.splitlines()[1] == "2"
    con = open_store(db)                                       # the first writable open migrates it
    assert con.execute("SELECT trial_id FROM trials").fetchall() == [("tfirst",)]
    assert con.execute("SELECT trial_id, duplicate_of FROM duplicate_trials").fetchall() == [("tsecond", "tfirst")]
    assert con.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
    con.close()


# -- finding 5: a huge grid ---------------------------------------------------------------------

def test_a_huge_grid_is_refused_at_once_with_its_count(tmp_path):
    f = tmp_path / "huge.toml"
    thr = ", ".join(f"{0.1 + i * 0.001:.3f}" for i in range(1000))
    noise = ", ".join(f"{0.5 + i * 0.002:.3f}" for i in range(1000))
    f.write_text(f'name = "huge"\ntrials = 1000000\n[vary]\nthreshold_cm = [{thr}]\nnoise = [{noise}]\n')
    db = tmp_path / "r.db"
    try:
        p = gazelab("sweep", f, "--db", db, timeout=60)
    except subprocess.TimeoutExpired:
        pytest.fail("a sweep of 6e12 trials was not refused within 60 s")
    line = one_line(p)
    assert p.returncode == 2 and "6,000,000,000,000 trials" in line and "--max-trials" in line, line
    assert not db.exists()                                     # refused before the store was touched


def test_the_limit_is_the_users_to_set(tmp_path):
    small = sweep_file(tmp_path, trials=3, strategies=("rug", "random"))
    with pytest.raises(SweepTooLarge, match="has 6 trials.*limit of 5.*--max-trials 6"):
        resolve(str(small), max_trials=5)
    assert resolve(str(small), max_trials=6).size() == 6 == len(resolve(str(small)).configs())
    assert resolve("robustness").size() <= MAX_TRIALS           # every named sweep is under the default


# -- finding 6: clean stops ---------------------------------------------------------------------

def _group_alive(pgid, within_s: float = 5.0) -> list[str]:
    """The processes left in the sweep's process group (pid and command line), waiting up to `within_s`."""
    deadline = time.monotonic() + within_s
    while True:
        out = subprocess.run(["pgrep", "-a", "-g", str(pgid)], capture_output=True, text=True).stdout.splitlines()
        if not out or time.monotonic() > deadline:
            return out
        time.sleep(0.2)


def _start_and_wait_for_a_trial(args, db, timeout=180):
    p = subprocess.Popen([*GAZELAB, *map(str, args)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         start_new_session=True)
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if db.exists():
            try:
                if counts(db)[0] >= 1:
                    return p
            except sqlite3.Error:
                pass
        assert p.poll() is None, p.communicate()
        time.sleep(0.2)
    p.kill()
    pytest.fail("no trial stored in time")


def _resume_printed(stderr: str) -> list[str]:
    m = re.search(r"To finish the sweep: (gazelab .*--resume)$", stderr.strip(), re.M)
    assert m, stderr
    import shlex
    return shlex.split(m.group(1))[1:]


@pytest.mark.slow
@pytest.mark.parametrize("transport", [["--workers", "2"], ["--transport", "zenoh", "--workers", "1"]],
                         ids=["local-workers", "pool"])
def test_ctrl_c_stops_the_sweep_keeps_its_trials_ends_its_processes_and_says_how_to_resume(tmp_path, transport):
    db = tmp_path / "r.db"
    f = sweep_file(tmp_path, trials=4, duration=300.0, strategies=("rug", "random"))
    p = _start_and_wait_for_a_trial(["sweep", f, "--db", db, "--quiet", *transport], db)
    before = counts(db)[0]
    os.killpg(p.pid, signal.SIGINT)                # Ctrl-C at a terminal: the whole foreground group
    t0 = time.monotonic()
    out, err = p.communicate(timeout=60)
    took = time.monotonic() - t0
    assert p.returncode == 130 and "Traceback" not in err, (before, err)
    assert took < 15, took                          # "within a few seconds" (a generous bound on a shared machine)
    assert _group_alive(p.pid) == [], "processes of the sweep outlived it"
    stored = counts(db)
    assert stored[0] == stored[1] >= 1 and stored[0] < 8
    resume = _resume_printed(err)
    assert resume[:2] == ["sweep", str(f)] and resume[-3:] == ["--db", str(db), "--resume"] and \
        all(a in resume for a in transport), resume
    r = gazelab(*resume, timeout=600)
    assert r.returncode == 0, r.stderr
    assert counts(db) == (8, 8)


@pytest.mark.slow
def test_a_killed_router_of_the_local_pool_is_restarted_and_the_sweep_goes_on(tmp_path):
    db = tmp_path / "r.db"
    f = sweep_file(tmp_path, trials=3, duration=300.0, strategies=("rug", "random"))
    p = _start_and_wait_for_a_trial(["sweep", f, "--db", db, "--quiet", "--transport", "zenoh", "--workers", "1"], db)
    found = subprocess.run(["pgrep", "-P", str(p.pid), "-f", "orchestrator.cli router"], capture_output=True,
                           text=True).stdout.split()
    assert len(found) == 1, found
    before = counts(db)[0]
    os.kill(int(found[0]), signal.SIGKILL)
    out, err = p.communicate(timeout=600)
    assert before < 6, "the sweep had ended before its router was killed"
    assert p.returncode == 0 and "Traceback" not in err, err
    assert "its router exited" in err and "restarted" in err, err
    assert counts(db) == (6, 6)
    assert _group_alive(p.pid) == []


# -- finding 7: a damaged store -----------------------------------------------------------------

def _store_of_12(db):
    """12 trials of sweep kq with event logs, as a sweep stores them (over a hundred pages)."""
    con = open_store(db)
    for s, strategy in enumerate(("rug", "random")):
        for seed in range(1, 7):
            cfg = TrialConfig(strategy=strategy, seed=seed, sweep="kq", experiment="kq", duration_s=3.0,
                              driver="kinematic").to_dict()
            events = [{"seq": i, "t": i * 0.1, "source": "gaze", "kind": "fixation",
                       "data": {"landmark": "obj%d" % (i % 7), "seen": list(range(i % 5))}} for i in range(400)]
            store_trial(con, cfg, {"trial_id": f"t{strategy}{seed}", "status": "completed", "objects_placed": seed,
                                   "sim_time_s": 3.0, "fixations": 400}, events, "local")
    con.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    con.close()


def _damaged_store(tmp_path):
    db = tmp_path / "r.db"
    _store_of_12(db)
    size = db.stat().st_size
    assert size > 100_000
    rng = random.Random(19)
    with open(db, "r+b") as fh:                    # 8 KB of its pages overwritten
        fh.seek(size // 2 // 4096 * 4096)
        fh.write(bytes(rng.randrange(256) for _ in range(8192)))
    return db


def test_a_damaged_store_is_refused_by_results_list_and_resume(tmp_path):
    db = _damaged_store(tmp_path)
    f = sweep_file(tmp_path, name="kq", trials=6, strategies=("rug", "random"))
    for args in (["results", "list"], ["sweep", str(f), "--resume"]):
        p = gazelab(*args, "--db", db)
        line = one_line(p)
        assert p.returncode == 2 and "is damaged" in line and "restore it from a copy" in line, (args, line)


@pytest.mark.slow
def test_a_damaged_store_is_refused_by_every_command_that_reads_it(tmp_path):
    db = _damaged_store(tmp_path)
    for args in (["results", "query", "SELECT count(*) FROM trials"], ["results", "show", "trug1"],
                 ["results", "export", "--out", str(tmp_path / "t.csv")], ["report", "--out", str(tmp_path / "rep")],
                 ["analyze"]):
        p = gazelab(*args, "--db", db)
        line = one_line(p)
        assert p.returncode == 2 and "is damaged" in line and "restore it from a copy" in line, (args, line)


def test_a_file_size_limit_is_named_not_taken_for_a_foreign_file(tmp_path):
    import resource
    db = tmp_path / "r.db"
    _store_of_12(db)

    def limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (10240, 10240))
    for args in (["sweep", str(sweep_file(tmp_path, name="other")), "--quiet"],):
        p = subprocess.run([*GAZELAB, *args, "--db", str(db)], capture_output=True, text=True, timeout=120,
                           preexec_fn=limit)
        line = one_line(p)
        assert p.returncode == 2 and "ulimit -f" in line and "not an SQLite database" not in line, (args, line)


# -- finding 8: results query and export --------------------------------------------------------

QUERIES = ("ATTACH '{d}/x.db' AS x", "VACUUM INTO '{d}/v.db'")
MORE_QUERIES = ("/* a comment */ VACUUM INTO '{d}/w.db'", "EXPLAIN VACUUM INTO '{d}/e.db'",
                "SELECT 1; ATTACH '{d}/y.db' AS y", "WITH a AS (SELECT 1) INSERT INTO trials (trial_id) SELECT 1",
                "PRAGMA journal_mode=DELETE", "-- c\n  attach '{d}/z.db' as z")


@pytest.mark.parametrize("queries", [pytest.param(QUERIES, id="attach-vacuum"),
                                     pytest.param(MORE_QUERIES, id="more", marks=pytest.mark.slow)])
def test_results_query_writes_no_file_anywhere(tmp_path, queries):
    db = tmp_path / "r.db"
    _store_of_12(db)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    before = sorted(os.listdir(tmp_path))
    for sql in (q.format(d=elsewhere) for q in queries):
        p = gazelab("results", "query", sql, "--db", db)
        assert p.returncode == 2 and ("read-only" in one_line(p) or "one statement" in p.stderr), (sql, p.stderr)
    # nothing new but SQLite's own -wal and -shm beside the store, which any reader of a WAL store opens
    assert os.listdir(elsewhere) == []
    assert sorted(n for n in os.listdir(tmp_path) if n not in ("r.db-wal", "r.db-shm")) == before
    p = gazelab("results", "query", "SELECT count(*) FROM trials", "--db", db)
    assert p.returncode == 0 and p.stdout.splitlines() == ["count(*)", "12"]


@pytest.mark.parametrize("out", ["/proc/self/x.csv", "{tmp}/missing/x.csv"])
def test_export_to_a_bad_path_is_one_line(tmp_path, out):
    db = tmp_path / "r.db"
    _store_of_12(db)
    p = gazelab("results", "export", "--out", out.format(tmp=tmp_path), "--db", db)
    assert p.returncode == 2 and "--out" in one_line(p), p.stderr


@pytest.mark.slow
def test_an_external_router_that_dies_is_waited_for_and_the_sweep_goes_on(tmp_path):
    """`--router`: the sweep's router is not its own, so it is not restarted: the sweep waits
    until the router is back (here started again on the same port 3 s later) and goes on."""
    from orchestrator.run.cluster import free_port
    db = tmp_path / "r.db"
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    quiet = dict(stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

    def router():
        return subprocess.Popen([*GAZELAB, "router", "--listen", endpoint, "--insecure"], **quiet)
    procs = [router()]
    procs += [subprocess.Popen([*GAZELAB, "serve", kind, "--connect", endpoint, "--insecure"], **quiet)
              for kind in ("sim", "perception", "memory", "arm-left", "arm-right", "gaze")]
    try:
        f = sweep_file(tmp_path, trials=3, duration=300.0, strategies=("rug", "random"))
        p = _start_and_wait_for_a_trial(["sweep", f, "--db", db, "--quiet", "--transport", "zenoh", "--router",
                                         endpoint, "--insecure"], db)
        before = counts(db)[0]
        procs[0].kill()
        procs[0].wait()
        time.sleep(3.0)
        procs.append(router())
        out, err = p.communicate(timeout=600)
        assert before < 6, "the sweep had ended before its router was killed"
        assert p.returncode == 0 and "Traceback" not in err, err
        assert "waiting for the router" in err or "the router was away" in err, err
        assert counts(db) == (6, 6)
    finally:
        end_processes(procs)
