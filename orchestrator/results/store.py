"""The results store: SQLite in WAL mode, one row per trial, one row per logged event.

A trial is written in one transaction when it ends, so a crash mid-sweep loses no stored
trial and never leaves half of one. A busy database is waited for (SQLite's busy timeout, then
retries); what a trial would write is checked before the write. The store carries its schema version (PRAGMA user_version);
a file that is not a gazelab store (another program's database, not SQLite at all, a newer
schema) is refused with one line, and an older gazelab store gains the columns added since
(ADDED_COLUMNS) when it is opened for writing. `open_readonly` is what users' queries get:
the database opened with SQLite's mode=ro, so a query cannot change it, also while a sweep writes.

One row per trial: a sweep's trial (sweep, config_hash: its settings and seed) is stored once, by
a UNIQUE index (schema 4), whatever runs at once; a store from before keeps its second copies in
table `duplicate_trials` (moved there by the migration, with the trial they repeat). Every open
checks the file (PRAGMA quick_check) and refuses a damaged one; a write that fails says why
(`write_cause`: the file-size limit, a full disk, a read-only file system, permissions).
"""
from __future__ import annotations

import contextlib
import errno
import fcntl
import hashlib
import json
import os
import re
import resource
import sqlite3
import sys
import time
from pathlib import Path

from orchestrator.measures.johansson import table_row
from orchestrator.tasks import task_hooks
from protocol.errors import GazelabError

SCHEMA_VERSION = 5          # PRAGMA user_version; 0 with a trials table = a store from before versions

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
-- v5: the clouds visual memory believed after each fixation, thinned, for `gazelab replay`
-- (orchestrator/results/snapshots.py: at most THIN particles per landmark, MAX_BYTES per trial);
-- created by any writable open, so an older store gains it (its trials have no rows here)
CREATE TABLE IF NOT EXISTS snapshots (
    trial_id TEXT NOT NULL REFERENCES trials(trial_id),
    seq INTEGER NOT NULL,               -- the frame event's number (the beliefs' seq)
    t REAL NOT NULL,                    -- sim time, s
    data BLOB NOT NULL,                 -- the landmarks: msgpack, zlib (snapshots.decode)
    PRIMARY KEY (trial_id, seq)
);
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
# v4: one row per trial of a sweep. A constraint, not a check before the insert: two processes that
# both find a trial missing cannot both store it. Trials of no sweep (`gazelab trial`) and those
# stored before v2 (no config_hash) are not a grid's and are left out.
UNIQUE_TRIAL = ("CREATE UNIQUE INDEX IF NOT EXISTS trials_one_per_trial ON trials(sweep, config_hash) "
                "WHERE sweep != '' AND config_hash != ''")
# a store from before v4 may hold a trial twice (two sweeps ran at once): the later copies are
# moved here, row for row, with the trial id of the copy kept (`duplicate_of`); their events stay
DUPLICATES_TABLE = "duplicate_trials"
# the columns of the first schema: a `trials` table without them is not ours
_BASE_COLUMNS = {"trial_id", "sweep", "task", "strategy", "threshold_cm", "noise", "fov_h", "fov_v", "seed",
                 "status", "config", "summary"}


class StoreError(GazelabError, RuntimeError):
    """The results store cannot be opened or written; the message says where and why."""
    exit_code = 2


class DuplicateTrial(StoreError):
    """The trial's sweep already holds its configuration and seed: it is not stored twice."""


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
            if _header(path) != b"SQLite format 3\x00":
                raise StoreError(f"--db {path} is not an SQLite database (nor a gazelab results store)")
    except OSError as e:
        raise StoreError(f"--db {path} cannot be read ({e.strerror or e})") from None


def _header(path: Path) -> bytes:
    """The file's first 16 bytes, read without closing a descriptor of a file this process has open.
    Closing any descriptor of a file drops every POSIX lock the process holds on it: SQLite's
    shared lock of an open connection included, after which another process's connection, closing,
    takes itself for the last, checkpoints and deletes the WAL under the writer (whose trials then
    stay invisible to every other reader until it closes). So a descriptor this process already has
    on the file is read (pread), and one is opened and closed only when there is none."""
    st = os.stat(path)
    try:
        fds = os.listdir("/proc/self/fd")
    except OSError:
        fds = []
    for name in fds:
        try:
            fst = os.fstat(int(name))
            if (fst.st_dev, fst.st_ino) == (st.st_dev, st.st_ino):
                return os.pread(int(name), 16, 0)
        except (OSError, ValueError):
            continue
    with open(path, "rb") as f:
        return f.read(16)


# settings added after stores were written: at their default they are left out of the hash, so
# the trials stored before them keep their identity (a --resume does not run them again)
LATER_SETTINGS = {"driver": "sapien", "clock": "sim", "frames": "detections", "forgetting_clock": "timer",
                  "discount_unit": "second"}


def config_hash(config: dict) -> str:
    """A trial's identity within a sweep: its full configuration (everything but the trial id,
    which is not part of it), as canonical JSON, hashed. Same settings and seed, same hash."""
    config = {k: v for k, v in config.items() if not (k in LATER_SETTINGS and v == LATER_SETTINGS[k])}
    return hashlib.sha256(json.dumps(config, sort_keys=True, separators=(",", ":")).encode()).hexdigest()[:20]


def _recognise(con: sqlite3.Connection, path, full: bool = False) -> tuple[int, set[str]]:
    """(schema version, columns of trials) of a gazelab store, (0, set()) of an empty file; else StoreError."""
    try:
        version = con.execute("PRAGMA user_version").fetchone()[0]
        tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        cols = {r[1] for r in con.execute("PRAGMA table_info(trials)")}
    except sqlite3.DatabaseError as e:
        # the file starts as SQLite does (_not_sqlite): the cause is the file's state or the system's
        cause = write_cause(path, e)
        raise StoreError(f"--db {path} cannot be opened: {cause}" if cause else damaged(path, e)) from None
    if version > SCHEMA_VERSION:
        raise StoreError(f"--db {path} has schema version {version}, which this gazelab does not know "
                         f"(it reads versions up to {SCHEMA_VERSION}): a newer gazelab's store or another program's database")
    if tables and not _BASE_COLUMNS <= cols:
        raise StoreError(f"--db {path} is an SQLite database without the gazelab schema, not a gazelab results store "
                         f"(tables: {', '.join(sorted(tables)) or 'none'}); give another --db")
    if tables:
        _check_intact(con, path, tables, full)
    return version, cols


def damaged(path, e) -> str:
    """What a damaged store's user is told, and what to do, in one line."""
    why = " ".join(str(e).replace("*** in database main ***", "").split())
    return (f"--db {path} is damaged ({why}); its trials cannot be trusted: restore it from a copy, or save "
            f"what can still be read with `sqlite3 {path} .recover | sqlite3 recovered.db` and use that --db")


# A store up to this size is checked whole at every open (quick_check reads every page: ~11 ms per
# MB here, so ~0.35 s at 32 MB); a larger one has its tables but `events` checked at every open
# (37 ms for 3000 trials), and is checked whole when a sweep starts or resumes on it (6 s for 3000
# trials, 519 MB: benchmarks/store_check.py). Its events are read through `reading`, which turns
# SQLite's "malformed" into the same one line.
FULL_CHECK_BYTES = 32 << 20
SMALL_TABLES = ("sqlite_schema", "trials", "johansson", "attempts", DUPLICATES_TABLE)


def _check_intact(con: sqlite3.Connection, path, tables: set[str], full: bool = False):
    """SQLite's quick_check (every page of a b-tree, the b-trees' order and their cells; not the
    indexes' contents against their tables, which integrity_check adds at 3.7 times the cost) of
    the whole file, or of the tables but `events` of a store above FULL_CHECK_BYTES unless `full`;
    StoreError naming the first fault."""
    size = sum(p.stat().st_size for p in (Path(path), Path(f"{path}-wal")) if p.exists())
    whole = full or size <= FULL_CHECK_BYTES
    checks = ["PRAGMA quick_check(1)"] if whole else [
        f"PRAGMA quick_check({t})" for t in SMALL_TABLES if t in tables or t == "sqlite_schema"]
    for sql in checks:
        try:
            first = con.execute(sql).fetchone()[0]
        except sqlite3.DatabaseError as e:
            first = str(e)
        if first != "ok":
            raise StoreError(damaged(path, first))


@contextlib.contextmanager
def reading(path):
    """Reads of a store (its events above all, which a large store's open does not check):
    SQLite's "database disk image is malformed" becomes the one line of `damaged`."""
    try:
        yield
    except sqlite3.DatabaseError as e:
        if "malformed" in str(e) or "not a database" in str(e):
            raise StoreError(damaged(path, e)) from None
        raise


def write_cause(path, e: BaseException | None = None) -> str | None:
    """Why the store at `path` (and its -wal and -shm files beside it) cannot be written, as the
    system sees it, or None when none of the causes below is there: SQLite reports a file-size
    limit as "disk I/O error" or "not a database", a full disk as "database or disk is full"."""
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    soft, _ = resource.getrlimit(resource.RLIMIT_FSIZE)
    sizes = [p.stat().st_size for p in (path, Path(f"{path}-wal")) if p.exists()]
    if soft != resource.RLIM_INFINITY and (soft < 32768 or any(sz >= soft - 65536 for sz in sizes)):
        return (f"the file-size limit (ulimit -f) of {soft} bytes stops it"
                + (f" (the store is {max(sizes)} bytes, its -shm file 32768)" if sizes else "")
                + "; raise it (ulimit -f unlimited) or give another --db")
    try:
        vfs = os.statvfs(folder)
    except OSError:
        vfs = None
    if vfs is not None and vfs.f_flag & os.ST_RDONLY:
        return f"{folder} is on a read-only file system; give a --db on a writable one"
    if vfs is not None and vfs.f_bavail * vfs.f_frsize < 1 << 20:
        return f"the disk holding {folder} is full ({vfs.f_bavail * vfs.f_frsize} bytes free); free some space or give another --db"
    if isinstance(e, OSError) and e.errno in (errno.EFBIG, errno.ENOSPC, errno.EROFS):
        return f"{os.strerror(e.errno)}"
    if (path.exists() and not os.access(path, os.W_OK)) or not os.access(folder, os.W_OK):
        return (f"no permission to write {path if path.exists() and not os.access(path, os.W_OK) else folder} "
                "(SQLite writes the store and its -wal and -shm files beside it)")
    return None


def _migrate(con: sqlite3.Connection, cols: set[str]):
    """Bring a new or older gazelab store to SCHEMA_VERSION in one transaction: columns added;
    second copies of a sweep's trial (a store from before v4) moved to DUPLICATES_TABLE, so the
    UNIQUE index can be made. Returns how many were moved."""
    with con:
        con.execute("BEGIN IMMEDIATE")
        cols = {r[1] for r in con.execute("PRAGMA table_info(trials)")}      # again, under the write lock
        for name, decl in ADDED_COLUMNS:
            if name not in cols:
                con.execute(f"ALTER TABLE trials ADD COLUMN {name} {decl}")
        con.execute(ADDED_INDEXES)
        moved = _move_duplicates(con)
        con.execute(UNIQUE_TRIAL)
        con.execute(f"PRAGMA user_version={SCHEMA_VERSION}")
    return moved


def _move_duplicates(con: sqlite3.Connection) -> int:
    """Every copy of a sweep's trial but the first stored (the lowest rowid: rows are appended) goes to
    DUPLICATES_TABLE with `duplicate_of` = the kept trial's id. Nothing is deleted from the file:
    its events stay in `events` under its own trial id."""
    dups = con.execute(
        "SELECT t.trial_id, (SELECT k.trial_id FROM trials k WHERE k.sweep=t.sweep AND k.config_hash=t.config_hash "
        "ORDER BY k.rowid LIMIT 1) FROM trials t WHERE t.sweep != '' AND t.config_hash != '' "
        "AND EXISTS (SELECT 1 FROM trials u WHERE u.sweep=t.sweep AND u.config_hash=t.config_hash "
        "AND u.rowid < t.rowid)").fetchall()
    if not dups:
        return 0
    con.execute(f"CREATE TABLE IF NOT EXISTS {DUPLICATES_TABLE} AS SELECT *, '' AS duplicate_of FROM trials WHERE 0")
    cols = ", ".join(r[1] for r in con.execute("PRAGMA table_info(trials)"))
    for tid, kept in dups:
        con.execute(f"INSERT INTO {DUPLICATES_TABLE} ({cols}, duplicate_of) SELECT {cols}, ? FROM trials "
                    "WHERE trial_id=?", (kept, tid))
        con.execute("DELETE FROM trials WHERE trial_id=?", (tid,))
    return len(dups)


def open_store(path: str | Path, write: bool = True, timeout: float | None = None,
               full_check: bool = False) -> sqlite3.Connection:
    """The store at `path` for writing (created if need be, migrated if older), waiting `timeout` s
    (default BUSY_TIMEOUT_S) on a busy database; with write=False, `open_readonly`. Checked
    (`_check_intact`; whole with `full_check`, as a sweep's start does)."""
    if not write:
        return open_readonly(path)
    path = Path(path)
    if path.exists() and path.is_dir():
        raise StoreError(f"--db {path} is a directory; give a file path such as results.db")
    if not path.parent.exists():
        raise StoreError(f"--db {path}: folder {path.parent} does not exist")
    _not_sqlite(path)

    def prepare(con):
        version, cols = _recognise(con, path, full_check)
        con.execute("PRAGMA journal_mode=WAL")
        con.execute("PRAGMA synchronous=NORMAL")
        con.executescript(SCHEMA)
        if version < SCHEMA_VERSION or not {c for c, _ in ADDED_COLUMNS} <= cols:
            moved = _migrate(con, cols)
            if moved:
                print(f"gazelab: --db {path}: {moved} second cop{'y' if moved == 1 else 'ies'} of trials already stored "
                      f"(two sweeps ran at once, before schema {SCHEMA_VERSION}) moved to table {DUPLICATES_TABLE}; "
                      "kept, not counted", file=sys.stderr)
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
        cause = write_cause(path, e) if what == "for writing" else None
        raise StoreError(f"--db {path} cannot be opened {what}: {cause}" if cause else
                         f"--db {path} cannot be opened {what} ({e}){hint}") from None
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


class SweepRunning(StoreError):
    """Another process runs the same sweep on the same store."""


class SweepLock:
    """While held, no other process runs sweep `name` on the store at `path`: an open-file-description
    lock (Linux F_OFD_SETLK) on one byte of the store's file, far beyond its end and SQLite's own
    lock bytes, chosen by the sweep's name. The kernel drops it when this process ends, however it
    ends (SIGKILL included), so a killed sweep never leaves a claim behind; `--resume` takes over.
    A second sweep of the name is refused at once (SweepRunning), not queued: one sweep name, one
    grid, one process running it. Where OFD locks do not exist, nothing is locked (the UNIQUE index
    still stores each trial once).

    The descriptor it locks through stays open until the process ends (_FDS): closing any
    descriptor of a file drops every POSIX lock the process holds on it, SQLite's own included."""

    BASE = 1 << 62

    def __init__(self, path: str | Path, name: str):
        self.path, self.name, self.key = Path(path), name, None
        self.offset = self.BASE + int(hashlib.sha256(name.encode()).hexdigest()[:15], 16)

    def __enter__(self):
        cmd = getattr(fcntl, "F_OFD_SETLK", None)
        if cmd is None:
            return self
        st = os.stat(self.path)
        key = (st.st_dev, st.st_ino, self.name)
        if _HELD.get(key):                  # this process holds it already (the CLI, then the runner)
            _HELD[key] += 1
            self.key = key
            return self
        fd = _FDS.get(key[:2])
        if fd is None:
            fd = _FDS[key[:2]] = os.open(self.path, os.O_RDWR)
        try:
            fcntl.fcntl(fd, cmd, _flock(fcntl.F_WRLCK, self.offset))
        except OSError as e:
            if e.errno in (errno.EAGAIN, errno.EACCES):
                raise SweepRunning(f"sweep {self.name!r} is already running on {self.path} (another gazelab process "
                                   f"holds it); wait for it to end, then `--resume` runs what it left, or give "
                                   f"another --db") from None
            if e.errno not in (errno.EINVAL, errno.ENOLCK, errno.EOPNOTSUPP):
                raise StoreError(f"--db {self.path}: cannot lock sweep {self.name!r} ({e.strerror})") from None
            return self
        _HELD[key] = 1
        self.key = key
        return self

    def __exit__(self, *exc):
        key, self.key = self.key, None
        if key is not None and _HELD.get(key):
            _HELD[key] -= 1
            if _HELD[key] == 0:
                del _HELD[key]
                fcntl.fcntl(_FDS[key[:2]], fcntl.F_OFD_SETLK, _flock(fcntl.F_UNLCK, self.offset))
        return False


_HELD: dict[tuple, int] = {}             # (dev, inode, sweep) -> times this process holds its SweepLock
_FDS: dict[tuple, int] = {}              # (dev, inode) -> the descriptor its locks are taken through


def _flock(kind: int, offset: int) -> bytes:
    """A struct flock for one byte at `offset` (l_type, l_whence, l_start, l_len, l_pid; Linux x86-64/aarch64)."""
    import struct
    return struct.pack("hhqqi4x", kind, os.SEEK_SET, offset, 1, 0)


# `results query`: what a user's SQL may be. The connection is already read-only (mode=ro,
# query_only), which keeps the store as it is but not the file system: ATTACH opens (and creates) the
# file it names, VACUUM INTO writes one. So the statement must not start as another statement (its
# first word) and every action SQLite asks its authorizer about must be a read.
QUERY_WORDS = ("SELECT", "WITH", "VALUES", "EXPLAIN", "PRAGMA")
OTHER_WORDS = {"ALTER", "ANALYZE", "ATTACH", "BEGIN", "COMMIT", "CREATE", "DELETE", "DETACH", "DROP", "END", "INSERT",
               "REINDEX", "RELEASE", "REPLACE", "ROLLBACK", "SAVEPOINT", "UPDATE", "VACUUM"}   # SQLite's other statements
# PRAGMAs that only report (with an argument they name a table or an index); any other is refused
READ_PRAGMAS = {"table_info", "table_xinfo", "table_list", "index_list", "index_info", "index_xinfo",
                "foreign_key_list", "database_list", "collation_list", "function_list", "module_list", "pragma_list",
                "compile_options", "user_version", "schema_version", "application_id", "page_count", "page_size",
                "freelist_count", "encoding", "journal_mode", "quick_check", "integrity_check", "data_version"}
_COMMENT = re.compile(r"\s*(--[^\n]*(\n|$)|/\*.*?(\*/|$))", re.S)


class QueryRefused(StoreError):
    """A user's SQL that is not a read of the store."""


def first_word(sql: str) -> str:
    """The statement's first keyword, past white space and comments (upper case; '' if none)."""
    i = 0
    while True:
        m = _COMMENT.match(sql, i)
        if not m or m.end() == i:
            break
        i = m.end()
    m = re.match(r"\s*([A-Za-z]+)", sql[i:])
    return m.group(1).upper() if m else ""


def _authorize_read(action, arg1, arg2, dbname, source):
    if action in (sqlite3.SQLITE_SELECT, sqlite3.SQLITE_READ, sqlite3.SQLITE_RECURSIVE):
        return sqlite3.SQLITE_OK
    if action == sqlite3.SQLITE_FUNCTION:
        return sqlite3.SQLITE_DENY if (arg2 or "").lower() == "load_extension" else sqlite3.SQLITE_OK
    if action == sqlite3.SQLITE_PRAGMA and (arg1 or "").lower() in READ_PRAGMAS:
        names_a_thing = (arg1 or "").lower() in ("table_info", "table_xinfo", "index_list", "index_info",
                                                "index_xinfo", "foreign_key_list", "table_list", "quick_check",
                                                "integrity_check")
        return sqlite3.SQLITE_OK if arg2 is None or names_a_thing else sqlite3.SQLITE_DENY
    return sqlite3.SQLITE_DENY


def read_query(con: sqlite3.Connection, sql: str) -> sqlite3.Cursor:
    """Run a user's SQL on a read-only connection (open_readonly) if it only reads: its first word
    (past comments, and past EXPLAIN [QUERY PLAN]) none of SQLite's other statements (OTHER_WORDS),
    every action it takes allowed by `_authorize_read` (checked by SQLite while it prepares the
    statement, before anything runs). QueryRefused says what was refused."""
    word = first_word(sql)
    if word == "EXPLAIN":              # EXPLAIN [QUERY PLAN] of a query, not of anything else
        rest = re.sub(r"^(\s|--[^\n]*(\n|$)|/\*.*?(\*/|$))*explain(\s+query\s+plan)?", "", sql, flags=re.I | re.S)
        word = first_word(rest) if first_word(rest) not in QUERY_WORDS[:3] else word
    if word in OTHER_WORDS:              # any other first word is not SQL: SQLite's syntax error says so
        raise QueryRefused(f"results query is read-only: {word or 'an empty statement'} is refused; give a "
                           f"{', '.join(QUERY_WORDS[:-1])} or {QUERY_WORDS[-1]} statement (the store is changed only "
                           "by trials and sweeps)")
    con.set_authorizer(_authorize_read)
    try:
        return con.execute(sql)
    except sqlite3.DatabaseError as e:
        if "not authorized" in str(e) or "readonly" in str(e) or "query_only" in str(e) or "read-only" in str(e):
            raise QueryRefused(f"results query is read-only: {e} (only reads of the store are allowed)") from None
        raise


def check_writable(path: str | Path):
    """Fail early (before a trial runs) if the store cannot be opened for writing."""
    con = open_store(path)
    try:
        con.execute("BEGIN IMMEDIATE")
        con.execute("ROLLBACK")
    except sqlite3.Error as e:
        raise StoreError(f"--db {path} is not writable: {write_cause(path, e) or e}") from None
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
                retries: int | None = None, pause_s: float | None = None, snapshots=()):
    """Write one trial in one transaction, with its `snapshots` ((seq, t, blob) rows of
    orchestrator/results/snapshots.py) if any; a locked database is retried `retries` (RETRIES) times,
    `pause_s` (RETRY_PAUSE_S) apart, after the connection's busy timeout. Raises StoreError naming
    the trial if it still cannot be written (and why: `write_cause`), DuplicateTrial if its sweep
    already holds the same configuration and seed (the UNIQUE index; nothing is written)."""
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
                if snapshots:
                    con.executemany("INSERT INTO snapshots (trial_id, seq, t, data) VALUES (?,?,?,?)",
                                    [(summary["trial_id"], int(s), float(t), bytes(b)) for s, t, b in snapshots])
            return
        except sqlite3.IntegrityError as e:
            if "trials.sweep, trials.config_hash" in str(e) or "trials_one_per_trial" in str(e):
                raise DuplicateTrial(f"trial {summary['trial_id']} not stored: sweep {row[1]!r} already holds "
                                     f"its configuration and seed (config_hash {row[20]})") from None
            raise StoreError(f"trial {summary['trial_id']} could not be stored ({e})") from None
        except sqlite3.OperationalError as e:
            if attempt == retries or "locked" not in str(e) and "busy" not in str(e):
                raise StoreError(f"trial {summary['trial_id']} could not be stored: "
                                 f"{write_cause(_db_file(con), e) or e}") from None
            time.sleep(pause_s)
        except sqlite3.Error as e:
            raise StoreError(f"trial {summary['trial_id']} could not be stored: {write_cause(_db_file(con), e) or e}") from None


def _db_file(con: sqlite3.Connection) -> str:
    try:
        return con.execute("PRAGMA database_list").fetchone()[2] or ""
    except sqlite3.Error:
        return ""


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


def trial_snapshots(con: sqlite3.Connection, trial_id: str) -> list[tuple[int, float, bytes]]:
    """A trial's stored snapshots (seq, t, blob) in order; [] for a trial or a store without them."""
    if not con.execute("SELECT 1 FROM sqlite_master WHERE type='table' AND name='snapshots'").fetchone():
        return []                       # a store from before schema 5, opened read-only
    return con.execute("SELECT seq, t, data FROM snapshots WHERE trial_id=? ORDER BY seq", (trial_id,)).fetchall()


def trial_events(con: sqlite3.Connection, trial_id: str) -> list[dict]:
    rows = con.execute("SELECT seq, t, source, kind, data FROM events WHERE trial_id=? ORDER BY seq", (trial_id,))
    return [{"seq": s, "t": t, "source": src, "kind": k, "data": json.loads(d)} for s, t, src, k, d in rows]
