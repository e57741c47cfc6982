"""`gazelab results list|show|query|export|serve|fetch`: the results store, read-only, here or over a router."""
from __future__ import annotations

import json
import os
import sys
from pathlib import Path

from orchestrator.cli.args import DEFAULT_SECRETS, endpoint, fmt, ranged
from protocol.errors import ConfigError


def register(sub) -> None:
    rs = sub.add_parser("results", formatter_class=fmt, help="query or export the results store",
                        description="List, show, query (read-only SQL) or export (CSV/Parquet) stored trials. The "
                                    "store is opened read-only, so this is safe while a sweep writes.")
    rs.add_argument("action", choices=("list", "show", "query", "export", "serve", "fetch"),
                    help="list | show ID | query SQL | export | serve (answer gazelab/@results/** on a router) | fetch KEY")
    rs.add_argument("arg", nargs="?", default=None, help="trial id (show), SQL (query) or a gazelab/@results/ key (fetch)")
    rs.add_argument("--connect", type=endpoint, default="tcp/127.0.0.1:7447", help="serve/fetch: router endpoint")
    rs.add_argument("--secrets", default=DEFAULT_SECRETS, help="serve/fetch: folder of the router's secrets; logs in "
                    "with orchestrator.cred, the one login allowed these keys (docs/security.md)")
    rs.add_argument("--insecure", action="store_true", help="serve/fetch: a router that asks no credentials")
    rs.add_argument("--timeout", type=ranged(float, 0.1, 600), default=5.0, help="fetch: seconds to wait for the reply")
    rs.add_argument("--db", default="results.db", help="SQLite results store")
    rs.add_argument("--format", choices=("csv", "parquet"), default="csv", help="export: file format")
    rs.add_argument("--events", action="store_true", help="export: also the event logs, to OUT's stem + .events")
    rs.add_argument("--out", default=None, help="export: the trials file (e.g. trials.csv)")
    rs.add_argument("--sweep", default=None, help="list/export: only this sweep's trials")
    rs.set_defaults(run=cmd_results)


def _results_over_zenoh(args) -> int:
    """`results serve`: answer gazelab/@results/** from --db; `results fetch KEY`: print the JSON reply
    (exit 1 if it is an error reply, or none came)."""
    from orchestrator.results import server as results_server
    from orchestrator.run.security import client_auth
    from protocol import keys

    if args.action == "fetch" and not (args.arg or "").startswith(keys.RESULTS + "/"):
        raise ConfigError(f"results fetch needs a key under {keys.RESULTS}/, e.g. {keys.results_trial('ID')}")
    auth = None if args.insecure else client_auth(os.path.expanduser(args.secrets), "orchestrator")
    if args.action == "serve":
        return results_server.serve(args.db, args.connect, auth=auth)
    try:
        reply = results_server.fetch(args.arg, args.connect, auth=auth, timeout=args.timeout)
    except (TimeoutError, ValueError) as e:
        print(f"gazelab results fetch: {e}", file=sys.stderr)
        return 1
    print(json.dumps(reply, indent=2, sort_keys=True))
    return 0 if reply["ok"] else 1


def cmd_results(args) -> int:
    from orchestrator.results.store import open_readonly, reading

    if args.action in ("serve", "fetch"):
        return _results_over_zenoh(args)
    if args.action == "export":
        if not args.out:
            raise ConfigError("results export needs --out FILE (e.g. --out trials.csv)")
        out = Path(args.out)
        if not out.parent.is_dir() or out.is_dir():
            raise ConfigError(f"--out {out}: give a file in an existing folder")
    con = open_readonly(args.db)                 # StoreError: missing, foreign or newer file -> exit 2
    try:
        with reading(args.db):                   # a damaged page met while reading: one line, exit 2
            _act(args, con)
    finally:
        con.close()
    return 0


def _act(args, con) -> None:
    import sqlite3

    from orchestrator.results.store import read_query

    if args.action == "list":
        where, params = ("WHERE sweep=?", (args.sweep,)) if args.sweep else ("", ())
        have = {r[1] for r in con.execute("PRAGMA table_info(trials)")}      # a store from before v4 has none
        interference = "interference" if "interference" in have else "NULL"
        rows = con.execute("SELECT trial_id, sweep, strategy, threshold_cm, noise, fov_h, fov_v, seed, status,"
                           f" objects_placed, fixations, {interference} FROM trials {where} ORDER BY created, trial_id",
                           params).fetchall()
        print(f"{'trial':<15}{'sweep':<22}{'strategy':<12}{'thr':>5}{'noise':>6}{'fov':>8}{'seed':>6}"
              f"{'status':>11}{'placed':>7}{'fix':>5}  interfered")
        for r in rows:
            print(f"{r[0]:<15}{r[1] or '-':<22}{r[2]:<12}{r[3]:>5g}{r[4]:>6g}{f'{r[5]:g}x{r[6]:g}':>8}{r[7]:>6}"
                  f"{r[8]:>11}{'' if r[9] is None else r[9]:>7}{'' if r[10] is None else r[10]:>5}"
                  f"  {'yes: ' + r[11][:120] if r[11] else '-'}")
    elif args.action == "show":
        if not args.arg:
            raise ConfigError("results show needs a trial id (see gazelab results list)")
        row = con.execute("SELECT summary FROM trials WHERE trial_id=?", (args.arg,)).fetchone()
        if row is None:
            raise ConfigError(f"no trial {args.arg!r} in {args.db}")
        print(json.dumps(json.loads(row[0]), indent=2, sort_keys=True))
        n = con.execute("SELECT kind, count(*) FROM events WHERE trial_id=? GROUP BY kind", (args.arg,)).fetchall()
        print("events: " + ", ".join(f"{k} {c}" for k, c in n))
        try:                                     # a Johansson trial's measures (a store from before has no table)
            cur = con.execute("SELECT * FROM johansson WHERE trial_id=?", (args.arg,))
            j = cur.fetchone()
        except sqlite3.OperationalError:
            j = None
        if j is not None:
            j = dict(zip([c[0] for c in cur.description], j))
            j.update(phases=json.loads(j["phases"]), fixation_log=json.loads(j["fixation_log"]))
            print("johansson: " + json.dumps(j, sort_keys=True))
    elif args.action == "export":
        from orchestrator.results.export import export
        try:
            written = export(con, args.format, args.out, events=args.events, sweep=args.sweep)
        except ImportError as e:
            raise ConfigError(f"--format parquet needs pandas and pyarrow ({e}); pip install pandas pyarrow") from None
        except OSError as e:           # /proc/self/x.csv, a read-only folder, a full disk: one line, exit 2
            where = e.filename or args.out
            raise ConfigError(f"--out {args.out}: cannot write {where} ({e.strerror or e}); give a file in a "
                              "writable folder") from None
        for path, n in written:
            print(f"wrote {path} ({n} rows)")
    else:
        if not args.arg:
            raise ConfigError("results query needs SQL, e.g. \"SELECT strategy, avg(objects_placed) FROM trials GROUP BY strategy\"")
        try:
            cur = read_query(con, args.arg)      # QueryRefused (exit 2): not a read, or it would write a file
        except sqlite3.Error as e:
            raise ConfigError(f"SQL error: {e}") from None
        cols = [d[0] for d in cur.description or []]
        print("\t".join(cols))
        for r in cur.fetchall():
            print("\t".join("" if v is None else str(v) for v in r))

