"""The verbs of the CLI: each parses nothing itself, validates at the edge, then does the work."""
from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

from protocol.config import ConfigError, TrialConfig, parse_fov


def _config(args, **over) -> TrialConfig:
    return TrialConfig(task=args.task, strategy=args.strategy, threshold_cm=args.threshold, noise=args.noise,
                       fov=parse_fov(args.fov), seed=args.seed, duration_s=args.duration,
                       range_mode=getattr(args, "range_mode", "support_plane"), **over)


NOT_STORED = 3      # exit status: the trial ran to its end but its row could not be written


def cmd_trial(args) -> int:
    from orchestrator.store import StoreError, check_writable, open_store, store_trial
    from orchestrator.trial import run_trial

    config = _config(args)                     # ConfigError -> exit 2, nothing stored
    check_writable(args.db)                    # StoreError -> exit 2 before any work
    res = run_trial(config, args.transport)
    s = res.summary
    try:
        con = open_store(args.db)
        try:
            store_trial(con, config.to_dict(), res.summary, res.events, res.transport)
        finally:
            con.close()
    except StoreError as e:
        # the trial is not lost: its summary goes to stdout, the error names it
        print(json.dumps(s, sort_keys=True, default=str))
        print(f"gazelab trial: trial {s['trial_id']} ran ({s['status']}) but is NOT stored in {args.db}: {e}",
              file=sys.stderr)
        return NOT_STORED
    if args.json:
        print(json.dumps(s, sort_keys=True, allow_nan=False))
    else:
        print(f"trial {s['trial_id']}  {s['task']}  strategy={s['strategy']}  seed={s['seed']}  "
              f"threshold={s['threshold_cm']} cm  noise={s['noise']}  fov={s['fov']}  [{res.transport}]")
        if s["status"] != "completed":
            print(f"  {s['status']}: {s['error']}")
        else:
            print(f"  objects placed {s['objects_placed']} in {s['sim_time_s']:.0f} s simulated "
                  f"({s['wall_s']:.2f} s wall), fixations {s['fixations']}")
            for arm in ("left", "right"):
                print(f"  {arm} arm: {s['actions'][arm]} actions, {s['failures'][arm]} failed")
        if s.get("rejected"):
            print("  rejected messages: " + ", ".join(f"{k} {v}" for k, v in s["rejected"].items()))
        print(f"  stored in {args.db}")
    return 0 if s["status"] == "completed" else 1


def _run_one(cfg_dict):
    from orchestrator.trial import run_local
    res = run_local(TrialConfig.from_dict(cfg_dict))
    return cfg_dict, res.summary, res.events


def cmd_sweep(args) -> int:
    from concurrent.futures import ProcessPoolExecutor, as_completed

    from tqdm import tqdm

    from orchestrator.store import check_writable, open_store, store_trial
    from protocol.config import STRATEGIES

    if args.name != "quick":
        raise ConfigError(f"unknown sweep {args.name!r}; available: quick")
    if args.trials < 1 or args.workers < 1 or args.duration <= 0:
        raise ConfigError("--trials and --workers must be >= 1 and --duration > 0")
    check_writable(args.db)
    sweep_id = f"quick-{time.strftime('%Y%m%d-%H%M%S')}"
    configs = [TrialConfig(strategy=s, seed=seed, duration_s=args.duration, sweep=sweep_id).to_dict()
               for s in STRATEGIES for seed in range(1, args.trials + 1)]
    con = open_store(args.db)
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        futs = [pool.submit(_run_one, c) for c in configs]
        for f in tqdm(as_completed(futs), total=len(futs), desc=f"sweep {args.name}", unit="trial", file=sys.stderr):
            cfg, summary, events = f.result()
            store_trial(con, cfg, summary, events, "local")      # each trial committed as it ends
    rows = con.execute(
        "SELECT strategy, count(*), avg(objects_placed), min(objects_placed), max(objects_placed), avg(fixations)"
        " FROM trials WHERE sweep=? AND status='completed' GROUP BY strategy ORDER BY avg(objects_placed) DESC",
        (sweep_id,)).fetchall()
    con.close()
    print(f"\nsweep {sweep_id}: {args.trials} trial(s) of {args.duration:g} s per strategy, threshold 1.0 cm, "
          f"noise 1.0, FoV 60x40 (stored in {args.db})")
    print(f"{'strategy':<12}{'trials':>7}{'placed (mean)':>15}{'min':>6}{'max':>6}{'fixations':>11}")
    for s, n, mean, lo, hi, fx in rows:
        print(f"{s:<12}{n:>7}{mean:>15.2f}{lo:>6}{hi:>6}{fx:>11.1f}")
    return 0


def cmd_learn(args) -> int:
    from tqdm import tqdm

    from robots.description import load_robot

    if args.episodes is not None and not 1 <= args.episodes <= 10 ** 7:
        raise ConfigError(f"--episodes must be in [1, 10^7], got {args.episodes}")
    if args.what == "qtable" and args.task != "pickplace":
        raise ConfigError(f"unknown task {args.task!r}; choose one of: pickplace")
    if args.out is not None:                  # checked before the learning runs, not after
        out = Path(args.out)
        if out.is_dir():
            raise ConfigError(f"--out {out} is a directory; give a file name")
        if not out.parent.is_dir():
            raise ConfigError(f"--out {out}: folder {out.parent} does not exist")
        if not os.access(out.parent, os.W_OK):
            raise ConfigError(f"--out {out}: folder {out.parent} is not writable")
    robot = load_robot()
    bar = None

    def progress(done, total):
        nonlocal bar
        if bar is None:
            bar = tqdm(total=total, desc=f"learn {args.what}", file=sys.stderr)
        bar.n = done
        bar.refresh()

    t0 = time.perf_counter()
    if args.what == "om":
        from services.perception.learn import learn_om
        from services.perception.observation_model import shipped_path
        from services.perception.triangulation import PerceptionParams
        om = learn_om(robot, PerceptionParams(range_mode=args.range_mode), seed=args.seed, progress=progress)
        out = Path(args.out or shipped_path(args.range_mode).name)
        om.save(out)
        what = f"observation model: {om.n_bins} densities"
    else:
        if args.task != "pickplace":
            raise ConfigError(f"unknown task {args.task!r}; choose one of: pickplace")
        from services.arm.qlearning import learn_qtable
        kw = {} if args.episodes is None else {"episodes": args.episodes}
        if args.episodes is not None and args.episodes < 1:
            raise ConfigError("--episodes must be >= 1")
        q = learn_qtable(robot, seed=args.seed, progress=progress, **kw)
        out = Path(args.out or f"qtable-{args.task}-v1.json")
        q.save(out)
        what = f"Q-table: {q.q.shape[0]} states x {q.q.shape[1]} actions"
    if bar is not None:
        bar.close()
    print(f"wrote {out} ({what}) in {time.perf_counter() - t0:.1f} s")
    return 0


def cmd_results(args) -> int:
    import sqlite3

    from orchestrator.store import open_store

    con = open_store(args.db, write=False)     # a missing, foreign or non-SQLite file: StoreError, exit 2
    try:
        if args.action == "list":
            rows = con.execute("SELECT trial_id, sweep, strategy, threshold_cm, noise, fov_h, fov_v, seed, status,"
                               " objects_placed, fixations FROM trials ORDER BY created, trial_id").fetchall()
            print(f"{'trial':<15}{'sweep':<22}{'strategy':<12}{'thr':>5}{'noise':>6}{'fov':>8}{'seed':>6}"
                  f"{'status':>11}{'placed':>7}{'fix':>5}")
            for r in rows:
                print(f"{r[0]:<15}{r[1] or '-':<22}{r[2]:<12}{r[3]:>5g}{r[4]:>6g}{f'{r[5]:g}x{r[6]:g}':>8}{r[7]:>6}"
                      f"{r[8]:>11}{'' if r[9] is None else r[9]:>7}{'' if r[10] is None else r[10]:>5}")
        elif args.action == "show":
            if not args.arg:
                raise ConfigError("results show needs a trial id (see gazelab results list)")
            row = con.execute("SELECT summary FROM trials WHERE trial_id=?", (args.arg,)).fetchone()
            if row is None:
                raise ConfigError(f"no trial {args.arg!r} in {args.db}")
            print(json.dumps(json.loads(row[0]), indent=2, sort_keys=True))
            n = con.execute("SELECT kind, count(*) FROM events WHERE trial_id=? GROUP BY kind", (args.arg,)).fetchall()
            print("events: " + ", ".join(f"{k} {c}" for k, c in n))
        else:
            if not args.arg:
                raise ConfigError("results query needs SQL, e.g. \"SELECT strategy, avg(objects_placed) FROM trials GROUP BY strategy\"")
            try:
                cur = con.execute(args.arg)
            except sqlite3.Error as e:
                raise ConfigError(f"SQL error: {e}") from None
            cols = [d[0] for d in cur.description or []]
            print("\t".join(cols))
            for r in cur.fetchall():
                print("\t".join("" if v is None else str(v) for v in r))
    finally:
        con.close()
    return 0
