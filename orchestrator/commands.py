"""The verbs of the CLI: each parses nothing itself, validates at the edge, then does the work."""
from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

from protocol.config import ConfigError, TrialConfig, parse_fov


def parse_settings(items) -> dict:
    """`--set FIELD=VALUE` pairs as TrialConfig fields, each VALUE read as its field's type."""
    fields = TrialConfig.__dataclass_fields__
    out = {}
    for item in items or ():
        name, sep, value = str(item).partition("=")
        name = name.strip().replace("-", "_")
        if not sep or name not in fields:
            raise ConfigError(f"--set {item!r}: expected FIELD=VALUE with FIELD one of: "
                              f"{', '.join(sorted(f for f in fields if f not in ('fov', 'seed', 'strategy', 'task')))}")
        kind = type(fields[name].default)
        try:
            out[name] = value if kind is str else (kind(float(value)) if kind is int else kind(value))
        except ValueError:
            raise ConfigError(f"--set {name}: {value!r} is not a valid {kind.__name__}") from None
    return out


def _config(args, **over) -> TrialConfig:
    kw = dict(task=args.task, strategy=args.strategy, threshold_cm=args.threshold, noise=args.noise,
              fov=parse_fov(args.fov), seed=args.seed, duration_s=args.duration,
              range_mode=getattr(args, "range_mode", "support_plane"),
              visual_search=getattr(args, "visual_search", "off"), frames=getattr(args, "frames", "detections"))
    for name in ("driver", "clock"):            # trial only: a sweep runs the default driver in sim time
        if getattr(args, name, None) is not None:
            kw[name] = getattr(args, name)
    return TrialConfig(**{**kw, **parse_settings(getattr(args, "set", None)), **over})


QTABLE_TASKS = ("pickplace", "johansson")    # the SMDPs `learn qtable` knows (services/arm/smdp.TASKS)
NOT_STORED = 3      # exit status: the trial ran to its end but its row could not be written


def cmd_trial(args) -> int:
    from orchestrator.store import StoreError, check_writable, open_store, store_trial
    from orchestrator.trial import run_trial

    config = _config(args)                     # ConfigError -> exit 2, nothing stored
    from orchestrator.trial import models_error
    if (why := models_error(config)) is not None:
        raise ConfigError(why)                 # a model made for another robot: exit 2, what to relearn
    if config.frames == "images" and args.transport == "local":
        from robots.sapien_sim.render import vulkan_problem
        if (problem := vulkan_problem()) is not None:
            raise ConfigError(f"--frames images: {problem}")     # exit 2, nothing run or stored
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
              f"threshold={s['threshold_cm']} cm  noise={s['noise']}  fov={s['fov']}  "
              f"visual search {s['visual_search']}  [{res.transport}]")
        if s["status"] != "completed":
            print(f"  {s['status']}: {s['error']}")
        elif s["task"] == "johansson":
            _print_johansson(args.db, s)
        else:
            print(f"  objects placed {s['objects_placed']} in {s['sim_time_s']:.0f} s "
                  f"{'of real time' if config.clock == 'wall' else 'simulated'} "
                  f"({s['wall_s']:.2f} s wall), fixations {s['fixations']}")
            for arm in ("left", "right"):
                print(f"  {arm} arm: {s['actions'][arm]} actions, {s['failures'][arm]} failed")
        if s.get("rejected"):
            print("  rejected messages: " + ", ".join(f"{k} {v}" for k, v in s["rejected"].items()))
        print(f"  stored in {args.db}")
    return 0 if s["status"] == "completed" else 1


def _print_johansson(db, s: dict):
    """A Johansson trial's measures as stored (Sec. 5.2; the `johansson` table)."""
    from orchestrator.store import open_readonly
    con = open_readonly(db)
    try:
        row = con.execute("SELECT sequence, sequence_raw, distance, distance_raw, fixations, duration_s, completed, "
                          "phases FROM johansson WHERE trial_id=?", (s["trial_id"],)).fetchone()
    finally:
        con.close()
    seq, raw, dist, dist_raw, fixations, duration, completed, phases = row
    done = "task done" if completed else f"task NOT done within the {s['sim_time_s']:.0f} s limit"
    print(f"  {done}: duration {duration:.1f} s simulated ({s['wall_s']:.2f} s wall), fixations {fixations}, "
          f"{s['actions']['right']} actions ({s['failures']['right']} failed)")
    print(f"  fixation sequence {seq or '-'}  (raw {raw or '-'})")
    print(f"  Levenshtein distance to the human gbotos: {dist} merged, {dist_raw} raw")
    for name, (t0, t1) in json.loads(phases).items():
        print(f"  phase {name:15s} {t0:7.2f} - {t1:7.2f} s")


def _resolve_sweep(name, args):
    from orchestrator.robustness import learn_missing_models
    from orchestrator.sweep import resolve

    # unset options are absent (argparse.SUPPRESS): the sweep's own defaults apply
    sweep = resolve(name, trials=getattr(args, "trials", None), duration_s=getattr(args, "duration", None),
                    seed_base=getattr(args, "seed_base", None))
    learn_missing_models(sweep.configs())      # a robot variant's models, into the model cache
    return sweep


def _report_sweep(sweep, args, out) -> int:
    """Print what a sweep did and its table; the exit status."""
    from orchestrator.runner import table
    from orchestrator.store import open_readonly

    con = open_readonly(args.db)
    lines = table(con, sweep)
    con.close()
    n = len(sweep.configs())
    print(f"sweep {sweep.name}: {n} trials ({sweep.trials} per strategy and value, {sweep.duration_s:g} s each, "
          f"seeds {sweep.seed_base}-{sweep.seed_base + sweep.trials - 1}); ran {out.ran} now"
          + (f" ({out.failed} failed, stored with their errors)" if out.failed else "")
          + (f"; {out.retried} attempt(s) lost to their workers and run again" if out.retried else "")
          + (f", {out.stored_before} stored before" if out.stored_before else "")
          + (f"; {out.sim_s / out.wall_s:.0f} simulated s per wall s" if out.ran and out.wall_s > 0 else "")
          + f"; stored in {args.db}")
    print("\n".join(lines))
    if out.interrupted:
        print(f"interrupted: every trial that ended is stored; `gazelab sweep {sweep.name} --resume` "
              "finishes the sweep", file=sys.stderr)
        return 130
    return 0


def _pool_args_check(args):
    workers = getattr(args, "workers", None)
    if workers is not None and workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {workers}")
    if getattr(args, "router", None) and getattr(args, "transport", "zenoh") != "zenoh":
        raise ConfigError("--router is for --transport zenoh (a pool of workers joined to that router)")
    if getattr(args, "insecure", False) and not getattr(args, "router", None):
        raise ConfigError("--insecure is for --router: a sweep's own local pool always logs in with secrets of its own")


def cmd_sweep(args) -> int:
    from orchestrator.runner import SweepBroken, run_sweep
    from orchestrator.store import check_writable

    sweep = _resolve_sweep(args.name, args)
    _pool_args_check(args)
    check_writable(args.db)
    workers = getattr(args, "workers", None)
    if args.transport == "zenoh":
        if args.router:
            out = _sweep_on_router(sweep, args, args.router)
        else:
            with _local_pool(args, len(sweep.configs())) as pool:
                out = _sweep_on_router(sweep, args, pool.endpoint, pool)
        return _report_sweep(sweep, args, out)
    try:
        out = run_sweep(sweep, args.db, workers, args.transport, args.resume, progress=not args.quiet)
    except SweepBroken as e:
        print(f"gazelab sweep: stopped: {e}", file=sys.stderr)
        return 1
    return _report_sweep(sweep, args, out)


def _local_pool(args, most: int | None = None):
    """A router and a local pool of workers (one set of six per trial at once; by default two sets
    per core: pool.default_sets), with per-run secrets."""
    from orchestrator.cluster import LocalCluster
    from orchestrator.pool import POOL_LEASE_MS, default_sets

    sets = getattr(args, "workers", None) or default_sets()
    if most is not None:
        sets = min(sets, most)             # no more sets than trials
    return _Announced(LocalCluster(lease_ms=POOL_LEASE_MS, cpu=None, sets=sets), sets)


class _Announced:
    """A LocalCluster that says, once started, where its router is and how to follow the sweep."""

    def __init__(self, cluster, sets):
        self.cluster, self.sets = cluster, sets

    def __enter__(self):
        c = self.cluster.__enter__()
        print(f"gazelab: a local pool of {self.sets} set(s) of six workers ({self.sets} trial(s) at once), router "
              f"{c.endpoint}; follow it with `gazelab results fetch gazelab/@results/sweep/NAME/summary "
              f"--connect {c.endpoint} --secrets {c.secrets}`", file=sys.stderr, flush=True)
        return c

    def __exit__(self, *exc):
        return self.cluster.__exit__(*exc)


def _sweep_on_router(sweep, args, endpoint, local=None):
    """The sweep on the pool of workers joined to `endpoint` (`local`: the LocalCluster that is that pool)."""
    from orchestrator.pool import run_pool_sweep
    from orchestrator.security import client_auth

    if local is not None:
        auth = client_auth(local.secrets, "orchestrator")
    else:
        auth = None if args.insecure else client_auth(os.path.expanduser(args.secrets), "orchestrator")
    return run_pool_sweep(sweep, args.db, endpoint, auth=auth, concurrency=getattr(args, "workers", None),
                          retries=args.retries, resume=args.resume, progress=not args.quiet,
                          check=None if local is None else local.supervise)


def cmd_up(args) -> int:
    """`gazelab up [SWEEP ...]`: a router and a local pool on this machine, then each sweep on it."""
    from orchestrator.store import check_writable

    sweeps = [_resolve_sweep(name, args) for name in (getattr(args, "sweeps", None) or ["quick"])]
    _pool_args_check(args)
    check_writable(args.db)
    rc = 0
    with _local_pool(args) as pool:
        for sweep in sweeps:
            out = _sweep_on_router(sweep, args, pool.endpoint, pool)
            rc = _report_sweep(sweep, args, out) or rc
            if out.interrupted:
                break
    names = " ".join(s.name for s in sweeps)
    print(f"results: {os.path.abspath(args.db)} (sweeps {names}); `gazelab report --db {args.db} --out report` "
          f"writes the paper's figures and claims, `gazelab results list --db {args.db}` lists the trials")
    return rc


def cmd_learn(args) -> int:
    from tqdm import tqdm

    from robots.description import DescriptionError, robot_named

    if args.episodes is not None and not 1 <= args.episodes <= 10 ** 7:
        raise ConfigError(f"--episodes must be in [1, 10^7], got {args.episodes}")
    if args.what == "qtable" and args.task not in QTABLE_TASKS:
        raise ConfigError(f"unknown task {args.task!r}; choose one of: {', '.join(QTABLE_TASKS)}")
    if args.what == "qtable" and args.task == "johansson" and getattr(args, "rule", "sequential-clear") != "sequential-clear":
        raise ConfigError("--rule is for pickplace: johansson has one learning-episode rule")
    if args.out is not None:                  # checked before the learning runs, not after
        out = Path(args.out)
        if out.is_dir():
            raise ConfigError(f"--out {out} is a directory; give a file name")
        if not out.parent.is_dir():
            raise ConfigError(f"--out {out}: folder {out.parent} does not exist")
        if not os.access(out.parent, os.W_OK):
            raise ConfigError(f"--out {out}: folder {out.parent} is not writable")
    try:
        robot = robot_named(args.robot)
    except DescriptionError as e:
        raise ConfigError(str(e)) from None
    bar = None

    def progress(done, total):
        nonlocal bar
        if bar is None:
            bar = tqdm(total=total, desc=f"learn {args.what}", file=sys.stderr)
        bar.total = total         # the Q-learner's total shrinks to the episodes run once its policy is stable
        bar.n = done
        bar.refresh()

    t0 = time.perf_counter()
    if args.what == "om":
        from services.perception.learn import learn_om
        from services.perception.observation_model import shipped_path
        from services.perception.triangulation import PerceptionParams
        om = learn_om(robot, PerceptionParams.of(robot, range_mode=args.range_mode), seed=args.seed, progress=progress)
        out = Path(args.out or shipped_path(args.range_mode).name)
        om.save(out)
        what = f"observation model: {om.n_bins} densities"
    elif args.what == "search":
        from services.gaze.learn_search import TRIALS_PER_FOV, learn_search
        from services.gaze.search import DEFAULT_PATH
        if args.trials is not None and args.trials < 1:
            raise ConfigError("--trials must be >= 1")
        model = learn_search(robot, seed=args.seed, trials=args.trials or TRIALS_PER_FOV, progress=progress)
        out = Path(args.out or DEFAULT_PATH.name)
        model.save(out)
        what = f"visual search model: P(obj_new | vm) and P(obj_seeing | p_vs) for {len(model.fovs)} FoVs"
    else:
        from services.arm.qlearning import learn_qtable
        kw = {} if args.episodes is None else {"episodes": args.episodes}
        if args.episodes is not None and args.episodes < 1:
            raise ConfigError("--episodes must be >= 1")
        from services.arm.qlearning import qtable_path
        rule = getattr(args, "rule", "sequential-clear")
        unit = getattr(args, "discount_unit", "second")
        if unit != "second" and args.task != "pickplace":
            raise ConfigError("--discount-unit is for --task pickplace")
        q = learn_qtable(robot, seed=args.seed, progress=progress, task=args.task, rule=rule, discount_unit=unit, **kw)
        out = Path(args.out or qtable_path(args.task, rule, unit).name)
        q.save(out)
        what = f"Q-table: {q.q.shape[0]} states x {q.q.shape[1]} actions"
    if bar is not None:
        bar.close()
    print(f"wrote {out} ({what}) in {time.perf_counter() - t0:.1f} s")
    return 0


def _results_over_zenoh(args) -> int:
    """`results serve`: answer gazelab/@results/** from --db; `results fetch KEY`: print the JSON reply
    (exit 1 if it is an error reply, or none came)."""
    from orchestrator import results_server
    from orchestrator.security import client_auth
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
    import sqlite3

    from orchestrator.store import open_readonly

    if args.action in ("serve", "fetch"):
        return _results_over_zenoh(args)
    if args.action == "export":
        if not args.out:
            raise ConfigError("results export needs --out FILE (e.g. --out trials.csv)")
        out = Path(args.out)
        if not out.parent.exists() or out.is_dir():
            raise ConfigError(f"--out {out}: give a file in an existing folder")
    con = open_readonly(args.db)                 # StoreError: missing, foreign or newer file -> exit 2
    try:
        if args.action == "list":
            where, params = ("WHERE sweep=?", (args.sweep,)) if args.sweep else ("", ())
            rows = con.execute("SELECT trial_id, sweep, strategy, threshold_cm, noise, fov_h, fov_v, seed, status,"
                               f" objects_placed, fixations FROM trials {where} ORDER BY created, trial_id",
                               params).fetchall()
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
            from orchestrator.export import export
            try:
                written = export(con, args.format, args.out, events=args.events, sweep=args.sweep)
            except ImportError as e:
                raise ConfigError(f"--format parquet needs pandas and pyarrow ({e}); pip install pandas pyarrow") from None
            for path, n in written:
                print(f"wrote {path} ({n} rows)")
        else:
            if not args.arg:
                raise ConfigError("results query needs SQL, e.g. \"SELECT strategy, avg(objects_placed) FROM trials GROUP BY strategy\"")
            try:
                cur = con.execute(args.arg)
            except sqlite3.OperationalError as e:
                if "readonly" in str(e) or "query_only" in str(e) or "read-only" in str(e):
                    raise ConfigError(f"results query is read-only: {e} (the store is changed only by trials and sweeps)") from None
                raise ConfigError(f"SQL error: {e}") from None
            except sqlite3.Error as e:
                raise ConfigError(f"SQL error: {e}") from None
            cols = [d[0] for d in cur.description or []]
            print("\t".join(cols))
            for r in cur.fetchall():
                print("\t".join("" if v is None else str(v) for v in r))
    finally:
        con.close()
    return 0


def cmd_conformance(args) -> int:
    """`gazelab conformance`: the checks of orchestrator/conformance.py, one line each."""
    from orchestrator import conformance
    from robots.registry import driver_names

    DRIVERS = driver_names()

    name = args.driver.strip()
    if not name:
        raise ConfigError("--driver needs a driver name or a command")
    registered = name in DRIVERS
    if not registered and " " not in name and not os.path.exists(name) and not shutil_which(name):
        raise ConfigError(f"--driver {name!r} is neither a registered driver ({', '.join(DRIVERS)}) nor a command "
                          f"found on PATH")
    if args.process and not registered:
        raise ConfigError("--process runs a registered driver as its own process; a command always is one")
    settings = parse_settings(args.set)
    if args.clock == "wall" and args.duration < 20:
        raise ConfigError(f"--duration {args.duration:g} is too short on the wall clock: a scripted pick & place "
                          "takes 10 to 20 real seconds; give --duration 20 or more")
    if settings.get("task", "pickplace") != "pickplace":
        raise ConfigError("the conformance suite plays the pick & place task (its scripted services know no other)")
    if settings.get("frames", "detections") != "detections":
        raise ConfigError("the conformance suite reads detection frames; image frames are checked against them by "
                          "the test suite (tests/test_frames.py)")
    config = TrialConfig(**{"seed": args.seed, "duration_s": args.duration, "clock": args.clock, **settings,
                            **({"driver": name} if registered else {})})
    where = ("in this process" if registered and not args.process else
             "as `gazelab serve sim` over Zenoh" if registered else "over Zenoh")
    print(f"conformance of driver {name!r} ({where}, {config.clock} clock): 3 trials of {config.duration_s:g} s (seed {config.seed}): arm_decisions after_fixation, on_action_end, and one left unanswered", flush=True)
    try:
        if registered and not args.process:
            checks = conformance.run_local(config)
        else:
            checks = conformance.run_zenoh(config, None if registered else name, timeout_s=args.timeout)
    except RuntimeError as e:
        checks = [conformance.Check("the driver joins the router", False, str(e))]
    for c in checks:
        print(f"{'PASS' if c.ok else 'FAIL'}  {c.name}{'' if c.ok and not c.reason else ': ' + c.reason}")
    n_bad = sum(not c.ok for c in checks)
    print(f"{len(checks) - n_bad} passed, {n_bad} failed")
    return 1 if n_bad else 0


def shutil_which(cmd: str):
    import shutil
    return shutil.which(cmd)
