"""The results store: SQLite in WAL mode, one row per trial, one row per logged event.

A trial is written in one transaction when it ends, so a crash mid-sweep loses no stored
trial and never leaves half of one. A busy database is waited for (SQLite's busy timeout, then
retries); what a trial would write is checked before the write. The store carries its schema version (PRAGMA user_version);
a file that is not a gazelab store (another program's database, not SQLite at all, a newer
schema) is refused with one line, and an older gazelab store gains the columns added since
(ADDED_COLUMNS) when it is opened for writing. `open_readonly` is what users' queries get:
the database opened with SQLite's mode=ro, so a query cannot change it, also while a sweep writes.
"""
from __future__ import annotations

import hashlib
import json
import sqlite3
import time
from pathlib import Path

from orchestrator.measures.johansson import table_row
from orchestrator.tasks import task_hooks
from protocol.errors import GazelabError

SCHEMA_VERSION = 4          # PRAGMA user_version; 0 with a trials table = a store from before versions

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
CREATE TABLE IF NOT EXISTS johansson (
    trial_id TEXT PRIMARY KEY REFERENCES trials(trial_id),
    sequence_raw TEXT,
    sequence TEXT,
    distance INTEGER,
    distance_raw INTEGER,
    fixations INTEGER,
    duration_s REAL,
    completed INTEGER,
    phases TEXT,
    fixation_log TEXT
);
CREATE INDEX IF NOT EXISTS trials_cfg ON trials(sweep, strategy, threshold_cm, noise, fov_h, fov_v);
-- every attempt of a sweep's trial on a worker pool (orchestrator/run/pool.py): lost ones with their
-- reason, run again or not; created by any writable open, so an older store gains it
CREATE TABLE IF NOT EXISTS attempts (
    trial_id TEXT PRIMARY KEY,          -- this attempt's trial id (the stored trial's, if outcome is 'stored')
    sweep TEXT NOT NULL,
    config_hash TEXT NOT NULL,          -- the trial of the grid it is an attempt at
    attempt INTEGER NOT NULL,           -- 1, 2, ... per (sweep, config_hash)
    workers TEXT NOT NULL,              -- JSON: role -> kind/worker id
    reason TEXT,                        -- why it was lost (NULL: it was not)
    outcome TEXT NOT NULL,              -- stored | retried
    wall_s REAL,
    created TEXT NOT NULL DEFAULT (datetime('now'))
);
CREATE INDEX IF NOT EXISTS attempts_hash ON attempts(sweep, config_hash);
"""

# Columns added to `trials` since the first schema, in order. A new store and an old one both
# get them here (ALTER TABLE ADD COLUMN), so every schema change is one line of this list and
# SCHEMA_VERSION + 1. Readers must tolerate a column's absence only in read-only opens of old stores.
ADDED_COLUMNS = (
    ("experiment", "TEXT NOT NULL DEFAULT ''"),     # v2: the experiment of the sweep (sensitivity, noise, fov, ...)
    ("config_hash", "TEXT NOT NULL DEFAULT ''"),    # v2: config_hash(config): a sweep's trial identity for --resume
    ("rejected", "TEXT"),                           # v3: each service's count of rejected messages (JSON)
    ("interference", "TEXT"),                       # v4: NULL, or what was rejected during the trial (one line)
)
ADDED_INDEXES = "CREATE INDEX IF NOT EXISTS trials_sweep_hash ON trials(sweep, config_hash);"
# the columns of the first schema: a `trials` table without them is not ours
_BASE_COLUMNS = {"trial_id", "sweep", "task", "strategy", "threshold_cm", "noise", "fov_h", "fov_v", "seed",
                 "status", "config", "summary"}


class StoreError(GazelabError, RuntimeError):
    """The results store cannot be opened or written; the message says where and why."""
    exit_code = 2


TRIAL_COLUMNS = ("trial_id", "sweep", "task", "strategy", "threshold_cm", "noise", "fov_h", "fov_v", "seed",
                 "duration_s", "status", "objects_placed", "fixations", "sim_time_s", "wall_s", "error", "config",
                 "summary", "transport", "experiment", "config_hash", "rejected", "interference")
EVENT_COLUMNS = ("trial_id", "seq", "t", "source", "kind", "data")
BUSY_TIMEOUT_S = 30.0
RETRIES = 3                         # after the busy timeout, this many more tries ...
RETRY_PAUSE_S = 2.0                 # ... this far apart


def _not_sqlite(path: Path):
    """Refuse, without opening it, a non-empty file that is not SQLite at all."""
    try:
        if path.exists() and path.stat().st_size > 0:
            with open(path, "rb") as f:
                if f.read(16) != b"SQLite format 3\x00":
                    raise StoreError(f"--db {path} is not an SQLite database (nor a gazelab results store)")
    except OSError as e:
        raise StoreError(f"--db {path} cannot be read ({e.strerror or e})") from None


# settings added after stores were written: at their default they are left out of the hash, so
# the trials stored before them keep their identity (a --resume does not run them again)
LATER_SETTINGS = {"driver": "sapien", "clock": "sim", "frames": "detections", "forgetting_clock": "timer",
                  "discount_unit": "second"}


def config_hash(config: dict) -> str:
    """A trial's identity within a sweep: its full configuration (everything but the trial id,
    which is not part of it), as canonical JSON, hashed. Same settings and seed, same hash."""
    config = {k: v for k, v in config.items() if not (k in LATER_SETTINGS and v == LATER_SETTINGS[k])}
    return hashlib.sha256(json.dumps(config, sort_keys=True, separators=(",", ":")).encode()).hexdigest()[:20]


def _recognise(con: sqlite3.Connection, path) -> tuple[int, set[str]]:
    """(schema version, columns of trials) of a gazelab store, (0, set()) of an empty file; else StoreError."""
    try:
        version = con.execute("PRAGMA user_version").fetchone()[0]
        tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        cols = {r[1] for r in con.execute("PRAGMA table_info(trials)")}
    except sqlite3.DatabaseError as e:
        raise StoreError(f"--db {path} is not a gazelab results store: not an SQLite database ({e})") from None
    if version > SCHEMA_VERSION:
        raise StoreError(f"--db {path} has schema version {version}, which this gazelab does not know "
                         f"(it reads versions up to {SCHEMA_VERSION}): a newer gazelab's store or another program's database")
    if tables and not _BASE_COLUMNS <= cols:
        raise StoreError(f"--db {path} is an SQLite database without the gazelab schema, not a gazelab results store "
                         f"(tables: {', '.join(sorted(tables)) or 'none'}); give another --db")
    return version, cols


def _migrate(con: sqlite3.Connection, cols: set[str]):
    """Bring a new or older gazelab store to SCHEMA_VERSION: only additions, in one transaction."""
    with con:
        con.execute("BEGIN IMMEDIATE")
        cols = {r[1] for r in con.execute("PRAGMA table_info(trials)")}      # again, under the write lock
        for name, decl in ADDED_COLUMNS:
            if name not in cols:
                con.execute(f"ALTER TABLE trials ADD COLUMN {name} {decl}")
        con.execute(ADDED_INDEXES)
        con.execute(f"PRAGMA user_version={SCHEMA_VERSION}")


def open_store(path: str | Path, write: bool = True, timeout: float | None = None) -> sqlite3.Connection:
    """The store at `path` for writing (created if need be, migrated if older), waiting `timeout` s
    (default BUSY_TIMEOUT_S) on a busy database; with write=False, `open_readonly`."""
    if not write:
        return open_readonly(path)
    path = Path(path)
    if path.exists() and path.is_dir():
        raise StoreError(f"--db {path} is a directory; give a file path such as results.db")
    if not path.parent.exists():
        raise StoreError(f"--db {path}: folder {path.parent} does not exist")
    _not_sqlite(path)

    def prepare(con):
        version, cols = _recognise(con, path)
        con.execute("PRAGMA journal_mode=WAL")
        con.execute("PRAGMA synchronous=NORMAL")
        con.executescript(SCHEMA)
        if version < SCHEMA_VERSION or not {c for c, _ in ADDED_COLUMNS} <= cols:
            _migrate(con, cols)
    return _connect(path, str(path), {}, BUSY_TIMEOUT_S if timeout is None else timeout, prepare,
                    "for writing", "; check the path and its permissions")


def _connect(path, target: str, kw: dict, timeout: float, prepare, what: str, hint: str = "") -> sqlite3.Connection:
    """sqlite3.connect(target), then prepare(con); any failure closes the connection and becomes a
    StoreError that names the file."""
    con = None
    try:
        con = sqlite3.connect(target, timeout=timeout, **kw)
        prepare(con)
    except StoreError:
        if con is not None:
            con.close()
        raise
    except sqlite3.Error as e:
        if con is not None:
            con.close()
        raise StoreError(f"--db {path} cannot be opened {what} ({e}){hint}") from None
    return con


def open_readonly(path: str | Path) -> sqlite3.Connection:
    """The store opened read-only (SQLite URI mode=ro, query_only): a user's SQL cannot change it.
    Works while a sweep writes (WAL readers see the last committed trial)."""
    path = Path(path)
    if not path.exists():
        raise StoreError(f"--db {path} does not exist; run a trial or a sweep first")
    if path.is_dir():
        raise StoreError(f"--db {path} is a directory; give a file path such as results.db")
    _not_sqlite(path)

    def prepare(con):
        _recognise(con, path)
        con.execute("PRAGMA query_only=ON")
    return _connect(path, f"{path.resolve().as_uri()}?mode=ro", {"uri": True}, BUSY_TIMEOUT_S, prepare, "for reading")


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
    """The trial's row (TRIAL_COLUMNS) and its event rows, checked: every number SQLite can hold,
    every event record seq once (StoreError says what is wrong)."""
    fov = config["fov"]
    row = (summary["trial_id"], config.get("sweep", ""), config["task"], config["strategy"], config["threshold_cm"],
           config["noise"], fov[0], fov[1], config["seed"], config["duration_s"], summary["status"],
           summary.get("objects_placed"), summary.get("fixations"), summary.get("sim_time_s"),
           summary.get("wall_s"), summary.get("error"), json.dumps(config, allow_nan=False),
           json.dumps(summary, allow_nan=False), transport, config.get("experiment", ""), config_hash(config),
           json.dumps(summary.get("rejected") or {}), summary.get("interference"))
    for v in row:
        if isinstance(v, int) and not -2 ** 63 <= v < 2 ** 63:
            raise StoreError(f"trial {summary['trial_id']}: {v} does not fit an SQLite integer")
    seqs = [e["seq"] for e in events]
    if len(set(seqs)) != len(seqs):
        raise StoreError(f"trial {summary['trial_id']}: its event log holds a record number twice")
    return row, [(summary["trial_id"], e["seq"], e["t"], e["source"], e["kind"], json.dumps(e["data"])) for e in events]


JOHANSSON_COLUMNS = ("trial_id", "sequence_raw", "sequence", "distance", "distance_raw", "fixations", "duration_s",
                     "completed", "phases", "fixation_log")


def johansson_row(config: dict, summary: dict, events: list[dict]) -> tuple | None:
    """A Johansson trial's row of the `johansson` table (orchestrator/johansson.table_row, from its
    event log), None for another task's trial or a trial that did not run (no sim time)."""
    if not task_hooks(config.get("task")).own_measures or summary.get("sim_time_s") is None:
        return None
    r = table_row(summary["trial_id"], events, float(summary["sim_time_s"]), bool(summary.get("task_done")))
    return tuple(json.dumps(r[c], allow_nan=False) if c in ("phases", "fixation_log") else r[c]
                 for c in JOHANSSON_COLUMNS)


def store_trial(con: sqlite3.Connection, config: dict, summary: dict, events: list[dict], transport: str,
                retries: int | None = None, pause_s: float | None = None):
    """Write one trial in one transaction; a locked database is retried `retries` (RETRIES) times,
    `pause_s` (RETRY_PAUSE_S) apart, after the connection's busy timeout. Raises StoreError naming
    the trial if it still cannot be written."""
    retries = RETRIES if retries is None else retries
    pause_s = RETRY_PAUSE_S if pause_s is None else pause_s
    try:
        row, event_rows = trial_row(config, summary, events, transport)
        jrow = johansson_row(config, summary, events)
    except (ValueError, TypeError) as e:
        raise StoreError(f"trial {summary.get('trial_id')}: cannot be stored: {e}") from None
    for attempt in range(retries + 1):
        try:
            with con:
                con.execute(f"INSERT INTO trials ({', '.join(TRIAL_COLUMNS)}) VALUES ({', '.join('?' * len(TRIAL_COLUMNS))})",
                            row)
                con.executemany(f"INSERT INTO events ({', '.join(EVENT_COLUMNS)}) VALUES (?,?,?,?,?,?)", event_rows)
                if jrow is not None:
                    con.execute(f"INSERT INTO johansson ({', '.join(JOHANSSON_COLUMNS)}) VALUES "
                                f"({', '.join('?' * len(JOHANSSON_COLUMNS))})", jrow)
            return
        except sqlite3.OperationalError as e:
            if attempt == retries or "locked" not in str(e) and "busy" not in str(e):
                raise StoreError(f"trial {summary['trial_id']} could not be stored ({e})") from None
            time.sleep(pause_s)
        except sqlite3.Error as e:
            raise StoreError(f"trial {summary['trial_id']} could not be stored ({e})") from None


def record_attempt(con: sqlite3.Connection, sweep: str, chash: str, trial_id: str, workers: dict,
                   reason: str | None, outcome: str, wall_s: float) -> int:
    """Store one attempt at a sweep's trial (table `attempts`); returns its number (1, 2, ...)."""
    wjson = json.dumps({r: f"{k}/{w}" for r, (k, w) in workers.items()}, sort_keys=True)
    try:
        with con:
            n = con.execute("SELECT coalesce(max(attempt), 0) + 1 FROM attempts WHERE sweep=? AND config_hash=?",
                            (sweep, chash)).fetchone()[0]
            con.execute("INSERT INTO attempts (trial_id, sweep, config_hash, attempt, workers, reason, outcome, wall_s) "
                        "VALUES (?,?,?,?,?,?,?,?)", (trial_id, sweep, chash, n, wjson, reason, outcome, round(wall_s, 3)))
    except sqlite3.Error as e:
        raise StoreError(f"attempt {trial_id} could not be stored ({e})") from None
    return n


def trial_events(con: sqlite3.Connection, trial_id: str) -> list[dict]:
    rows = con.execute("SELECT seq, t, source, kind, data FROM events WHERE trial_id=? ORDER BY seq", (trial_id,))
    return [{"seq": s, "t": t, "source": src, "kind": k, "data": json.loads(d)} for s, t, src, k, d in rows]
