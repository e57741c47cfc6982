"""Load and chaos (issue 19, item 9): a sweep of many trials on a worker pool while workers are
killed, one is frozen past its lease and the router is killed and restarted; then every stored
trial is checked against the undisturbed run of its seed, and the orchestrator's memory is read
from /proc at the start and the end.

    .venv/bin/python benchmarks/chaos.py                     # 200 trials, kinematic driver
    .venv/bin/python benchmarks/chaos.py --trials 40 --sets 2 --kill-every 3

The pool is separate `gazelab serve` processes joined to one `gazelab router` with logins, as on
several hosts (docs/deploy.md); the sweep is `gazelab sweep FILE --transport zenoh --router ...`.
The kinematic driver keeps 200 trials within minutes (physics is not what is under test here; the
services, the pool and the store are). Prints one block of figures (docs/results.md quotes it)."""
from __future__ import annotations

import argparse
import json
import math
import os
import random
import signal
import sqlite3
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from orchestrator.results.store import trial_events  # noqa: E402
from orchestrator.run.cluster import WorkerProcesses  # noqa: E402
from tests.helpers import stored_trials, without_trial_id  # noqa: E402
from orchestrator.run.pool import NEEDED  # noqa: E402
from orchestrator.run.trial import run_local  # noqa: E402
from protocol.config import TrialConfig  # noqa: E402

STRATEGIES = ["unc", "ru", "rug", "random", "roundrobin"]


def gz(*args, **kw):
    env = dict(os.environ, PYTHONWARNINGS="ignore", OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    return subprocess.Popen([sys.executable, "-m", "orchestrator.cli", *args], env=env, **kw)


def rss_mb(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


def Pool(folder: Path, sets: int, lease_ms: int) -> WorkerProcesses:
    """A router with logins and `sets` full sets of workers, each a process we may kill."""
    env = dict(os.environ, PYTHONWARNINGS="ignore", OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    pool = WorkerProcesses(folder, lease_ms, env=env)
    pool.start_sets(sets, NEEDED)
    return pool


def sweep_file(folder: Path, trials: int, duration_s: float, driver: str) -> tuple[Path, int]:
    """Five strategies at four thresholds, `per` seeds each: the smallest grid of at least `trials`."""
    thresholds = [0.5, 1.0, 1.5, 2.0]
    per = max(1, math.ceil(trials / (len(STRATEGIES) * len(thresholds))))
    f = folder / "chaos.toml"
    f.write_text(f'name = "chaos"\ntask = "pickplace"\nstrategies = {json.dumps(STRATEGIES)}\n'
                 f"trials = {per}\nduration_s = {duration_s}\n\n[vary]\nthreshold_cm = {thresholds}\n\n"
                 f'[fixed]\ndriver = "{driver}"\n')
    return f, per * len(STRATEGIES) * len(thresholds)


def chaos(pool: Pool, sweep: subprocess.Popen, db: Path, n: int, kill_every: float, rng: random.Random,
          log: dict):
    """Kill a random worker every `kill_every` s (restarted a second later), freeze one past its
    lease at a third of the sweep, kill the router at half and restart it two seconds later."""
    froze = router = False
    while sweep.poll() is None:
        time.sleep(kill_every)
        if sweep.poll() is not None:
            break
        done = stored_trials(db)
        if done >= n:
            break
        if not froze and done >= n / 3:
            name = rng.choice(sorted(pool.procs))
            pool.procs[name].send_signal(signal.SIGSTOP)
            time.sleep(pool.lease_ms / 1000 * 3)
            pool.procs[name].send_signal(signal.SIGCONT)
            log["freezes"].append((round(time.monotonic() - log["t0"], 1), name))
            froze = True
            continue
        if not router and done >= n / 2:
            pool.router.kill()
            pool.router.wait()
            time.sleep(2.0)
            pool.start_router()
            log["router_restarts"].append(round(time.monotonic() - log["t0"], 1))
            router = True
            continue
        name = rng.choice(sorted(pool.procs))
        pool.procs[name].send_signal(signal.SIGKILL)
        pool.procs[name].wait()
        log["kills"].append((round(time.monotonic() - log["t0"], 1), name))
        time.sleep(1.0)
        pool.start(name, pool.kinds[name])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--trials", type=int, default=200, help="at least this many trials (default 200)")
    ap.add_argument("--sets", type=int, default=3, help="full sets of six workers in the pool (default 3)")
    ap.add_argument("--duration", type=float, default=60.0, help="simulated seconds per trial (default 60)")
    ap.add_argument("--driver", default="kinematic", help="the robot driver of every trial (default kinematic)")
    ap.add_argument("--kill-every", type=float, default=4.0, help="seconds between worker kills (default 4)")
    ap.add_argument("--lease-ms", type=int, default=1000, help="the workers' liveliness lease (default 1000)")
    ap.add_argument("--seed", type=int, default=0, help="the chaos's own generator (default 0)")
    a = ap.parse_args(argv)
    rng = random.Random(a.seed)
    with tempfile.TemporaryDirectory(prefix="gazelab-chaos-") as tmp:
        folder = Path(tmp)
        f, n = sweep_file(folder, a.trials, a.duration, a.driver)
        db = folder / "chaos.db"
        pool = Pool(folder, a.sets, a.lease_ms)
        log = {"kills": [], "freezes": [], "router_restarts": [], "t0": time.monotonic(), "rss": []}
        try:
            time.sleep(3.0)
            sweep = gz("sweep", str(f), "--transport", "zenoh", "--router", pool.endpoint, "--secrets",
                       pool.secrets, "--db", str(db), "--quiet", "--retries", "10",
                       stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            err_lines: list[str] = []
            threading.Thread(target=lambda: err_lines.extend(sweep.stderr), daemon=True).start()

            def sample():
                while sweep.poll() is None:
                    m = rss_mb(sweep.pid)
                    if m is not None:
                        log["rss"].append((stored_trials(db), m))
                    time.sleep(1.0)
            threading.Thread(target=sample, daemon=True).start()
            chaos(pool, sweep, db, n, a.kill_every, rng, log)
            out = sweep.stdout.read()
            rc = sweep.wait()
            wall = time.monotonic() - log["t0"]
        finally:
            pool.close()
        con = sqlite3.connect(db)
        rows = con.execute("SELECT trial_id, config_hash, config, status FROM trials WHERE sweep='chaos'").fetchall()
        retried = con.execute("SELECT count(*) FROM attempts WHERE outcome='retried'").fetchone()[0]
        hashes = [r[1] for r in rows]
        equal = 0
        differ = []
        for tid, _, cfg, _ in rows:
            ref = run_local(TrialConfig.from_dict(json.loads(cfg)))
            if without_trial_id(trial_events(con, tid)) == without_trial_id(ref.events):
                equal += 1
            else:
                differ.append(tid)
        con.close()
        rss = log["rss"]
        first = next((m for k, m in rss if k >= 1), rss[0][1] if rss else float("nan"))
        print(f"chaos: sweep rc {rc}, {wall:.0f} s wall, {a.sets} sets of workers, {a.driver} driver, "
              f"{a.duration:.0f} simulated s a trial")
        print(f"  trials planned {n}, stored {len(rows)}, distinct {len(set(hashes))}, "
              f"completed {sum(r[3] == 'completed' for r in rows)}")
        print(f"  equal to the undisturbed trial of their seed: {equal}/{len(rows)}"
              + (f" (differ: {differ[:5]})" if differ else ""))
        print(f"  workers killed {len(log['kills'])}, frozen {len(log['freezes'])}, router restarts "
              f"{len(log['router_restarts'])}, attempts retried {retried}")
        if rss:
            marks = []
            for q in (0.25, 0.5, 0.75):
                at = next(((k, m) for k, m in rss if k >= q * n), None)
                if at:
                    marks.append(f"{at[1]:.0f} MB at {at[0]}")
            print(f"  orchestrator memory: {first:.0f} MB after the first trial, {', '.join(marks)}, "
                  f"{rss[-1][1]:.0f} MB at {rss[-1][0]} trials (max {max(m for _, m in rss):.0f} MB)")
        if rc != 0:
            print("  sweep's stderr tail:", " | ".join(ln.strip() for ln in err_lines[-5:]))
        ok = rc == 0 and len(rows) == n == len(set(hashes)) and equal == n
        print("  verdict:", "every trial stored once and equal to the undisturbed one" if ok else "NOT MET")
        return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
