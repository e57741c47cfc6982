"""The results store: SQLite in WAL mode, one row per trial, one row per logged event.

A trial is written in one transaction when it ends, so a crash mid-sweep loses no stored
trial and never leaves half of one. A busy database is waited for (SQLite's busy timeout, then
retries). A file that is not SQLite, or SQLite without this schema, is refused, never written;
a store made before the `rejected` column (each service's count of rejected messages, JSON)
gets it added.
"""
from __future__ import annotations

import json
import sqlite3
import time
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
    created TEXT NOT NULL DEFAULT (datetime('now')),
    rejected TEXT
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


TRIAL_COLUMNS = ("trial_id", "sweep", "task", "strategy", "threshold_cm", "noise", "fov_h", "fov_v", "seed",
                 "duration_s", "status", "objects_placed", "fixations", "sim_time_s", "wall_s", "error", "config",
                 "summary", "transport", "created")
EVENT_COLUMNS = ("trial_id", "seq", "t", "source", "kind", "data")
BUSY_TIMEOUT_S = 30.0
RETRIES = 3                         # after the busy timeout, this many more tries ...
RETRY_PAUSE_S = 2.0                 # ... this far apart


def check_schema(con: sqlite3.Connection, path, write: bool = True):
    """Refuse a file that is not SQLite or that holds tables without our schema; with `write`,
    create the schema in an empty file and add the columns a store of an older schema lacks."""
    try:
        tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        cols = {t: {r[1] for r in con.execute(f"PRAGMA table_info({t})")} for t in ("trials", "events") if t in tables}
    except sqlite3.DatabaseError as e:
        raise StoreError(f"--db {path} is not a gazelab results store: {e}") from None
    if tables and not ({"trials", "events"} <= tables and set(TRIAL_COLUMNS) <= cols["trials"]
                       and set(EVENT_COLUMNS) <= cols["events"]):
        raise StoreError(f"--db {path} is an SQLite database without the gazelab schema (tables: "
                         f"{', '.join(sorted(tables))}); give a new file or a gazelab results store")
    if write and not tables:
        con.executescript(SCHEMA)
    elif write and "rejected" not in cols["trials"]:
        con.execute("ALTER TABLE trials ADD COLUMN rejected TEXT")


def open_store(path: str | Path, write: bool = True, timeout: float | None = None) -> sqlite3.Connection:
    """A connection to the store at `path` (created if `write`), waiting `timeout` s (default
    BUSY_TIMEOUT_S) on a busy database."""
    timeout = BUSY_TIMEOUT_S if timeout is None else timeout
    path = Path(path)
    if path.exists() and path.is_dir():
        raise StoreError(f"--db {path} is a directory; give a file path such as results.db")
    if not path.parent.exists():
        raise StoreError(f"--db {path}: folder {path.parent} does not exist")
    if not write and not path.exists():
        raise StoreError(f"--db {path} does not exist; run a trial or a sweep first")
    try:
        if path.exists() and path.stat().st_size > 0:
            with open(path, "rb") as f:
                if f.read(16) != b"SQLite format 3\x00":
                    raise StoreError(f"--db {path} is not an SQLite database (nor a gazelab results store)")
        con = sqlite3.connect(str(path), timeout=timeout)
    except OSError as e:
        raise StoreError(f"--db {path} cannot be read ({e.strerror or e})") from None
    except sqlite3.Error as e:
        raise StoreError(f"--db {path} cannot be opened ({e}); check the path and its permissions") from None
    try:
        check_schema(con, path, write)
        if write:
            con.execute("PRAGMA journal_mode=WAL")
            con.execute("PRAGMA synchronous=NORMAL")
    except StoreError:
        con.close()
        raise
    except sqlite3.Error as e:
        con.close()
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


def trial_row(config: dict, summary: dict, events: list[dict], transport: str) -> tuple[tuple, list[tuple]]:
    """The trial's row and its event rows, checked: every number SQLite can hold, every event
    record seq once (StoreError says what is wrong)."""
    fov = config["fov"]
    row = (summary["trial_id"], config.get("sweep", ""), config["task"], config["strategy"], config["threshold_cm"],
           config["noise"], fov[0], fov[1], config["seed"], config["duration_s"], summary["status"],
           summary.get("objects_placed"), summary.get("fixations"), summary.get("sim_time_s"),
           summary.get("wall_s"), summary.get("error"), json.dumps(config, allow_nan=False),
           json.dumps(summary, allow_nan=False), transport, json.dumps(summary.get("rejected") or {}))
    for v in row:
        if isinstance(v, int) and not -2 ** 63 <= v < 2 ** 63:
            raise StoreError(f"trial {summary['trial_id']}: {v} does not fit an SQLite integer")
    seqs = [e["seq"] for e in events]
    if len(set(seqs)) != len(seqs):
        raise StoreError(f"trial {summary['trial_id']}: its event log holds a record number twice")
    return row, [(summary["trial_id"], e["seq"], e["t"], e["source"], e["kind"], json.dumps(e["data"])) for e in events]


def store_trial(con: sqlite3.Connection, config: dict, summary: dict, events: list[dict], transport: str,
                retries: int | None = None, pause_s: float | None = None):
    """Write one trial in one transaction; a locked database is retried `retries` (RETRIES) times,
    `pause_s` (RETRY_PAUSE_S) apart, after the connection's busy timeout. Raises StoreError naming
    the trial if it still cannot be written."""
    retries = RETRIES if retries is None else retries
    pause_s = RETRY_PAUSE_S if pause_s is None else pause_s
    try:
        row, event_rows = trial_row(config, summary, events, transport)
    except (ValueError, TypeError) as e:
        raise StoreError(f"trial {summary.get('trial_id')}: cannot be stored: {e}") from None
    for attempt in range(retries + 1):
        try:
            with con:
                con.execute(f"INSERT INTO trials ({', '.join(TRIAL_COLUMNS[:-1])}, rejected)"
                            f" VALUES ({', '.join('?' * (len(TRIAL_COLUMNS)))})", row)
                con.executemany(f"INSERT INTO events ({', '.join(EVENT_COLUMNS)}) VALUES (?,?,?,?,?,?)", event_rows)
            return
        except sqlite3.OperationalError as e:
            if attempt == retries or "locked" not in str(e) and "busy" not in str(e):
                raise StoreError(f"trial {summary['trial_id']} could not be stored ({e})") from None
            time.sleep(pause_s)
        except sqlite3.Error as e:
            raise StoreError(f"trial {summary['trial_id']} could not be stored ({e})") from None


def trial_events(con: sqlite3.Connection, trial_id: str) -> list[dict]:
    rows = con.execute("SELECT seq, t, source, kind, data FROM events WHERE trial_id=? ORDER BY seq", (trial_id,))
    return [{"seq": s, "t": t, "source": src, "kind": k, "data": json.loads(d)} for s, t, src, k, d in rows]
