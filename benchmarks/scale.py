"""Scale of a sweep on a worker pool: trials per minute with 1, 2 and 4 trials at once in a local
pool (`gazelab up`'s: a loopback router and six `gazelab serve` processes per trial at once, not
pinned), and the ratio of 2 to 1 (issue 10 target: >= 1.8x). The same sweep in containers, and
its ratio to the local pool (target >= 0.8x), is `measure_containers` (deploy/compose.yaml).

The same short sweep (default: `quick` with 4 trials per strategy, every strategy and the oracle,
300 s trials) runs into a fresh temporary store once per concurrency. Two rates: `overall` over
the whole run (from when the pool's router listens: most of the workers' start-up included) and `steady`, from the moment each of the trials at
once has stored its first to the last trial (start-up excluded: what a long sweep sees). The
machine is shared: other processes on its cores slow the runs with more trials at once most.
Run: .venv/bin/python benchmarks/scale.py [--sweep quick] [--trials 4] [--duration 300] [--concurrency 1 2 4]
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import warnings
from dataclasses import dataclass
from pathlib import Path

warnings.filterwarnings("ignore")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from orchestrator.sweep import named  # noqa: E402


@dataclass
class Rate:
    concurrency: int
    trials: int
    failed: int
    retried: int
    wall_s: float
    overall_tpm: float          # trials per minute, start-up included
    steady_tpm: float           # trials per minute once every trial slot has stored its first trial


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
    from orchestrator.cluster import LocalCluster
    from orchestrator.pool import POOL_LEASE_MS, run_pool_sweep
    from orchestrator.security import client_auth

    with tempfile.TemporaryDirectory() as d, LocalCluster(lease_ms=POOL_LEASE_MS, cpu=None, sets=concurrency) as pool:
        out = run_pool_sweep(sweep, str(Path(d) / "bench.db"), pool.endpoint,
                             auth=client_auth(pool.secrets, "orchestrator"), concurrency=concurrency,
                             progress=False, check=pool.supervise)
    return rate_of(out, concurrency)


def measure_local(concurrency: int, sweep=None, trials: int = 4, duration_s: float = 300.0) -> float:
    """Steady trials per minute of `sweep` (default: quick, `trials` per cell) with `concurrency`
    trials at once in a local pool."""
    sweep = sweep or named("quick", trials=trials, duration_s=duration_s)
    return run_local(concurrency, sweep).steady_tpm


# -- containers ---------------------------------------------------------------------------------
# measure_containers(concurrency, sweep=None, trials=4, duration_s=300.0) -> steady trials per
# minute of the same sweep on deploy/compose.yaml with `concurrency` replicas of each worker kind
# (two of arm). Written with the compose file (deploy/, docs/deploy.md); until then None, and
# main() prints the local pool only.
measure_containers = None


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sweep", default="quick", help="a named sweep (its grid, with --trials per cell)")
    ap.add_argument("--trials", type=int, default=4, help="trials per cell")
    ap.add_argument("--duration", type=float, default=300.0, help="simulated seconds per trial")
    ap.add_argument("--concurrency", type=int, nargs="+", default=[1, 2, 4], help="trials at once to measure")
    a = ap.parse_args()
    sweep = named(a.sweep, trials=a.trials, duration_s=a.duration)
    n = len(sweep.configs())
    print(f"sweep {a.sweep}: {n} trials of {a.duration:g} s on a local pool (6 worker processes per trial at once)")
    print(f"{'at once':>7}{'wall s':>9}{'failed':>8}{'retried':>9}{'trials/min':>12}{'steady trials/min':>19}")
    rows = {}
    for c in a.concurrency:
        r = rows[c] = run_local(c, sweep)
        print(f"{c:>7}{r.wall_s:>9.1f}{r.failed:>8}{r.retried:>9}{r.overall_tpm:>12.1f}{r.steady_tpm:>19.1f}", flush=True)
    if 1 in rows and 2 in rows:
        one, two = rows[1], rows[2]
        print(f"scaling 2 vs 1 trial at once: overall {two.overall_tpm / one.overall_tpm:.2f}x, "
              f"steady {two.steady_tpm / one.steady_tpm:.2f}x (target >= 1.8x)")
    if measure_containers is not None:
        for c in a.concurrency:
            tpm = measure_containers(c, sweep)
            print(f"containers, {c} at once: {tpm:.1f} steady trials/min, {tpm / rows[c].steady_tpm:.2f}x the local "
                  "pool (target >= 0.8x)")
    else:
        print("containers: not measured here (measure_containers is not written yet)")


if __name__ == "__main__":
    main()
