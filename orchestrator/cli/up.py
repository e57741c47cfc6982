"""`gazelab up`: a router and a local pool of workers on this machine, then each sweep on it."""
from __future__ import annotations

import argparse
import os

from orchestrator.cli.args import SEED, fmt, pool_args, ranged, size_args
from orchestrator.cli.sweep import (_local_pool, _pool_args_check, _report_sweep, _resolve_sweep, _sweep_on_router,
                                   interrupted, resume_command)


def register(sub) -> None:
    u = sub.add_parser("up", formatter_class=fmt, help="router, local worker pool and sweeps on this machine",
                       description="The embedded default on one machine: start a Zenoh router on loopback and a "
                                   "pool of worker processes (six per trial at once: sim, perception, memory, two "
                                   "arms, gaze; --workers sets of them, default two per core as memory allows: a "
                                   "trial alone leaves a core idle a fifth of the time), run the sweeps on "
                                   "it one after the other, storing each trial as it ends, and say where the "
                                   "results are. The pool ends with the command. Same as `gazelab sweep NAME "
                                   "--transport zenoh` for each NAME, on one pool.")
    u.add_argument("sweeps", nargs="*", default=argparse.SUPPRESS, metavar="SWEEP", help="sweeps to run (default: quick): "
                   "sensitivity | noise | fov | paper | quick | ablation | FILE.toml")
    u.add_argument("--trials", type=ranged(int, 1, 10_000), default=argparse.SUPPRESS, help="trials per strategy and value (default 15; quick 3)")
    u.add_argument("--duration", type=float, default=argparse.SUPPRESS, help="simulated seconds per trial (default 300, Sec. 1.2)")
    u.add_argument("--seed-base", type=SEED, default=argparse.SUPPRESS, help="trial i of every cell has seed SEED_BASE + i (default 1)")
    u.add_argument("--workers", type=ranged(int, 1, 256), default=argparse.SUPPRESS,
                   help="trials at once: sets of six worker processes in the pool (default: two per core, at most "
                        "what half the available memory holds at 450 MB a set)")
    u.add_argument("--db", default="results.db", help="SQLite results store")
    u.add_argument("--resume", action="store_true", help="finish sweeps already in the store")
    u.add_argument("--quiet", action="store_true", help="no progress bar")
    pool_args(u)
    size_args(u)
    u.set_defaults(run=cmd_up)


def cmd_up(args) -> int:
    """`gazelab up [SWEEP ...]`: a router and a local pool on this machine, then each sweep on it."""
    from orchestrator.results.store import check_writable

    names = getattr(args, "sweeps", None) or ["quick"]
    sweeps = [_resolve_sweep(name, args) for name in names]
    _pool_args_check(args)
    check_writable(args.db)
    rc = 0
    resume = resume_command(args, "up", names)
    try:
        with _local_pool(args) as pool:
            for sweep in sweeps:
                out = _sweep_on_router(sweep, args, pool.endpoint, pool)
                rc = _report_sweep(sweep, args, out, resume) or rc
                if out.interrupted:
                    break
    except KeyboardInterrupt:
        return interrupted(resume)
    names = " ".join(s.name for s in sweeps)
    print(f"results: {os.path.abspath(args.db)} (sweeps {names}); `gazelab report --db {args.db} --out report` "
          f"writes the paper's figures and claims, `gazelab results list --db {args.db}` lists the trials")
    return rc
