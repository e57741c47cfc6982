"""Results over Zenoh: answer queries on gazelab/@results/** from the results store (read-only).

`answer(con, key)` is the pure part: a key (protocol/keys.py) -> a `results` message (PROTOCOL.md),
an error reply for a key it cannot answer, never an exception. `serve` declares the queryable on
a router and answers on this thread (SQLite connections stay on the thread that opened them);
`fetch` asks one key and returns the decoded reply. Both log in as the orchestrator
(docs/security.md: only its login may declare or query these keys).
"""
from __future__ import annotations

import json
import queue
import signal
import sqlite3
import statistics
import time

from orchestrator.results.store import open_readonly
from protocol import keys
from protocol.codec import DecodeError, encode, receive
from protocol.messages import InvalidMessage, make
from services.runtime.bus import zenoh_config

OWN = ("sweep", "experiment", "seed", "strategy")      # a trial's identity in its sweep, not a setting varied


def _reply(key: str, result: dict | None = None, error: str | None = None) -> dict:
    return make("results", key=key, ok=error is None, result=result, error=error)


def _trial(con, tid: str):
    row = con.execute("SELECT summary FROM trials WHERE trial_id=?", (tid,)).fetchone()
    if row is None:
        return None, f"no trial {tid!r} in the store"
    return {"trial_id": tid, "summary": json.loads(row[0]) if row[0] else None}, None


def _sweep_rows(con, name: str) -> list[tuple]:
    return con.execute("SELECT trial_id, experiment, strategy, config, status, objects_placed FROM trials "
                       "WHERE sweep=? ORDER BY created, trial_id", (name,)).fetchall()


def _settings(config: dict) -> dict:
    return {k: v for k, v in config.items() if k not in OWN}


def _label(v) -> str:
    if isinstance(v, list) and len(v) == 2:
        return f"{v[0]:g}x{v[1]:g}"                      # a FoV, as the sweep labels it
    return f"{v:g}" if isinstance(v, float) else str(v)


def _summary(rows: list[tuple]) -> list[dict]:
    """Per experiment, strategy and value (the settings varied within the experiment): n, mean placed.
    Only completed trials with a count are averaged; `n` counts them, `trials` all stored."""
    by_exp: dict[str, list[tuple]] = {}
    for r in rows:
        by_exp.setdefault(r[1], []).append(r)
    out = []
    for exp, rs in sorted(by_exp.items()):
        configs = [_settings(json.loads(r[3])) for r in rs]
        varied = sorted(k for k in set().union(*configs) if len({json.dumps(c.get(k)) for c in configs}) > 1)
        groups: dict[tuple[str, str], list] = {}
        for r, c in zip(rs, configs):
            value = ", ".join(_label(c.get(k)) if len(varied) == 1 else f"{k}={_label(c.get(k))}" for k in varied) or "-"
            groups.setdefault((r[2], value), []).append(r)
        for (strategy, value), g in sorted(groups.items()):
            placed = [r[5] for r in g if r[4] == "completed" and r[5] is not None]
            out.append({"experiment": exp, "strategy": strategy, "value": value, "trials": len(g), "n": len(placed),
                        "mean_placed": statistics.fmean(placed) if placed else None})
    return out


def answer(con: sqlite3.Connection, key: str) -> dict:
    """The `results` message answering `key`; an error reply (ok false) if it cannot be answered."""
    key = str(key)
    try:
        what, name = keys.parse_results_key(key)
    except ValueError as e:
        return _reply(key, error=str(e))
    try:
        if what == "trial":
            result, error = _trial(con, name)
            return _reply(key, result, error)
        rows = _sweep_rows(con, name)
        if not rows:
            return _reply(key, error=f"no sweep {name!r} in the store")
        if what == "sweep":
            trials = [{"trial_id": r[0], "experiment": r[1], "strategy": r[2], "settings": _settings(json.loads(r[3])),
                       "status": r[4], "placed": r[5]} for r in rows]
            return _reply(key, {"sweep": name, "trials": trials})
        return _reply(key, {"sweep": name, "groups": _summary(rows)})
    except (sqlite3.Error, ValueError, TypeError) as e:      # a store being written, or a row it cannot read
        return _reply(key, error=f"the store could not answer: {e}")


def serve(db: str, connect: str, auth=None, seconds: float | None = None) -> int:
    """Answer gazelab/@results/** until SIGTERM/SIGINT/SIGHUP (or `seconds`)."""
    import zenoh

    con = open_readonly(db)                      # StoreError (exit 2) before joining the router
    asked: "queue.Queue" = queue.Queue()
    stop = {"flag": False}

    def on_signal(signum, frame):
        stop["flag"] = True
    for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
        signal.signal(sig, on_signal)
    conf = zenoh_config(connect=connect, auth=auth, mode="client" if auth else "peer")
    t0 = time.monotonic()
    with zenoh.open(conf) as session:
        qbl = session.declare_queryable(keys.results_all(), asked.put)   # answered below, on this thread
        print(f"gazelab results: serving {keys.results_all()} from {db}", flush=True)
        while not stop["flag"] and (seconds is None or time.monotonic() - t0 < seconds):
            try:
                q = asked.get(timeout=0.2)
            except queue.Empty:
                continue
            try:
                q.reply(str(q.key_expr), encode(answer(con, str(q.key_expr))))
            except Exception:  # noqa: BLE001 - a querier gone or a reply refused: the next query still gets one
                pass
            finally:
                q.drop()
        qbl.undeclare()
    con.close()
    return 0


def fetch(key: str, connect: str, auth=None, timeout: float = 5.0) -> dict:
    """The decoded `results` reply to `key`; TimeoutError if none came (no server, or not allowed)."""
    import zenoh

    conf = zenoh_config(connect=connect, auth=auth, mode="client" if auth else "peer")
    conf.insert_json5("connect/timeout_ms", "5000")           # a router that is not there is an error, not a wait
    with zenoh.open(conf) as session:
        for reply in session.get(key, timeout=timeout):
            if reply.ok is not None:
                try:
                    return receive(reply.ok.payload.to_bytes(), "results")
                except (DecodeError, InvalidMessage) as e:
                    raise ValueError(f"a malformed reply on {reply.ok.key_expr}: {e}") from None
    raise TimeoutError(f"no reply on {key} within {timeout:g} s (no results server on the router, "
                       f"or this login may not query it: docs/security.md)")

