"""Sweep throughput: simulated seconds per wall second and trials per minute on 1 and 2 workers,
and their ratio (issue 8 targets: the `paper` sweep, 1350 trials of 300 s, in under 15 minutes on
2 cores, with 2 workers at >= 1.8x the rate of 1).

Runs the same short sweep (default: `quick` with 2 trials per strategy, every strategy and the
oracle, 300 s trials) into a fresh temporary store once per worker count. Two rates are printed:
`overall` over the whole run (worker start-up included) and `steady`, from the moment each worker
has stored its first trial to the last trial (start-up excluded: what a 1350-trial sweep sees).
The machine is shared: other processes on its 2 cores slow the 2-worker run most.
Run: .venv/bin/python benchmarks/sweep.py [--sweep quick] [--trials 2] [--duration 300] [--transport local]
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import warnings
from pathlib import Path

warnings.filterwarnings("ignore")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from orchestrator.run.runner import run_sweep  # noqa: E402
from orchestrator.run.sweep import named  # noqa: E402


def measure(sweep, workers: int, transport: str) -> dict:
    with tempfile.TemporaryDirectory() as d:
        out = run_sweep(sweep, str(Path(d) / "bench.db"), workers, transport, progress=False)
    n, wall = out.ran, out.wall_s
    sim_per_trial = out.sim_s / max(1, n - out.failed)
    k = min(workers, n - 1)
    t_first, t_last = out.stored_at[k - 1], out.stored_at[-1]
    steady = (n - k) / (t_last - t_first) if t_last > t_first else float("nan")      # trials per second
    return {"workers": workers, "trials": n, "failed": out.failed, "wall": wall,
            "overall_tpm": 60 * n / wall, "overall_sps": out.sim_s / wall,
            "steady_tpm": 60 * steady, "steady_sps": steady * sim_per_trial}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sweep", default="quick", help="a named sweep (its grid, with --trials per cell)")
    ap.add_argument("--trials", type=int, default=2)
    ap.add_argument("--duration", type=float, default=300.0)
    ap.add_argument("--transport", choices=("local", "zenoh"), default="local")
    a = ap.parse_args()
    sweep = named(a.sweep, trials=a.trials, duration_s=a.duration)
    rows = [measure(sweep, w, a.transport) for w in (1, 2)]
    print(f"sweep {a.sweep}: {rows[0]['trials']} trials of {a.duration:g} s, transport {a.transport}")
    print(f"{'workers':>7}{'wall s':>9}{'failed':>8}{'trials/min':>12}{'sim s/wall s':>14}"
          f"{'steady trials/min':>19}{'steady sim s/wall s':>21}")
    for r in rows:
        print(f"{r['workers']:>7}{r['wall']:>9.1f}{r['failed']:>8}{r['overall_tpm']:>12.1f}{r['overall_sps']:>14.0f}"
              f"{r['steady_tpm']:>19.1f}{r['steady_sps']:>21.0f}")
    one, two = rows
    print(f"scaling 2 vs 1 worker: overall {two['overall_tpm'] / one['overall_tpm']:.2f}x, "
          f"steady {two['steady_tpm'] / one['steady_tpm']:.2f}x (target >= 1.8x)")
    paper = 1350
    print(f"the paper sweep ({paper} trials of 300 s) at the steady 2-worker rate: "
          f"{paper / two['steady_tpm']:.1f} min (target < 15 min)"
          + ("" if a.duration == 300 else "  [rate measured on shorter trials: not comparable]"))


if __name__ == "__main__":
    main()
