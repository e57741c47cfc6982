"""Export of the results store for pandas and R users: trials (and their event logs) as CSV or Parquet.

Reads through the read-only connection (store.open_readonly), so it works while a sweep writes
and sees every trial committed when it starts. Columns are the store's own: every column of
`trials` (config and summary as JSON text), and of `events` (data as JSON text).
"""
from __future__ import annotations

import csv
import sqlite3
from pathlib import Path

FORMATS = ("csv", "parquet")


def events_path(out: Path) -> Path:
    """Where the events go beside the trials file: results.csv -> results.events.csv."""
    return out.with_name(f"{out.stem}.events{out.suffix}")


def _select(con: sqlite3.Connection, table: str, sweep: str | None):
    if table == "trials":
        sql, args = "SELECT * FROM trials", ()
        if sweep is not None:
            sql, args = sql + " WHERE sweep=?", (sweep,)
        return con.execute(sql + " ORDER BY created, trial_id", args)
    sql, args = "SELECT e.* FROM events e", ()
    if sweep is not None:
        sql, args = sql + " JOIN trials t ON t.trial_id = e.trial_id WHERE t.sweep=?", (sweep,)
    return con.execute(sql + " ORDER BY e.trial_id, e.seq", args)


def _write(cur: sqlite3.Cursor, fmt: str, out: Path) -> int:
    cols = [d[0] for d in cur.description]
    if fmt == "csv":
        n = 0
        with out.open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(cols)
            for row in cur:
                w.writerow(row)
                n += 1
        return n
    import pandas as pd
    df = pd.DataFrame.from_records(cur.fetchall(), columns=cols)
    df.to_parquet(out, index=False)
    return len(df)


def export(con: sqlite3.Connection, fmt: str, out: str | Path, events: bool = False,
           sweep: str | None = None) -> list[tuple[Path, int]]:
    """Write the trials (and with `events` the event log) to `out`; (path, rows) of each file written."""
    if fmt not in FORMATS:
        raise ValueError(f"unknown format {fmt!r}; choose one of: {', '.join(FORMATS)}")
    out = Path(out)
    written = []
    # one read transaction: the trials and the events are the same snapshot while a sweep writes
    con.execute("BEGIN")
    try:
        written.append((out, _write(_select(con, "trials", sweep), fmt, out)))
        if events:
            ev = events_path(out)
            written.append((ev, _write(_select(con, "events", sweep), fmt, ev)))
    finally:
        con.execute("ROLLBACK")
    return written
