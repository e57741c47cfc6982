"""Scale of a sweep on a worker pool: trials per minute with 1, 2 and 4 trials at once in a local
pool (`gazelab up`'s: a loopback router and six `gazelab serve` processes per trial at once, not
pinned), and the ratio of 2 to 1 (issue 10 target: >= 1.8x), with the cores the pool's processes
kept busy and their CPU per trial, and the ceiling that sets: one trial alone keeping C of the N
cores busy, trials at once reach at most N / C times its rate. The same sweep in containers, and
its ratio to the local pool (target >= 0.8x), is `run_containers` (deploy/compose.yaml: the
same sweep, N replicas of each worker kind and 2N arms, each in its own container).

The same short sweep (default: `quick` with 4 trials per strategy, every strategy and the oracle,
300 s trials) runs into a fresh temporary store once per concurrency. Two rates: `overall` over
the whole run (from when the pool's router listens: most of the workers' start-up included) and `steady`, from the moment each of the trials at
once has stored its first to the last trial (start-up excluded: what a long sweep sees). The
machine is shared: other processes on its cores slow the runs with more trials at once most.
Run: .venv/bin/python benchmarks/scale.py [--sweep quick] [--trials 4] [--duration 300] [--concurrency 1 2 4]
     [--rounds 1] [--no-containers]
"""
from __future__ import annotations

import argparse
import os
import resource
import sys
import tempfile
import threading
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

warnings.filterwarnings("ignore")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from orchestrator.run.sweep import named  # noqa: E402


@dataclass
class Rate:
    concurrency: int
    trials: int
    failed: int
    retried: int
    wall_s: float
    overall_tpm: float          # trials per minute, start-up included
    steady_tpm: float           # trials per minute once every trial slot has stored its first trial
    cpu_s: float = float("nan")             # CPU of the router, workers and orchestrator over the steady part
    steady_trials: int = 0
    steady_s: float = float("nan")

    @property
    def cores_busy(self) -> float:
        """Cores the sweep's processes kept busy on average over the steady part."""
        return self.cpu_s / self.steady_s

    @property
    def cpu_per_trial(self) -> float:
        return self.cpu_s / max(1, self.steady_trials)


def process_cpu_s(pids) -> float:
    """User + system CPU seconds of processes `pids` (all their threads, from /proc/<pid>/stat)
    and of this one's threads; a process that is gone counts nothing."""
    hz = os.sysconf("SC_CLK_TCK")
    total = 0.0
    for pid in pids:
        try:
            with open(f"/proc/{pid}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
            total += (int(fields[11]) + int(fields[12])) / hz
        except (OSError, IndexError, ValueError):
            continue
    me = resource.getrusage(resource.RUSAGE_SELF)
    return total + me.ru_utime + me.ru_stime


class CpuSampler:
    """Samples process_cpu_s(pids) every `every` s from `start()`, so the CPU of any stretch of
    the sweep (its steady part: the workers' start-up left out) can be read off afterwards."""

    def __init__(self, pids, every: float = 0.1):
        self.pids, self.every = list(pids), every
        self.samples: list[tuple[float, float]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self):
        self.t0 = time.perf_counter()
        self._thread.start()
        return self

    def _run(self):
        while True:
            self.samples.append((time.perf_counter() - self.t0, process_cpu_s(self.pids)))
            if self._stop.wait(self.every):
                self.samples.append((time.perf_counter() - self.t0, process_cpu_s(self.pids)))
                return

    def stop(self):
        self._stop.set()
        self._thread.join()

    def at(self, t: float) -> float:
        """CPU seconds used by `t` (seconds from start), interpolated between samples."""
        import numpy as np

        ts, cs = zip(*self.samples)
        return float(np.interp(t, ts, cs))


def rate_of(out, concurrency: int) -> Rate:
    """Rates of a runner.Outcome (its stored_at times) for `concurrency` trials at once."""
    n = out.ran
    k = max(1, min(concurrency, n - 1))
    t_first, t_last = out.stored_at[k - 1], out.stored_at[-1]
    steady = (n - k) / (t_last - t_first) if n > 1 and t_last > t_first else float("nan")
    return Rate(concurrency, n, out.failed, out.retried, out.wall_s, 60 * n / out.wall_s, 60 * steady)


def run_local(concurrency: int, sweep) -> Rate:
    """The sweep on a fresh local pool of `concurrency` sets of workers (router and workers started
    here, as `gazelab up` does; the start-up is in `overall`, not in `steady`)."""
    from orchestrator.run.cluster import LocalCluster
    from orchestrator.run.pool import POOL_LEASE_MS, run_pool_sweep
    from orchestrator.run.security import client_auth

    with tempfile.TemporaryDirectory() as d, LocalCluster(lease_ms=POOL_LEASE_MS, cpu=None, sets=concurrency) as pool:
        cpu = CpuSampler(p.pid for p in pool.procs.values()).start()
        try:
            out = run_pool_sweep(sweep, str(Path(d) / "bench.db"), pool.endpoint,
                                 auth=client_auth(pool.secrets, "orchestrator"), concurrency=concurrency,
                                 progress=False, check=pool.supervise)
        finally:
            cpu.stop()
    rate = rate_of(out, concurrency)
    k = max(1, min(concurrency, out.ran - 1))
    t_first, t_last = out.stored_at[k - 1], out.stored_at[-1]      # the steady part, as in rate_of
    rate.cpu_s, rate.steady_trials, rate.steady_s = cpu.at(t_last) - cpu.at(t_first), out.ran - k, t_last - t_first
    return rate


def measure_local(concurrency: int, sweep=None, trials: int = 4, duration_s: float = 300.0) -> float:
    """Steady trials per minute of `sweep` (default: quick, `trials` per cell) with `concurrency`
    trials at once in a local pool."""
    sweep = sweep or named("quick", trials=trials, duration_s=duration_s)
    return run_local(concurrency, sweep).steady_tpm


# -- containers ---------------------------------------------------------------------------------
def run_containers(concurrency: int, sweep, image: str = "gazelab:latest") -> Rate:
    """The same sweep on deploy/compose.yaml: a router, `concurrency` replicas of each worker kind
    (2x of arm) and the orchestrator, each in its own container (the image must exist:
    deploy/build.sh). Timed from `compose up` to the orchestrator's exit, so `overall` holds the
    containers' start-up; the stored times come from polling the store on the host (0.1 s)."""
    import shutil
    import sqlite3
    import subprocess
    import uuid
    from types import SimpleNamespace

    from orchestrator.run.security import make_secrets

    repo = Path(__file__).resolve().parents[1]
    compose = ["docker-compose"] if shutil.which("docker-compose") else ["docker", "compose"]
    project = f"gazelabbench{uuid.uuid4().hex[:8]}"
    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "out"
        out.mkdir()
        env = dict(os.environ, GAZELAB_UID=str(os.getuid()), GAZELAB_GID=str(os.getgid()), GAZELAB_IMAGE=image,
                   GAZELAB_SECRETS=str(make_secrets(Path(d) / "secrets")), GAZELAB_OUT=str(out),
                   GAZELAB_SWEEP=sweep.name, GAZELAB_SWEEP_ARGS=f"--trials {sweep.trials} --duration {sweep.duration_s:g} "
                                                            f"--seed-base {sweep.seed_base} --workers {concurrency}")

        def dc(*args, check=True):
            return subprocess.run([*compose, "-f", str(repo / "deploy" / "compose.yaml"), "-p", project, *args], env=env,
                                  capture_output=True, text=True, check=check)

        db, stored_at, seen = out / f"{sweep.name}.db", [], 0
        try:
            t0 = time.monotonic()
            dc("up", "-d", *(f"--scale={k}={concurrency}" for k in ("sim", "perception", "memory", "gaze")),
               f"--scale=arm={2 * concurrency}")
            orch = dc("ps", "-q", "orchestrator").stdout.strip()
            waiter = subprocess.Popen(["docker", "wait", orch], stdout=subprocess.PIPE, text=True)
            while waiter.poll() is None:
                time.sleep(0.1)
                if db.exists():
                    try:
                        with sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=1) as c:
                            n = c.execute("SELECT count(*) FROM trials").fetchone()[0]
                    except sqlite3.OperationalError:
                        continue
                    now = time.monotonic() - t0
                    stored_at += [now] * (n - seen)
                    seen = n
            wall = time.monotonic() - t0
            rc = waiter.stdout.read().strip()
            if rc != "0":
                raise RuntimeError(f"the orchestrator's container exited {rc}: {dc('logs', '--tail', '20', 'orchestrator').stdout}")
            with sqlite3.connect(db) as c:
                n = c.execute("SELECT count(*) FROM trials").fetchone()[0]
                failed = c.execute("SELECT count(*) FROM trials WHERE status != 'completed'").fetchone()[0]
                retried = c.execute("SELECT count(*) FROM attempts WHERE outcome = 'retried'").fetchone()[0]
            stored_at += [wall] * (n - seen)
        finally:
            dc("down", "-v", "--remove-orphans", "--timeout", "5", check=False)
    return rate_of(SimpleNamespace(ran=n, failed=failed, retried=retried, wall_s=wall, stored_at=stored_at), concurrency)


def measure_containers(concurrency: int, sweep=None, trials: int = 4, duration_s: float = 300.0) -> float:
    """Steady trials per minute of `sweep` (default: quick, `trials` per cell) with `concurrency`
    trials at once in containers (deploy/compose.yaml)."""
    sweep = sweep or named("quick", trials=trials, duration_s=duration_s)
    return run_containers(concurrency, sweep).steady_tpm


def docker_missing() -> str | None:
    """Why containers cannot be measured here, or None."""
    import shutil
    import subprocess

    if shutil.which("docker") is None or subprocess.run(["docker", "info"], capture_output=True).returncode != 0:
        return "no Docker engine answers"
    if shutil.which("docker-compose") is None and subprocess.run(["docker", "compose", "version"],
                                                                 capture_output=True).returncode != 0:
        return "no docker-compose and no compose v2 plugin"
    if subprocess.run(["docker", "image", "inspect", "gazelab:latest"], capture_output=True).returncode != 0:
        return "no image gazelab:latest (deploy/build.sh makes it)"
    return None


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sweep", default="quick", help="a named sweep (its grid, with --trials per cell)")
    ap.add_argument("--trials", type=int, default=4, help="trials per cell")
    ap.add_argument("--duration", type=float, default=300.0, help="simulated seconds per trial")
    ap.add_argument("--concurrency", type=int, nargs="+", default=[1, 2, 4], help="trials at once to measure")
    ap.add_argument("--rounds", type=int, default=1, help="times to run every concurrency, in turn (the ratios "
                    "to one trial at once are then the median of the rounds' ratios: this host's speed drifts)")
    ap.add_argument("--no-containers", action="store_true", help="the local pool only (containers need a Docker "
                    "engine, compose and the image gazelab:latest: deploy/build.sh)")
    a = ap.parse_args()
    if a.rounds < 1 or a.trials < 1 or min(a.concurrency) < 1:
        ap.error("--rounds, --trials and --concurrency must be >= 1")
    sweep = named(a.sweep, trials=a.trials, duration_s=a.duration)
    n = len(sweep.configs())
    why = "--no-containers" if a.no_containers else docker_missing()
    print(f"sweep {a.sweep}: {n} trials of {a.duration:g} s on a local pool (6 worker processes per trial at once)"
          + ("" if why else ", then the same in containers, each concurrency's two runs back to back "
             "(this host's speed drifts by a quarter within minutes)"))
    print(f"{'at once':>7}{'wall s':>9}{'failed':>8}{'retried':>9}{'trials/min':>12}{'steady trials/min':>19}"
          f"{'cores busy':>12}{'CPU s per trial':>17}")
    rows, boxed, rounds = {}, {}, []
    for i in range(a.rounds):
        this = {}
        for c in a.concurrency:
            r = this[c] = run_local(c, sweep)
            rows.setdefault(c, r)                   # the first round's rows for the ceiling and containers
            print(f"{c:>7}{r.wall_s:>9.1f}{r.failed:>8}{r.retried:>9}{r.overall_tpm:>12.1f}{r.steady_tpm:>19.1f}"
                  f"{r.cores_busy:>12.2f}{r.cpu_per_trial:>17.2f}" + (f"   round {i + 1}" if a.rounds > 1 else ""),
                  flush=True)
            if not why and i == 0:
                boxed[c] = run_containers(c, sweep)
        rounds.append(this)
    print("(cores busy and CPU per trial: the router's, the workers' and the orchestrator's CPU over the steady part)")
    from orchestrator.run.runner import default_workers

    cores = default_workers()               # the cores this process may use
    if 1 in rows:
        print(f"ceiling: one trial at once keeps {rows[1].cores_busy:.2f} of this machine's {cores} cores busy, so "
              f"trials at once reach at most {cores / rows[1].cores_busy:.2f}x its rate, every core busy all the time")
        for c in (c for c in rows if c > 1):
            best = 60 * cores / rows[c].cpu_per_trial
            print(f"  at {c} at once a trial takes {rows[c].cpu_per_trial:.2f} CPU s: every core busy would give "
                  f"{best:.1f} trials/min, {best / rows[1].steady_tpm:.2f}x one at once "
                  f"(measured: {rows[c].steady_tpm / rows[1].steady_tpm:.2f}x, the cores {rows[c].cores_busy / cores:.0%} busy)")
    from orchestrator.run.pool import default_sets
    pool = default_sets()
    if 1 in rows and pool in rows and pool != 2:
        print(f"the default local pool (`gazelab up`: {pool} trials at once here, two per core): "
              f"steady {rows[pool].steady_tpm / rows[1].steady_tpm:.2f}x one trial at once")
    if 1 in rows and len(rounds) > 1:
        import statistics

        for c in (c for c in rows if c > 1):
            ratios = [r[c].steady_tpm / r[1].steady_tpm for r in rounds]
            print(f"{c} vs 1 at once over {len(rounds)} rounds: steady median {statistics.median(ratios):.2f}x "
                  f"(rounds: {', '.join(f'{x:.2f}' for x in ratios)})")
    if 1 in rows and 2 in rows:
        one, two = rows[1], rows[2]
        print(f"scaling 2 vs 1 trial at once: overall {two.overall_tpm / one.overall_tpm:.2f}x, "
              f"steady {two.steady_tpm / one.steady_tpm:.2f}x (target >= 1.8x)" + (" (first round)" if len(rounds) > 1 else ""))
    if why:
        print(f"containers: not measured ({why})")
        return
    print("the same sweep in containers (deploy/compose.yaml: N replicas of each worker kind, 2N of arm), each run "
          "right after the local one of its row")
    print(f"{'at once':>7}{'wall s':>9}{'failed':>8}{'retried':>9}{'trials/min':>12}{'steady trials/min':>19}"
          f"{'vs local':>10}")
    for c, r in boxed.items():
        print(f"{c:>7}{r.wall_s:>9.1f}{r.failed:>8}{r.retried:>9}{r.overall_tpm:>12.1f}{r.steady_tpm:>19.1f}"
              f"{r.steady_tpm / rows[c].steady_tpm:>9.2f}x")
    print("containers vs local processes: the steady rates' ratio, per row (target >= 0.8x)")


if __name__ == "__main__":
    main()
