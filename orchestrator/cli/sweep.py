"""`gazelab sweep`: the experiments of Sec. 4 (or a sweep file) as a sweep, on local worker
processes or on a pool of Zenoh workers (its own, or a router's); what `up` shares with it."""
from __future__ import annotations

import argparse
import os
import shlex
import sys

from orchestrator.cli.args import DEFAULT_SECRETS, SEED, endpoint, fmt, pool_args, ranged, size_args
from protocol.errors import ConfigError


def register(sub) -> None:
    s = sub.add_parser("sweep", formatter_class=fmt, help="run the experiments of Sec. 4 (or a sweep file) as a sweep",
                       description="Run a sweep of trials on parallel worker processes, storing each trial as it "
                                   "ends, and print mean objects placed per strategy and value. Named sweeps: "
                                   "sensitivity (threshold 0.5-3.0 cm, Sec. 4.1), noise (1.0-2.5, Sec. 4.2), fov "
                                   "(60x40 to 25x20 with visual search, Sec. 4.3), paper (all three), quick (3 trials "
                                   "per strategy at the default condition); every strategy plus the oracle bound, "
                                   "15 trials of 300 s. johansson: Johansson's task (Sec. 5.2), the five strategies of "
                                   "the paper, 20 trials of at most 300 s each at 1.0 cm, noise 1.0, FoV 60x40. rewards: the "
                                   "experiment Sec. 6 proposes to tell RU from RUG (the rewards task: HRLU and LRHU "
                                   "objects), the five strategies of the paper, 15 trials of 300 s at 1.0 cm, noise 1.0, "
                                   "FoV 60x40; gazelab report --sweep rewards gives its verdict. robustness: sensitivity "
                                   "and noise once per setting of the unknowns (camera gazebot / gazebot-coarse, forgetting_clock, "
                                   "discount_unit; a variant camera's models are learnt first into the model cache, $GAZELAB_HOME/models or ~/.cache/gazelab/models). Or a sweep "
                                   "file NAME.toml (README: sweep files).")
    s.add_argument("name", nargs="?", default="quick", help="sensitivity | noise | fov | paper | quick | ablation | johansson | rewards | robustness | FILE.toml")
    s.add_argument("--trials", type=ranged(int, 1, 10_000), default=argparse.SUPPRESS,
                   help="trials per strategy and value (default 15; quick 3, ablation 10, johansson 20, robustness 8)")
    s.add_argument("--duration", type=float, default=argparse.SUPPRESS,
                   help="simulated seconds per trial (default 300, Sec. 1.2; johansson 300)")
    s.add_argument("--workers", type=ranged(int, 1, 256), default=argparse.SUPPRESS,
                   help="trials run at once (default: one per core; --transport zenoh: two per core, each trial a set of "
                        "six workers in the local pool, as memory allows; with --router: as many as the pool has "
                        "workers for)")
    s.add_argument("--transport", choices=("local", "zenoh"), default="local",
                   help="local: each trial's services in one worker process; zenoh: each service its own process, "
                        "the trials formed from a pool of workers (its own on loopback, or --router's)")
    s.add_argument("--db", default="results.db", help="SQLite results store")
    s.add_argument("--resume", action="store_true",
                   help="finish a sweep already in the store: run only its trials not stored yet")
    s.add_argument("--seed-base", type=SEED, default=argparse.SUPPRESS, help="trial i of every cell has seed SEED_BASE + i (default 1)")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    pool_args(s)
    size_args(s)
    s.add_argument("--router", type=endpoint, default=None,
                   help="zenoh: use the workers joined to this router (`gazelab serve KIND --connect ENDPOINT`) instead "
                        "of a local pool; waits while no full set of six is idle")
    s.add_argument("--secrets", default=DEFAULT_SECRETS, help="with --router: folder of the router's secrets; the sweep "
                   "logs in with orchestrator.cred (docs/security.md)")
    s.add_argument("--insecure", action="store_true", help="with --router: a router that asks no credentials")
    s.set_defaults(run=cmd_sweep)


def _resolve_sweep(name, args):
    from orchestrator.run.robustness import learn_missing_models
    from orchestrator.run.sweep import resolve

    # unset options are absent (argparse.SUPPRESS): the sweep's own defaults apply
    sweep = resolve(name, trials=getattr(args, "trials", None), duration_s=getattr(args, "duration", None),
                    seed_base=getattr(args, "seed_base", None), max_trials=args.max_trials)
    learn_missing_models(sweep.configs())      # a robot variant's models, into the model cache
    return sweep


def resume_command(args, verb: str = "sweep", names=None) -> str:
    """The command that finishes what `args` started: the same sweep(s), store and options, plus --resume."""
    cmd = ["gazelab", verb, *(names if names is not None else [args.name])]
    for opt, attr in (("--trials", "trials"), ("--duration", "duration"), ("--seed-base", "seed_base"),
                      ("--workers", "workers"), ("--max-trials", "max_trials")):
        v = getattr(args, attr, None)
        if v is not None:
            cmd += [opt, repr(v) if isinstance(v, float) else str(v)]
    if getattr(args, "transport", "local") != "local":
        cmd += ["--transport", args.transport]
    if getattr(args, "router", None):
        cmd += ["--router", args.router]
        cmd += ["--insecure"] if args.insecure else ([] if args.secrets == DEFAULT_SECRETS else ["--secrets", args.secrets])
    if getattr(args, "retries", 2) != 2:
        cmd += ["--retries", str(args.retries)]
    if args.quiet:
        cmd.append("--quiet")
    return shlex.join([*cmd, "--db", args.db, "--resume"])


def interrupted(resume: str) -> int:
    """What Ctrl-C (or SIGTERM) ends a sweep with: the line that says how to finish it, and 130."""
    print(f"gazelab: interrupted; every trial that ended is stored. To finish the sweep: {resume}",
          file=sys.stderr, flush=True)
    return 130


def _report_sweep(sweep, args, out, resume: str | None = None) -> int:
    """Print what a sweep did and its table; the exit status (130 and how to resume, if it was interrupted)."""
    from orchestrator.run.runner import table
    from orchestrator.results.store import open_readonly

    con = open_readonly(args.db)
    lines = table(con, sweep)
    con.close()
    n = sweep.size()
    print(f"sweep {sweep.name}: {n} trials ({sweep.trials} per strategy and value, {sweep.duration_s:g} s each, "
          f"seeds {sweep.seed_base}-{sweep.seed_base + sweep.trials - 1}); ran {out.ran} now"
          + (f" ({out.failed} failed, stored with their errors)" if out.failed else "")
          + (f"; {out.retried} attempt(s) lost to their workers and run again" if out.retried else "")
          + (f", {out.stored_before} stored before" if out.stored_before else "")
          + (f"; {out.sim_s / out.wall_s:.0f} simulated s per wall s" if out.ran and out.wall_s > 0 else "")
          + f"; stored in {args.db}")
    print("\n".join(lines))
    if out.interrupted:
        return interrupted(resume or resume_command(args))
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
    from orchestrator.results.store import SweepLock, check_writable
    from orchestrator.run.runner import SweepBroken, run_sweep

    sweep = _resolve_sweep(args.name, args)
    _pool_args_check(args)
    check_writable(args.db)
    workers = getattr(args, "workers", None)
    try:
        # the sweep's lock before anything starts: the same sweep running on this store is refused
        # here, in one line, before a pool of workers is started for nothing
        with SweepLock(args.db, sweep.name):
            if args.transport == "zenoh":
                if args.router:
                    out = _sweep_on_router(sweep, args, args.router)
                else:
                    with _local_pool(args, sweep.size()) as pool:
                        out = _sweep_on_router(sweep, args, pool.endpoint, pool)
            else:
                try:
                    out = run_sweep(sweep, args.db, workers, args.transport, args.resume, progress=not args.quiet)
                except SweepBroken as e:
                    print(f"gazelab sweep: stopped: {e}", file=sys.stderr)
                    return 1
    except KeyboardInterrupt:          # before the trials ran, or while the pool's processes were ended
        return interrupted(resume_command(args))
    return _report_sweep(sweep, args, out)


def _local_pool(args, most: int | None = None):
    """A router and a local pool of workers (one set of six per trial at once; by default two sets
    per core: pool.default_sets), with per-run secrets."""
    from orchestrator.run.cluster import LocalCluster
    from orchestrator.run.pool import POOL_LEASE_MS, default_sets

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
    from orchestrator.run.pool import run_pool_sweep
    from orchestrator.run.security import client_auth

    if local is not None:
        auth = client_auth(local.secrets, "orchestrator")
    else:
        auth = None if args.insecure else client_auth(os.path.expanduser(args.secrets), "orchestrator")
    return run_pool_sweep(sweep, args.db, endpoint, auth=auth, concurrency=getattr(args, "workers", None),
                          retries=args.retries, resume=args.resume, progress=not args.quiet,
                          check=None if local is None else local.supervise)
