"""The results store for users: schema version, old stores migrated, foreign files refused,
read-only queries, export, and reading while a sweep writes."""
import json
import sqlite3
import subprocess

import pytest

from orchestrator.results.store import (ADDED_COLUMNS, SCHEMA_VERSION, StoreError, config_hash, open_readonly, open_store,
                                store_trial)
from protocol.config import TrialConfig


@pytest.fixture
def gazelab(capsys):
    """The CLI in this process (its exit status and output), faster than a subprocess per call."""
    from orchestrator.cli import main

    def run(*args):
        capsys.readouterr()
        code = main(list(args))
        out = capsys.readouterr()
        return subprocess.CompletedProcess(args, code, out.out, out.err)
    return run


def put(con, seed=1, strategy="random", sweep="s", placed=2):
    cfg = TrialConfig(strategy=strategy, seed=seed, sweep=sweep, experiment="e").to_dict()
    tid = f"t{sweep}{strategy}{seed}"
    s = {"trial_id": tid, "objects_placed": placed, "fixations": 5, "sim_time_s": 300.0, "wall_s": 1.0,
         "status": "completed", "error": None}
    events = [{"seq": i, "t": float(i), "source": "gaze", "kind": "fixation", "data": {"landmark": None, "seen": []}}
              for i in range(3)]
    store_trial(con, cfg, s, events, "local")
    return tid, cfg


@pytest.fixture
def db(tmp_path):
    path = tmp_path / "r.db"
    con = open_store(path)
    put(con, 1)
    put(con, 2, "rug", placed=4)
    put(con, 1, sweep="other")
    con.close()
    return path


def test_a_new_store_carries_its_schema_version_and_the_trial_identity(db):
    con = sqlite3.connect(db)
    assert con.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
    cfg, h, exp = con.execute("SELECT config, config_hash, experiment FROM trials WHERE trial_id='tsrug2'").fetchone()
    assert h == config_hash(json.loads(cfg)) and exp == "e"
    a = TrialConfig(seed=1).to_dict()
    assert config_hash(a) == config_hash(dict(reversed(list(a.items()))))            # key order does not matter
    assert config_hash(a) != config_hash(TrialConfig(seed=2).to_dict())


OLD_SCHEMA = """
CREATE TABLE trials (trial_id TEXT PRIMARY KEY, sweep TEXT NOT NULL DEFAULT '', task TEXT NOT NULL,
  strategy TEXT NOT NULL, threshold_cm REAL NOT NULL, noise REAL NOT NULL, fov_h REAL NOT NULL, fov_v REAL NOT NULL,
  seed INTEGER NOT NULL, duration_s REAL NOT NULL, status TEXT NOT NULL, objects_placed INTEGER, fixations INTEGER,
  sim_time_s REAL, wall_s REAL, error TEXT, config TEXT NOT NULL, summary TEXT, transport TEXT,
  created TEXT NOT NULL DEFAULT (datetime('now')));
CREATE TABLE events (trial_id TEXT NOT NULL REFERENCES trials(trial_id), seq INTEGER NOT NULL, t REAL NOT NULL,
  source TEXT NOT NULL, kind TEXT NOT NULL, data TEXT NOT NULL, PRIMARY KEY (trial_id, seq));
INSERT INTO trials (trial_id, sweep, task, strategy, threshold_cm, noise, fov_h, fov_v, seed, duration_s, status,
  objects_placed, config) VALUES ('told', 'quick-20260101', 'pickplace', 'random', 1, 1, 60, 40, 1, 300,
  'completed', 3, '{}');
"""


def test_an_older_gazelab_store_is_migrated_and_keeps_its_trials(tmp_path):
    path = tmp_path / "old.db"
    con = sqlite3.connect(path)
    con.executescript(OLD_SCHEMA)
    con.close()
    ro = open_readonly(path)                      # readable as it is, not changed by reading
    assert ro.execute("SELECT count(*) FROM trials").fetchone()[0] == 1
    ro.close()
    assert sqlite3.connect(path).execute("PRAGMA user_version").fetchone()[0] == 0
    con = open_store(path)
    cols = {r[1] for r in con.execute("PRAGMA table_info(trials)")}
    assert {c for c, _ in ADDED_COLUMNS} <= cols
    assert con.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
    assert con.execute("SELECT trial_id, objects_placed, experiment FROM trials").fetchall() == [("told", 3, "")]
    put(con, 5)                                   # and takes new trials
    con.close()
    open_store(path).close()                      # opening again changes nothing
    assert sqlite3.connect(path).execute("SELECT count(*) FROM trials").fetchone()[0] == 2


@pytest.mark.parametrize("make, why", [
    (lambda p: p.write_bytes(b"name,placed\nrug,4\n" * 50), "not an SQLite database"),
    (lambda p: sqlite3.connect(p).executescript("CREATE TABLE photos (id INTEGER, jpeg BLOB);"), "not a gazelab"),
    (lambda p: sqlite3.connect(p).executescript("CREATE TABLE trials (id INTEGER);"), "not a gazelab"),
    (lambda p: sqlite3.connect(p).executescript(f"PRAGMA user_version={SCHEMA_VERSION + 1};"), "schema version"),
])
def test_a_file_it_does_not_know_is_refused_with_one_line(tmp_path, make, why, gazelab):
    path = tmp_path / "x.db"
    make(path)
    before = path.read_bytes()
    for opener in (open_store, open_readonly):
        with pytest.raises(StoreError, match=why):
            opener(path)
    assert path.read_bytes() == before                        # left as it was
    for args in (["results", "query", "SELECT 1"], ["results", "list"], ["trial", "--duration", "5"],
                 ["sweep", "quick", "--trials", "1"]):
        p = gazelab(*args, "--db", str(path))
        assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1 and why in p.stderr, (args, p.stderr)
    assert path.read_bytes() == before


def test_a_query_cannot_change_the_store(db, gazelab):
    for sql in ("DELETE FROM trials", "DROP TABLE events", "UPDATE trials SET objects_placed=99",
                "PRAGMA user_version=7", "CREATE TABLE x (a)"):
        p = gazelab("results", "query", sql, "--db", str(db))
        assert p.returncode == 2 and "read-only" in p.stderr and len(p.stderr.strip().splitlines()) == 1, (sql, p.stderr)
    con = sqlite3.connect(db)
    assert con.execute("SELECT count(*), sum(objects_placed) FROM trials").fetchone() == (3, 8)
    assert con.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
    p = gazelab("results", "query", "SELECT strategy, objects_placed FROM trials WHERE sweep='s' ORDER BY strategy",
                "--db", str(db))
    assert p.returncode == 0 and p.stdout.splitlines() == ["strategy\tobjects_placed", "random\t2", "rug\t4"]


def test_export_writes_the_rows_as_csv_and_parquet(db, tmp_path, gazelab):
    import pandas as pd
    out = tmp_path / "trials.csv"
    p = gazelab("results", "export", "--format", "csv", "--events", "--out", str(out), "--db", str(db))
    assert p.returncode == 0, p.stderr
    t = pd.read_csv(out)
    assert len(t) == 3 and {"trial_id", "strategy", "objects_placed", "experiment", "config_hash", "config"} <= set(t)
    assert sorted(t.objects_placed) == [2, 2, 4]
    ev = pd.read_csv(tmp_path / "trials.events.csv")
    assert len(ev) == 9 and set(ev.trial_id) == set(t.trial_id) and json.loads(ev.data[0])["seen"] == []
    pq = tmp_path / "s.parquet"
    p = gazelab("results", "export", "--format", "parquet", "--events", "--sweep", "s", "--out", str(pq),
                "--db", str(db))
    assert p.returncode == 0, p.stderr
    t = pd.read_parquet(pq)
    assert sorted(t.strategy) == ["random", "rug"] and set(t.sweep) == {"s"}
    assert len(pd.read_parquet(tmp_path / "s.events.parquet")) == 6
    p = gazelab("results", "export", "--db", str(db))
    assert p.returncode == 2 and "--out" in p.stderr
    p = gazelab("results", "export", "--out", str(tmp_path / "no" / "x.csv"), "--db", str(db))
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1


def test_queries_and_exports_work_while_a_sweep_writes(db, tmp_path, gazelab):
    writer = open_store(db)
    writer.execute("BEGIN IMMEDIATE")                  # a trial being written, not yet committed
    put_cfg = TrialConfig(seed=9, sweep="s").to_dict()
    writer.execute("INSERT INTO trials (trial_id, sweep, task, strategy, threshold_cm, noise, fov_h, fov_v, seed,"
                   " duration_s, status, config) VALUES ('tw', 's', 'pickplace', 'random', 1, 1, 60, 40, 9, 300,"
                   " 'completed', ?)", (json.dumps(put_cfg),))
    try:
        p = gazelab("results", "query", "SELECT count(*) FROM trials", "--db", str(db))
        assert p.returncode == 0 and p.stdout.splitlines()[1] == "3"          # the committed trials, no wait
        p = gazelab("results", "export", "--out", str(tmp_path / "w.csv"), "--db", str(db))
        assert p.returncode == 0 and "(3 rows)" in p.stdout
    finally:
        writer.execute("COMMIT")
        writer.close()
    p = gazelab("results", "query", "SELECT count(*) FROM trials", "--db", str(db))
    assert p.stdout.splitlines()[1] == "4"
