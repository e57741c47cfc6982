"""The trials a report or an analysis reads (`gazelab report`, `gazelab analyze`: orchestrator/cli/report.py):
a results store opened read-only, its trials selected, their event logs and Johansson rows loaded,
the mechanism figures per strategy (orchestrator.report.analyze).

The store is opened with SQLite's URI mode=ro, so neither verb can change it, and both work
while a sweep is writing (WAL). Bad input (missing store, unknown sweep, bad --where SQL, an
empty selection, an unwritable --out) raises SelectionError: one line, exit 2.
"""
from __future__ import annotations

import json
import sqlite3
from pathlib import Path

import pandas as pd

from orchestrator.results.store import StoreError, open_readonly


class SelectionError(StoreError):
    """The store or the selection of trials cannot be read as asked; one line for the user."""

TRIAL_COLUMNS = ("trial_id", "sweep", "experiment", "task", "strategy", "threshold_cm", "noise", "fov_h", "fov_v", "seed",
                 "duration_s", "status", "objects_placed", "error", "config", "created", "interference")


def connect_ro(path: str) -> sqlite3.Connection:
    p = Path(path)
    if not p.exists():
        raise SelectionError(f"--db {path} does not exist; run a sweep first (gazelab sweep quick --db {path})")
    if p.is_dir():
        raise SelectionError(f"--db {path} is a directory; give the results store's file")
    con = open_readonly(p)                  # recognised and checked (a damaged store: one line, exit 2)
    try:
        con.execute("SELECT count(*) FROM trials").fetchone()
    except sqlite3.Error as e:
        con.close()
        raise SelectionError(f"--db {path} is not a readable gazelab results store ({e})") from None
    return con


def select_trials(con: sqlite3.Connection, sweep: str | None = None, where: str | None = None) -> pd.DataFrame:
    """The stored trials (any status) of `sweep` matching the SQL condition `where` on table trials."""
    have = {r[1] for r in con.execute("PRAGMA table_info(trials)")}
    cols = ", ".join(c if c in have else f"'' AS {c}" for c in TRIAL_COLUMNS)
    sql, args = f"SELECT {cols} FROM trials WHERE 1", []
    if sweep is not None:
        sweeps = [r[0] for r in con.execute("SELECT DISTINCT sweep FROM trials ORDER BY sweep")]
        if sweep not in sweeps:
            raise SelectionError(f"no sweep {sweep!r} in the store; stored sweeps: "
                             f"{', '.join(repr(s) for s in sweeps) or 'none'}")
        sql += " AND sweep = ?"
        args.append(sweep)
    if where:
        sql += f" AND ({where})"
    try:
        rows = con.execute(sql + " ORDER BY created, trial_id", args).fetchall()
    except sqlite3.Error as e:
        raise SelectionError(f"bad --where {where!r}: {e}") from None
    if not rows:
        what = [f"sweep {sweep!r}"] if sweep is not None else []
        what += [f"--where {where!r}"] if where else []
        raise SelectionError(f"no trials match {' and '.join(what) or 'in the store'}")
    return pd.DataFrame(rows, columns=list(TRIAL_COLUMNS))


def load_events(con: sqlite3.Connection, trial_ids) -> dict[str, list[dict]]:
    """trial id -> its event records in seq order."""
    out: dict[str, list[dict]] = {t: [] for t in trial_ids}
    ids = list(out)
    for i in range(0, len(ids), 500):
        chunk = ids[i:i + 500]
        rows = con.execute(f"SELECT trial_id, seq, t, source, kind, data FROM events WHERE trial_id IN "
                           f"({','.join('?' * len(chunk))}) ORDER BY trial_id, seq", chunk)
        for tid, seq, t, src, kind, data in rows:
            out[tid].append({"seq": seq, "t": t, "source": src, "kind": kind, "data": json.loads(data)})
    return out


JOHANSSON_COLUMNS = ("sequence", "sequence_raw", "distance", "distance_raw", "fixations", "duration_s", "completed",
                     "phases", "fixation_log")


def load_johansson(con: sqlite3.Connection, trials: pd.DataFrame):
    """The Johansson measures of the selected Johansson trials (orchestrator.report.johansson.frame),
    NULL measures where the store has no `johansson` table or row."""
    from orchestrator.report import johansson as jr

    t = jr.of_task(trials)[["trial_id", "strategy", "seed", "status", "duration_s", "error", "threshold_cm",
                                        "noise", "fov_h", "fov_v"]]
    t = t.rename(columns={"duration_s": "limit_s"}).reset_index(drop=True)
    have = {r[1] for r in con.execute("PRAGMA table_info(johansson)")}
    rows = []
    if have:
        cols = [c for c in JOHANSSON_COLUMNS if c in have]
        ids = list(t.trial_id)
        for i in range(0, len(ids), 500):
            chunk = ids[i:i + 500]
            rows += con.execute(f"SELECT trial_id, {', '.join(cols)} FROM johansson WHERE trial_id IN "
                                f"({','.join('?' * len(chunk))})", chunk).fetchall()
        m = pd.DataFrame(rows, columns=["trial_id", *cols])
    else:
        m = pd.DataFrame(columns=["trial_id"])
    for c in JOHANSSON_COLUMNS:
        if c not in m:
            m[c] = None
    return jr.Johansson(jr.frame(t.merge(m, on="trial_id", how="left")))


def mechanisms(con, trials: pd.DataFrame, events: dict | None = None) -> dict[str, dict]:
    """analyze's figures per strategy for the completed trials of `trials` (`events`: their
    load_events, if loaded already)."""
    from orchestrator.report import analyze
    from orchestrator.report.document import strategy_order

    done = trials[trials.status == "completed"]
    events = load_events(con, done.trial_id) if events is None else events
    forget = [json.loads(c).get("forget_after_s") for c in done.config]
    figs = analyze.by_strategy((s, events[t], f) for s, t, f in zip(done.strategy, done.trial_id, forget))
    return {s: figs[s] for s in strategy_order(figs)}


def calibrations(trials: pd.DataFrame, events: dict, label=None) -> tuple[dict, dict]:
    """orchestrator.report.calibration of the completed trials: (condition -> strategy -> reliability,
    condition -> the causes table); `label(row)` names a trial's condition (default:
    calibration.condition_label). The world's threshold and controller noise come from the trial's
    robot description (robots/gazebot.toml: the hand's threshold_floor and controller_sd)."""
    from orchestrator.report import calibration
    from orchestrator.report.document import strategy_order
    from robots.description import robot_named

    done = trials[trials.status == "completed"]
    label = label or (lambda r: calibration.condition_label(r.task, r.threshold_cm, r.noise, r.fov_h, r.fov_v))
    groups: dict = {}
    items: dict = {}
    for r in done.itertuples():
        ds = calibration.decisions(events[r.trial_id])
        c = label(r)
        groups.setdefault(c, {}).setdefault(r.strategy, []).extend(ds)
        try:
            hand = robot_named(json.loads(r.config).get("robot") or "").hand
            th, sd = max(r.threshold_cm / 100, hand.threshold_floor), hand.controller_sd
        except Exception:           # a robot this process does not know: no controller model
            th, sd = r.threshold_cm / 100, None
        items.setdefault(c, []).extend((d, th, sd) for d in ds)
    rel = {c: {s: calibration.of_decisions(g[s]) for s in strategy_order(g)} for c, g in groups.items()}
    return rel, {c: calibration.causes(v) for c, v in items.items()}
