"""Wall seconds of one 300 s trial with each transport, and their ratio (issue 2 targets:
local under 2 s, zenoh/local under 1.3).

`trial` is the trial itself (start command to summary) as the sim measures it; for zenoh,
`with start-up` adds starting the router and six worker processes, which a sweep pays once.
Run: .venv/bin/python benchmarks/trial.py [--strategy roundrobin] [--repeat 3]
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
import warnings
from pathlib import Path

warnings.filterwarnings("ignore")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from protocol.config import TrialConfig  # noqa: E402
from orchestrator.trial import run_local, run_on_workers, wait_for_workers  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--strategy", default="roundrobin")
    ap.add_argument("--duration", type=float, default=300.0)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    cfg = TrialConfig(strategy=a.strategy, seed=1, duration_s=a.duration)

    run_local(TrialConfig(strategy=a.strategy, seed=99, duration_s=10))      # imports, caches
    local = []
    for i in range(a.repeat):
        t0 = time.perf_counter()
        r = run_local(cfg)
        local.append(time.perf_counter() - t0)
    print(f"local : {statistics.median(local):.3f} s wall per {a.duration:g} s trial "
          f"(median of {a.repeat}: {', '.join(f'{x:.3f}' for x in local)}); placed {r.summary['objects_placed']}")

    import zenoh

    from orchestrator.cluster import LocalCluster
    from services.runtime.bus import ZenohBus, zenoh_config

    t_up = time.perf_counter()
    with LocalCluster() as cluster:
        with zenoh.open(zenoh_config(connect=cluster.endpoint)) as session:
            bus = ZenohBus(session)
            wait_for_workers(session, cluster.workers, 60, cluster)
            startup = time.perf_counter() - t_up
            zen, zen_total = [], []
            for i in range(a.repeat):
                t0 = time.perf_counter()
                r = run_on_workers(session, bus, cluster.workers, cfg)
                zen_total.append(time.perf_counter() - t0)
                zen.append(r.summary["wall_s"])
                assert r.summary["status"] == "completed", r.summary
    zl, zt = statistics.median(zen), statistics.median(zen_total)
    print(f"zenoh : {zl:.3f} s wall per trial (sim-measured; {zt:.3f} s with assignment and collection); "
          f"router + 6 workers start-up {startup:.2f} s once; placed {r.summary['objects_placed']}")
    print(f"ratio zenoh/local: {zl / statistics.median(local):.2f} (trial), "
          f"{zt / statistics.median(local):.2f} (with assignment), "
          f"{(zt + startup) / statistics.median(local):.2f} (including start-up of a fresh cluster)")


if __name__ == "__main__":
    main()
