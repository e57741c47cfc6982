"""Wall seconds of one 300 s trial with each transport, and their ratio (issue 2 targets:
local under 2 s, zenoh/local under 1.3).

Local and Zenoh trials alternate (same config, same seed, so the same trial), so that the
host's speed drifting during the run weighs on both alike; the ratio reported is the median of
the per-pair ratios. `trial` is the trial itself (start command to summary) as the sim
measures it; the Zenoh cluster (router + six worker processes) is started once, as a sweep does,
and its start-up is printed apart.
Run: .venv/bin/python benchmarks/trial.py [--strategy roundrobin] [--repeat 15]
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
import warnings
from pathlib import Path

warnings.filterwarnings("ignore")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from protocol.config import TrialConfig  # noqa: E402
from orchestrator.run.trial import run_local, run_on_workers, wait_for_workers  # noqa: E402


def process_cpu(pids) -> float | None:
    """user + system CPU seconds of these processes so far (Linux /proc), or None."""
    try:
        tck = os.sysconf("SC_CLK_TCK")
        total = 0
        for pid in pids:
            f = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
            total += int(f[11]) + int(f[12])
        return total / tck
    except (OSError, ValueError, IndexError):
        return None


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--strategy", default="roundrobin")
    ap.add_argument("--duration", type=float, default=300.0)
    ap.add_argument("--repeat", type=int, default=15, help="local/zenoh pairs (the host is noisy: medians need many)")
    a = ap.parse_args()
    cfg = TrialConfig(strategy=a.strategy, seed=1, duration_s=a.duration)

    import zenoh

    from orchestrator.run.cluster import LocalCluster
    from services.runtime.bus import ZenohBus, zenoh_config

    run_local(TrialConfig(strategy=a.strategy, seed=99, duration_s=10))      # imports, caches
    t_up = time.perf_counter()
    with LocalCluster() as cluster:
        with zenoh.open(cluster.session_config()) as session:
            bus = ZenohBus(session)
            wait_for_workers(bus, cluster.workers, 60, cluster)
            startup = time.perf_counter() - t_up
            run_on_workers(bus, cluster.workers, TrialConfig(strategy=a.strategy, seed=99, duration_s=10))
            local, zen, total, cpu_local, cpu_zen = [], [], [], [], []
            pids = [p.pid for p in cluster.procs.values()]
            for _ in range(a.repeat):
                t0, c0 = time.perf_counter(), time.process_time()
                rl = run_local(cfg)
                local.append(time.perf_counter() - t0)
                cpu_local.append(time.process_time() - c0)
                t0, c0 = time.perf_counter(), process_cpu(pids)
                rz = run_on_workers(bus, cluster.workers, cfg)
                total.append(time.perf_counter() - t0)
                c1 = process_cpu(pids)
                if c0 is not None and c1 is not None:
                    cpu_zen.append(c1 - c0)
                zen.append(rz.summary["wall_s"])
                assert rz.summary["status"] == "completed", rz.summary
                assert rz.summary["objects_placed"] == rl.summary["objects_placed"]
    med = statistics.median
    ratios = [z / l for z, l in zip(zen, local)]
    print(f"local : {med(local):.3f} s wall per {a.duration:g} s trial (median of {a.repeat}: "
          f"{', '.join(f'{x:.2f}' for x in local)}); placed {rl.summary['objects_placed']}")
    print(f"zenoh : {med(zen):.3f} s wall per trial as the sim measures it ({', '.join(f'{x:.2f}' for x in zen)}); "
          f"{med(total):.3f} s with assignment and collection; router + 6 workers start-up {startup:.2f} s once")
    print(f"ratio zenoh/local: {med(ratios):.2f} (median of per-pair ratios, range {min(ratios):.2f}-{max(ratios):.2f}); "
          f"{med(t / l for t, l in zip(total, local)):.2f} with assignment; "
          f"{min(zen) / min(local):.2f} fastest/fastest")
    if cpu_zen:
        print(f"cpu   : {med(cpu_zen):.3f} s of CPU for the router and six workers per trial, {med(cpu_local):.3f} s "
              f"for the local trial's process; ratio {med(cpu_zen) / med(cpu_local):.2f} (steadier than wall time here)")


if __name__ == "__main__":
    main()
