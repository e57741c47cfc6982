"""Run a sweep: its trials on local worker processes, each stored as it ends, resumable.

N trials run at once, one per worker process (default: one per core this process may use).
Each trial is committed to the store in one transaction when it ends, identified within its
sweep by `config_hash` (its full configuration: settings, seed, sweep and experiment names), so
  * a killed or interrupted sweep keeps every trial stored before;
  * `--resume` runs exactly the trials of the grid whose hash is not stored yet (failed ones
    included: a failed trial is stored with its error, counted, and not run again);
  * without --resume, a sweep name that already has trials in the store is refused (exit 2):
    one sweep name, one grid, so the report never mixes two runs by accident;
  * while it runs it holds the sweep's lock on the store (store.SweepLock): the same sweep started
    again on the same store, resumed or not, is refused with one line (exit 2), and the store's
    UNIQUE index stores each trial once whatever else writes.
A trial that raises is stored as failed with the error; the sweep goes on. Ctrl-C stops the
workers (their trials under way are dropped, and rerun by --resume) and keeps what is stored.
With transport "zenoh" each trial runs on its own local cluster of processes, the clusters of
the N workers each pinned to a core of its own (benchmarks/sweep.py); `gazelab sweep --transport
zenoh` runs on a worker pool instead (orchestrator/run/pool.py, which reuses `plan` and `Outcome`).
"""
from __future__ import annotations

import collections
import json
import os
import signal
import sys
import time
import traceback
from dataclasses import dataclass

from orchestrator.results.store import DuplicateTrial, SweepLock, config_hash, open_store, store_trial
from orchestrator.run.sweep import Sweep, value_label
from orchestrator.tasks import task_hooks
from orchestrator.run.trial import _failed_summary, new_trial_id, run_local, run_zenoh
from protocol.config import ConfigError, TrialConfig
from protocol.errors import GazelabError


class SweepExists(ConfigError):
    """The sweep's name already has trials in the store and --resume was not given."""


class SweepBroken(GazelabError, RuntimeError):
    """Worker processes kept dying: the sweep stops, keeping what is stored."""


MAX_POOL_RESTARTS = 3


@dataclass
class Plan:
    todo: list[dict]          # configs (dicts) still to run, in grid order
    stored: int               # trials of the grid already in the store


def plan(con, sweep: Sweep, resume: bool, db: str = "the store") -> Plan:
    configs = [c.to_dict() for c in sweep.configs()]
    grid = {config_hash(c): c for c in configs}
    stored = {h for (h,) in con.execute("SELECT config_hash FROM trials WHERE sweep=?", (sweep.name,))}
    if stored and not resume:
        raise SweepExists(f"sweep {sweep.name!r} already has {len(stored)} trial(s) in {db}: add --resume to finish "
                          f"it, or give another --db (a sweep name stands for one grid)")
    foreign = stored - set(grid)
    if foreign:
        raise ConfigError(f"--resume: {len(foreign)} stored trial(s) of sweep {sweep.name!r} are not in this grid "
                          "(was it started with other --trials, --duration, --seed-base or settings?); resume it "
                          "with the settings it was started with")
    return Plan([c for h, c in grid.items() if h not in stored], len(stored))


# -- the worker processes ------------------------------------------------------------------------

_CPU: int | None = None


def _init_worker(cpus, transport: str, parent: int):
    """Each worker: leave Ctrl-C to the parent, die with it, one BLAS thread, its own core for zenoh."""
    global _CPU
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))     # unwind: a zenoh cluster stops its processes
    try:                                                        # Linux: SIGTERM when the sweep process dies
        import ctypes
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)    # PR_SET_PDEATHSIG
        if os.getppid() != parent:                              # it died before that
            os._exit(143)
    except (OSError, AttributeError):
        pass
    if transport == "zenoh" and cpus is not None:
        try:
            _CPU = cpus.get(timeout=5)
        except Exception:
            _CPU = None


def run_one(cfg: dict, transport: str):
    """One trial in a worker: (config, summary, events, snapshots); a trial that raises comes back as failed."""
    t0 = time.perf_counter()
    trial_id = new_trial_id()
    config = TrialConfig.from_dict(cfg)
    try:
        if transport == "zenoh":
            res = run_zenoh(config, trial_id, cpu=_CPU if _CPU is not None else "auto")
        else:
            res = run_local(config, trial_id)
        return cfg, res.summary, res.events, res.snapshots
    except SystemExit:                    # SIGTERM (the sweep stops or died): the cluster has unwound
        os._exit(143)
    except Exception as e:                                        # noqa: BLE001 - stored, counted, sweep goes on
        where = traceback.extract_tb(e.__traceback__)[-1]
        err = f"{type(e).__name__}: {e} ({os.path.basename(where.filename)}:{where.lineno})"
        return cfg, _failed_summary(trial_id, config, err, time.perf_counter() - t0), [], []


def default_workers() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


@dataclass
class Outcome:
    ran: int = 0
    failed: int = 0
    stored_before: int = 0
    interrupted: bool = False
    sim_s: float = 0.0
    wall_s: float = 0.0
    stored_at: list = None          # wall seconds from the start at which each trial was stored
    retried: int = 0                # attempts lost to their workers and run again (a worker pool)

    def __post_init__(self):
        self.stored_at = [] if self.stored_at is None else self.stored_at


def run_sweep(sweep: Sweep, db: str, workers: int | None = None, transport: str = "local", resume: bool = False,
              progress: bool = True) -> Outcome:
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    from tqdm import tqdm

    workers = workers or default_workers()
    if workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {workers}")
    if transport not in ("local", "zenoh"):
        raise ConfigError(f"unknown transport {transport!r}; choose local or zenoh")
    con = open_store(db, full_check=True)      # the whole file checked once, before a sweep adds to it
    lock = SweepLock(db, sweep.name)
    try:
        lock.__enter__()
        p = plan(con, sweep, resume, db)
    except BaseException:
        lock.__exit__()
        con.close()
        raise
    out = Outcome(stored_before=p.stored)
    if not p.todo:
        lock.__exit__()
        con.close()
        return out
    workers = min(workers, len(p.todo))
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")          # inherited by the workers: one compute thread each
    ctx = mp.get_context("spawn")                # no inherited store handle, threads or SAPIEN state
    cpus = None
    if transport == "zenoh":
        cpus = ctx.Queue()
        allowed = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
        for i in range(workers):
            cpus.put(allowed[-1 - i % len(allowed)] if allowed else None)
    bar = tqdm(total=len(p.todo), desc=f"sweep {sweep.name}" + (f" ({p.stored} stored before)" if p.stored else ""),
               unit="trial", file=sys.stderr, disable=not progress, dynamic_ncols=True, smoothing=0.1)
    bar.set_postfix(failed=0)
    t0 = time.perf_counter()

    def new_pool():
        return ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker,
                                   initargs=(cpus, transport, os.getpid()))

    def record(cfg, summary, events, snapshots=()):
        try:
            store_trial(con, cfg, summary, events, transport, snapshots=snapshots)
        except DuplicateTrial as e:        # stored meanwhile by a process that does not hold the lock
            bar.write(f"gazelab sweep {sweep.name}: {e}", file=sys.stderr)
            return
        out.stored_at.append(time.perf_counter() - t0)
        out.ran += 1
        if summary["status"] != "completed":
            out.failed += 1
            bar.set_postfix(failed=out.failed)
        else:
            out.sim_s += summary.get("sim_time_s") or 0.0
        bar.update(1)

    pool = new_pool()
    queue = collections.deque(p.todo)
    inflight: dict = {}                # future -> config
    restarts = 0
    try:
        while queue or inflight:
            # one trial per worker at a time: Ctrl-C has nothing queued to cancel, and a dead worker's
            # trial is known
            while queue and len(inflight) < workers:
                cfg = queue.popleft()
                inflight[pool.submit(run_one, cfg, transport)] = cfg
            done, _ = wait(list(inflight), return_when=FIRST_COMPLETED)
            for f in done:
                cfg = inflight.pop(f)
                try:
                    record(*f.result())
                except BrokenProcessPool:
                    # a worker process died (killed by the OS, a crash in native code): with one trial
                    # under way it is that trial's failure; with more, they run again on a new pool
                    lost = [cfg, *inflight.values()]
                    inflight.clear()
                    pool.shutdown(wait=False, cancel_futures=True)
                    restarts += 1
                    if len(lost) == 1:
                        record(cfg, _failed_summary(new_trial_id(), TrialConfig.from_dict(cfg),
                                                    "the worker process running this trial died (killed by the OS "
                                                    "or a crash in native code)", 0.0), [])
                    elif restarts > MAX_POOL_RESTARTS:
                        raise SweepBroken(f"worker processes died {restarts} times; the {out.ran} trials that ended "
                                          f"are stored (`--resume` continues, `--workers 1` finds the trial)") from None
                    else:
                        queue.extendleft(reversed(lost))
                    pool = new_pool()
                    break
    except KeyboardInterrupt:
        out.interrupted = True
        procs = list((getattr(pool, "_processes", None) or {}).values())    # shutdown() forgets them
        pool.shutdown(wait=False, cancel_futures=True)
        for proc in procs:
            if proc.is_alive():
                proc.terminate()          # SIGTERM: a zenoh trial unwinds its cluster, then the worker exits
        for proc in procs:
            proc.join(timeout=10)
    finally:
        out.wall_s = time.perf_counter() - t0
        bar.close()
        if not out.interrupted:
            pool.shutdown(wait=True)
        con.close()
        lock.__exit__()
    return out


def table(con, sweep: Sweep) -> list[str]:
    """Mean objects placed per strategy (rows) and varied value (columns), per experiment."""
    rows = con.execute("SELECT experiment, config, status, objects_placed FROM trials WHERE sweep=?", (sweep.name,))
    cells: dict[tuple, list] = {}
    failed: dict[str, int] = {}
    for exp_name, cfg, status, placed in rows:
        if status != "completed":
            failed[exp_name] = failed.get(exp_name, 0) + 1
            continue
        cfg = json.loads(cfg)
        exp = next((e for e in sweep.experiments if e.name == exp_name), None)
        if exp is None:
            continue
        cells.setdefault((exp_name, value_label(exp, cfg), cfg["strategy"]), []).append(placed)
    lines = []
    for exp in sweep.experiments:
        own = task_hooks(exp.fixed.get("task")).experiment_lines
        if own is not None:
            lines += own(con, sweep.name, exp, failed.get(exp.name, 0))
            continue
        labels = [value_label(exp, {**c, "strategy": None}) for c in exp.cells()]
        varied = ", ".join(exp.vary) or "strategy only"
        lines.append(f"experiment {exp.name} (varies {varied}): mean objects placed (trials)"
                     + (f"; {failed[exp.name]} failed" if failed.get(exp.name) else ""))
        lines.append(f"{'strategy':<12}" + "".join(f"{lab:>14}" for lab in labels))
        for s in exp.strategies:
            row = f"{s:<12}"
            for lab in labels:
                v = cells.get((exp.name, lab, s), [])
                v = [x for x in v if x is not None]
                row += f"{(f'{sum(v) / len(v):.2f} ({len(v)})' if v else '-'):>14}"
            lines.append(row)
    return lines
