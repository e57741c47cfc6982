"""Where the cores go idle when trials run side by side: the kernel's wake-ups, from `perf sched`.

Issue 10 asks two trials at once on a local pool to reach 1.8x the rate of one. On the 2-vCPU
host they reach 1.35-1.63x (benchmarks/scale.py) with about a fifth of the two cores idle. This
script shows what that idle time is. It runs a sweep on a local pool (`concurrency` trials at
once, as benchmarks/scale.py does), records the scheduler's events for `--record` seconds while
the sweep is in its steady part, and prints, from the sched_switch / sched_waking /
sched_migrate_task events:

* the CPU time spent idle, and how much of it a CPU was idle while a runnable thread waited in
  another CPU's run queue (work the kernel did not move to the idle core);
* those episodes by length (a 4 ms scheduler tick bounds the periodic rebalancing);
* which threads waited, and behind which running thread, for the longest total.

Needs `perf` (Debian's linux-perf) and the right to record scheduler tracepoints (root, or
kernel.perf_event_paranoid <= 1).

    .venv/bin/python benchmarks/wake.py [--concurrency 2] [--record 5] [--trials 4] [--delay 8]
"""
from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import time
import warnings
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

warnings.filterwarnings("ignore")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

EVENT = re.compile(r"\[(\d+)\]\s+([\d.]+):\s+(\S+):\s+(.*)")
EPISODE_BINS_US = (0, 50, 200, 1000, 4000, float("inf"))


@dataclass
class WakeStats:
    seconds: float = 0.0                    # span of the trace
    cpus: int = 0
    idle_s: float = 0.0                     # CPU-seconds idle
    idle_with_waiter_s: float = 0.0         # CPU-seconds idle while another CPU had a runnable thread queued
    all_idle_s: float = 0.0                 # seconds with every CPU idle
    episodes_us: list[float] = field(default_factory=list)      # lengths of idle-with-waiter stretches
    pairs: dict = field(default_factory=lambda: defaultdict(float))   # (waiting, running) -> seconds


def _int(pattern: str, text: str) -> int:
    return int(re.search(pattern, text)[1])


def idle_with_waiters(lines, name_of=lambda tid, comm: comm, cpus: int = 0) -> WakeStats:
    """Replay `perf script -F cpu,time,event,trace` lines of sched_switch, sched_waking and
    sched_migrate_task: which thread runs on each CPU (0 = idle) and which runnable threads
    wait in each CPU's queue, and sum the time a CPU is idle while another's queue is not
    empty. `name_of(tid, comm)` names a thread in the table of pairs; `cpus`: how many CPUs
    the machine has (others are added as their events appear)."""
    s = WakeStats()
    running: dict[int, int] = {c: 0 for c in range(cpus)}
    queued: dict[int, set[int]] = defaultdict(set)
    comm: dict[int, str] = {0: "idle"}
    t_first = t_last = None
    episode_start = pair_start = None
    pair_key = None
    for line in lines:
        m = EVENT.match(line)
        if not m:
            continue
        cpu, t, event, trace = int(m[1]), float(m[2]), m[3], m[4]
        running.setdefault(cpu, 0)
        if t_last is not None:
            dt = t - t_last
            idle = [c for c, tid in running.items() if tid == 0]
            s.idle_s += dt * len(idle)
            if len(idle) == len(running):
                s.all_idle_s += dt
            for c in idle:
                if any(queued[o] for o in running if o != c):
                    s.idle_with_waiter_s += dt
        t_first = t if t_first is None else t_first
        t_last = t
        if event == "sched:sched_switch":
            prev, nxt = _int(r"prev_pid=(\d+)", trace), _int(r"next_pid=(\d+)", trace)
            comm[prev] = re.search(r"prev_comm=(.*?) prev_pid=", trace)[1]
            comm[nxt] = re.search(r"next_comm=(.*?) next_pid=", trace)[1]
            queued[cpu].discard(nxt)
            if prev and re.search(r"prev_state=(\S+)", trace)[1].startswith("R"):      # preempted: still runnable
                queued[cpu].add(prev)
            running[cpu] = nxt
        elif event == "sched:sched_waking":
            tid, target = _int(r" pid=(\d+)", trace), _int(r"target_cpu=(\d+)", trace)
            comm[tid] = re.match(r"comm=(.*?) pid=", trace)[1]
            running.setdefault(target, 0)
            if running[target] != tid:
                for q in queued.values():
                    q.discard(tid)
                queued[target].add(tid)
        elif event == "sched:sched_migrate_task":
            tid = _int(r" pid=(\d+)", trace)
            src, dst = _int(r"orig_cpu=(\d+)", trace), _int(r"dest_cpu=(\d+)", trace)
            if tid in queued[src]:
                queued[src].discard(tid)
                queued[dst].add(tid)
        # the current idle-with-waiter stretch, and whom it is spent on
        key = None
        for c, tid in running.items():
            other = next((o for o in running if o != c and queued[o]), None) if tid == 0 else None
            if other is not None:
                waiting = ",".join(sorted(name_of(w, comm.get(w, "?")) for w in queued[other]))
                key = (waiting, name_of(running[other], comm.get(running[other], "?")))
                break
        if key != pair_key:
            if pair_key is not None:
                s.pairs[pair_key] += t - pair_start
            pair_key, pair_start = key, t
        if key is not None and episode_start is None:
            episode_start = t
        elif key is None and episode_start is not None:
            s.episodes_us.append((t - episode_start) * 1e6)
            episode_start = None
    s.seconds = (t_last - t_first) if t_first is not None else 0.0
    s.cpus = len(running)
    return s


# -- recording ----------------------------------------------------------------------------------
def thread_names() -> dict[int, str]:
    """tid -> `role` of every thread of this machine's gazelab router and workers (from their
    command lines: `serve KIND --id ID`, `router`); other threads are left out."""
    names = {}
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            argv = Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace").split("\0")
            tids = os.listdir(f"/proc/{pid}/task")
        except OSError:
            continue
        if "orchestrator.cli" not in argv:
            continue
        if "serve" in argv:
            wid = argv[argv.index("--id") + 1] if "--id" in argv else argv[argv.index("serve") + 1]
            role = wid.rsplit("-", 2)[0]                # sim-1-<pid>-<port> -> sim-1
        elif "router" in argv:
            role = "router"
        else:
            continue
        for tid in tids:
            names[int(tid)] = role
    return names


def perf_problem() -> str | None:
    """Why scheduler events cannot be recorded here, or None."""
    if shutil.which("perf") is None:
        return "no `perf` on PATH (Debian: apt install linux-perf)"
    with tempfile.TemporaryDirectory() as d:
        r = subprocess.run(["perf", "sched", "record", "-o", f"{d}/probe", "--", "true"], capture_output=True, text=True)
    if r.returncode != 0:
        return ("`perf sched record` is not allowed here (run as root, or set kernel.perf_event_paranoid <= 1): "
                + (r.stderr.strip().splitlines() or ["no output"])[-1])
    return None


def record(seconds: float, out: str) -> None:
    subprocess.run(["perf", "sched", "record", "-o", out, "--", "sleep", str(seconds)],
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True)


def events(path: str) -> list[str]:
    return subprocess.run(["perf", "script", "-i", path, "-F", "cpu,time,event,trace"],
                          capture_output=True, text=True, check=True).stdout.splitlines()


def report(s: WakeStats, top: int = 12) -> str:
    lines = [f"{s.seconds:.1f} s on {s.cpus} CPUs: idle {s.idle_s:.2f} CPU-s "
             f"({100 * s.idle_s / max(1e-9, s.seconds * s.cpus):.0f}% of the cores); of it, with a runnable thread "
             f"queued on another CPU {s.idle_with_waiter_s:.2f} CPU-s "
             f"({100 * s.idle_with_waiter_s / max(1e-9, s.idle_s):.0f}% of the idle time); every CPU idle {s.all_idle_s:.3f} s",
             "idle-with-waiter stretches by length:"]
    for lo, hi in zip(EPISODE_BINS_US, EPISODE_BINS_US[1:]):
        sel = [e for e in s.episodes_us if lo <= e < hi]
        label = f"{lo:g}-{hi:g} us" if hi != float("inf") else f">= {lo:g} us"
        lines.append(f"  {label:>14}: {len(sel):6d} stretches, {sum(sel) / 1e6:6.3f} s")
    lines.append("longest totals: waiting [threads] behind [running thread]")
    for (waiting, behind), sec in sorted(s.pairs.items(), key=lambda kv: -kv[1])[:top]:
        lines.append(f"  {sec:6.3f} s  [{waiting}] behind [{behind}]")
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--concurrency", type=int, default=2, help="trials at once on the local pool")
    ap.add_argument("--sweep", default="quick", help="a named sweep (its grid, with --trials per cell)")
    ap.add_argument("--trials", type=int, default=4, help="trials per cell")
    ap.add_argument("--duration", type=float, default=300.0, help="simulated seconds per trial")
    ap.add_argument("--delay", type=float, default=8.0, help="seconds from the sweep's start to the recording "
                    "(past the workers' start-up)")
    ap.add_argument("--record", type=float, default=5.0, help="seconds of scheduler events to record")
    a = ap.parse_args()
    if a.concurrency < 1 or a.record <= 0 or a.delay < 0:
        ap.error("--concurrency must be >= 1, --record > 0 and --delay >= 0")
    problem = perf_problem()
    if problem:
        print(f"wake.py: {problem}", file=sys.stderr)
        return 2
    from orchestrator.run.sweep import named
    from scale import run_local

    sweep = named(a.sweep, trials=a.trials, duration_s=a.duration)
    result = {}
    runner = threading.Thread(target=lambda: result.setdefault("rate", run_local(a.concurrency, sweep)), daemon=True)
    with tempfile.TemporaryDirectory() as d:
        runner.start()
        time.sleep(a.delay)
        names = thread_names()
        if not runner.is_alive():
            print("wake.py: the sweep ended before the recording began; give more --trials or a shorter --delay",
                  file=sys.stderr)
            return 2
        record(a.record, f"{d}/sched.data")
        runner.join()
        lines = events(f"{d}/sched.data")

    def name_of(tid, comm):
        return f"{names[tid]}/{comm}" if tid in names else ("idle" if tid == 0 else "other")

    rate = result.get("rate")
    print(f"sweep {a.sweep}, {a.concurrency} trial(s) at once on a local pool: "
          + (f"{rate.steady_tpm:.1f} steady trials/min" if rate else "the sweep failed"))
    print(report(idle_with_waiters(lines, name_of, cpus=os.cpu_count() or 0)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
