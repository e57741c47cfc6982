"""The results store: SQLite in WAL mode, one row per trial, one row per logged event.

A trial is written in one transaction when it ends, so a crash mid-sweep loses no stored
trial and never leaves half of one.
"""
from __future__ import annotations

import json
import sqlite3
from pathlib import Path

SCHEMA = """
CREATE TABLE IF NOT EXISTS trials (
    trial_id TEXT PRIMARY KEY,
    sweep TEXT NOT NULL DEFAULT '',
    task TEXT NOT NULL,
    strategy TEXT NOT NULL,
    threshold_cm REAL NOT NULL,
    noise REAL NOT NULL,
    fov_h REAL NOT NULL,
    fov_v REAL NOT NULL,
    seed INTEGER NOT NULL,
    duration_s REAL NOT NULL,
    status TEXT NOT NULL,
    objects_placed INTEGER,
    fixations INTEGER,
    sim_time_s REAL,
    wall_s REAL,
    error TEXT,
    config TEXT NOT NULL,
    summary TEXT,
    transport TEXT,
    created TEXT NOT NULL DEFAULT (datetime('now'))
);
CREATE TABLE IF NOT EXISTS events (
    trial_id TEXT NOT NULL REFERENCES trials(trial_id),
    seq INTEGER NOT NULL,
    t REAL NOT NULL,
    source TEXT NOT NULL,
    kind TEXT NOT NULL,
    data TEXT NOT NULL,
    PRIMARY KEY (trial_id, seq)
);
CREATE INDEX IF NOT EXISTS events_kind ON events(trial_id, kind);
CREATE INDEX IF NOT EXISTS trials_cfg ON trials(sweep, strategy, threshold_cm, noise, fov_h, fov_v);
"""


class StoreError(RuntimeError):
    """The results store cannot be opened or written; the message says where and why."""


def open_store(path: str | Path) -> sqlite3.Connection:
    path = Path(path)
    if path.exists() and path.is_dir():
        raise StoreError(f"--db {path} is a directory; give a file path such as results.db")
    if not path.parent.exists():
        raise StoreError(f"--db {path}: folder {path.parent} does not exist")
    try:
        con = sqlite3.connect(str(path), timeout=30)
        con.execute("PRAGMA journal_mode=WAL")
        con.execute("PRAGMA synchronous=NORMAL")
        con.executescript(SCHEMA)
    except sqlite3.Error as e:
        raise StoreError(f"--db {path} cannot be opened for writing ({e}); check the path and its permissions") from None
    return con


def check_writable(path: str | Path):
    """Fail early (before a trial runs) if the store cannot be opened for writing."""
    con = open_store(path)
    try:
        con.execute("BEGIN IMMEDIATE")
        con.execute("ROLLBACK")
    except sqlite3.Error as e:
        raise StoreError(f"--db {path} is not writable ({e})") from None
    finally:
        con.close()


def store_trial(con: sqlite3.Connection, config: dict, summary: dict, events: list[dict], transport: str):
    fov = config["fov"]
    with con:
        con.execute(
            "INSERT INTO trials (trial_id, sweep, task, strategy, threshold_cm, noise, fov_h, fov_v, seed, duration_s,"
            " status, objects_placed, fixations, sim_time_s, wall_s, error, config, summary, transport)"
            " VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?)",
            (summary["trial_id"], config.get("sweep", ""), config["task"], config["strategy"], config["threshold_cm"],
             config["noise"], fov[0], fov[1], config["seed"], config["duration_s"], summary["status"],
             summary.get("objects_placed"), summary.get("fixations"), summary.get("sim_time_s"),
             summary.get("wall_s"), summary.get("error"), json.dumps(config), json.dumps(summary), transport))
        con.executemany(
            "INSERT INTO events (trial_id, seq, t, source, kind, data) VALUES (?,?,?,?,?,?)",
            [(summary["trial_id"], e["seq"], e["t"], e["source"], e["kind"], json.dumps(e["data"])) for e in events])


def trial_events(con: sqlite3.Connection, trial_id: str) -> list[dict]:
    rows = con.execute("SELECT seq, t, source, kind, data FROM events WHERE trial_id=? ORDER BY seq", (trial_id,))
    return [{"seq": s, "t": t, "source": src, "kind": k, "data": json.loads(d)} for s, t, src, k, d in rows]
