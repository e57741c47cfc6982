"""Benchmark: wall seconds of one trial against each driver, the same configuration otherwise.

The services are the same; only the sim role's driver differs: `sapien` (PhysX rigid bodies at
120 Hz, quiet stretches skipped) or `kinematic` (robots/kinematic/, no physics engine). Runs
each strategy's trial for each seed on the local bus, one after the other, and prints the
median wall time per driver and strategy, the sim role's share measured by timing the driver's
own message handlers, and the ratio. The drivers' trials are not the same trial (contacts and
falls differ), so their placed counts differ too: they are printed, not compared.

    .venv/bin/python benchmarks/drivers.py [--strategies roundrobin,rug] [--seeds 3] [--duration 300]
"""
from __future__ import annotations

import argparse
import statistics
import time

from orchestrator.run import services
from orchestrator.run.trial import run_local
from protocol.config import TrialConfig


def timed_build():
    """orchestrator.run.services.build, with the sim role's handlers timed (wall seconds)."""
    spent = {"sim": 0.0}
    build = services.build

    def wrapped(role, *a, **kw):
        svc = build(role, *a, **kw)
        if role == "sim":
            inner = svc._dispatcher

            def dispatcher(typ, handler):
                def timed(msg):
                    t0 = time.perf_counter()
                    try:
                        handler(msg)
                    finally:
                        spent["sim"] += time.perf_counter() - t0
                return inner(typ, timed)
            svc._dispatcher = dispatcher
        return svc
    return wrapped, spent


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--strategies", default="roundrobin,rug")
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--duration", type=float, default=300.0)
    args = p.parse_args()
    import orchestrator.run.trial as trial_mod
    for driver in ("sapien", "kinematic"):        # imports and first-call costs out of the figures
        run_local(TrialConfig(duration_s=10, driver=driver))
    print(f"{'strategy':<11} {'driver':<10} {'wall s':>8} {'sim role s':>10} {'placed':>7}   (median of {args.seeds} seeds, "
          f"{args.duration:g} s trials)")
    for strategy in args.strategies.split(","):
        med = {}
        for driver in ("sapien", "kinematic"):
            walls, sims, placed = [], [], []
            for seed in range(1, args.seeds + 1):
                wrapped, spent = timed_build()
                trial_mod.build = wrapped
                try:
                    t0 = time.perf_counter()
                    res = run_local(TrialConfig(strategy=strategy, seed=seed, duration_s=args.duration, driver=driver))
                    walls.append(time.perf_counter() - t0)
                finally:
                    trial_mod.build = services.build
                sims.append(spent["sim"])
                placed.append(res.summary.get("objects_placed"))
                assert res.summary["status"] == "completed", res.summary
            med[driver] = statistics.median(walls), statistics.median(sims)
            print(f"{strategy:<11} {driver:<10} {med[driver][0]:>8.2f} {med[driver][1]:>10.3f} {str(placed):>7}")
        print(f"{strategy:<11} {'ratio':<10} {med['sapien'][0] / med['kinematic'][0]:>7.2f}x "
              f"{med['sapien'][1] / max(med['kinematic'][1], 1e-9):>9.1f}x")


if __name__ == "__main__":
    main()
