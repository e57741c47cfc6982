"""Where one trial's wall time goes, by part (issue 21): the physics engine's step, the world's
Python around it, perception, memory, the arms, the gaze, messaging, the driver's runtime, and
start-up (imports, building the services).

Local transport (default): every service runs in this process, so each part is timed by wrapping
its entry points with a clock that counts exclusive time (a part called inside another is taken
out of its caller's share):

  physics engine   the PhysX system's step (robots/sapien_sim/world.py `_physx.step`)
  world            the SAPIEN world's own Python: advance (less the step), start/finish an action,
                   the camera frame, spawning, the ground truth it is asked for
  driver           the sim service around the world: the event clock, the log (robots/runtime.py)
  perception, memory, arms, gaze
                   each service's handling of a message it received (decoding and encoding taken
                   out); gaze also gives its `choose` (the strategy's decision) apart
  messaging        decoding and validating every message received, encoding every one sent
                   (protocol/codec.py), and the local bus delivering them
  collector        the orchestrator's collector (event log, score); "rest" is what no part claims
  start-up         building the trial's services (per trial), and, once per process, importing
                   the modules a trial needs (measured in a fresh interpreter)

Zenoh transport: each service is its own process, so the breakdown is the CPU seconds of each
process (router, sim, perception, memory, arms, gaze) per trial, from /proc, with the trial's wall.

    .venv/bin/python benchmarks/trial.py [--strategy rug] [--transport local|zenoh] [--seed 3]
                                         [--duration 300] [--repeat 3] [--clock wall|cpu] [--json]

The timing wrappers cost about a microsecond a call (one physics step is one call); the
breakdown's total is printed beside an untimed run of the same trial so that cost shows.
`--pairs N` instead runs N local/Zenoh pairs of the same trial and prints their ratio (issue 2).
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
import warnings
from collections import defaultdict
from pathlib import Path

warnings.filterwarnings("ignore")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from protocol.config import STRATEGIES, TASKS, TrialConfig  # noqa: E402
from orchestrator.run.trial import run_local, run_on_workers, wait_for_workers  # noqa: E402

PARTS = ("physics engine", "world", "driver", "perception", "memory", "arms", "gaze", "messaging",
         "collector", "rest", "start-up (build)")
IMPORTS = ("orchestrator.run.trial", "orchestrator.run.services", "robots.sapien_sim.driver",
           "services.perception.service", "services.memory.service", "services.arm.service",
           "services.gaze.service", "services.gaze.models")


class Clock:
    """Exclusive wall time per part: a timed call inside another timed call is the inner part's."""

    def __init__(self, now=time.perf_counter):
        self.now = now
        self.acc: dict[str, float] = defaultdict(float)
        self.calls: dict[str, int] = defaultdict(int)
        self._stack: list[float] = []      # time spent in timed callees, per open call

    def wrap(self, part: str, fn):
        acc, calls, stack, now = self.acc, self.calls, self._stack, self.now

        def timed(*a, **kw):
            t0 = now()
            stack.append(0.0)
            try:
                return fn(*a, **kw)
            finally:
                el = now() - t0
                inner = stack.pop()
                acc[part] += el - inner
                calls[part] += 1
                if stack:
                    stack[-1] += el
        timed.__wrapped__ = fn
        return timed

    def reset(self):
        self.acc.clear()
        self.calls.clear()


class _TimedSystem:
    """The PhysX system with its step timed (a proxy: the pybind object takes no new attributes)."""

    def __init__(self, system, step):
        self._system, self.step = system, step

    def __getattr__(self, name):
        return getattr(self._system, name)


def instrument(clock: Clock) -> None:
    """Wrap the entry points of every part (see the module docstring), once per process."""
    import protocol.codec as codec
    from orchestrator.run import collector, trial
    from robots import runtime
    from robots.sapien_sim import johansson_world, world
    from services.arm import service as arm_service
    from services.gaze import models as gaze_models
    from services.gaze import service as gaze_service
    from services.memory import service as memory_service
    from services.perception import service as perception_service
    from services.runtime import bus, service

    # messaging: the codec wherever it was imported by name, and the local bus's own delivery
    for name in ("encode", "receive"):
        original = getattr(codec, name)
        timed = clock.wrap("messaging", original)
        for mod in list(sys.modules.values()):
            if getattr(mod, name, None) is original:
                setattr(mod, name, timed)
    bus.LocalBus.publish = clock.wrap("messaging", bus.LocalBus.publish)
    bus.LocalBus._deliver = clock.wrap("messaging", bus.LocalBus._deliver)

    # each service's handling of what it receives, by the service's kind
    kind = [(runtime.DriverRuntime, "driver"), (perception_service.PerceptionService, "perception"),
            (memory_service.MemoryService, "memory"), (gaze_service.GazeService, "gaze")]
    original_dispatcher = service.Service._dispatcher

    def dispatcher(self, typ, handler):
        part = next((p for cls, p in kind if isinstance(self, cls)), "arms")
        return clock.wrap(part, original_dispatcher(self, typ, handler))
    service.Service._dispatcher = dispatcher
    for cls in (gaze_models.Unc, gaze_models.RU):
        cls.choose = clock.wrap("gaze choose", cls.choose)

    # the world: its methods, and the physics engine's step inside advance
    for cls in (world.World, johansson_world.JohanssonTaskWorld):
        for name in ("advance", "start_action", "finish_action", "frame", "spawn_object", "landmarks",
                     "true_xy", "hand_xy", "move_head"):
            if hasattr(cls, name):
                setattr(cls, name, clock.wrap("world", getattr(cls, name)))
        init = cls.__init__

        def __init__(self, *a, _init=init, **kw):
            _init(self, *a, **kw)
            self._physx = _TimedSystem(self._physx, clock.wrap("physics engine", self._physx.step))
        cls.__init__ = __init__

    for name in ("_log", "_summary", "_error"):
        setattr(collector.Collector, name, clock.wrap("collector", getattr(collector.Collector, name)))
    trial.build = clock.wrap("start-up (build)", trial.build)
    del arm_service


def import_seconds(repeat: int) -> float:
    """Median seconds a fresh interpreter takes to import what a local trial needs."""
    code = ("import time, warnings; warnings.filterwarnings('ignore'); t = time.perf_counter(); "
            + "; ".join(f"import {m}" for m in IMPORTS) + "; print(time.perf_counter() - t)")
    root = str(Path(__file__).resolve().parents[1])
    out = [float(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=root,
                                check=True).stdout.split()[-1]) for _ in range(repeat)]
    return statistics.median(out)


def breakdown_local(cfg: TrialConfig, repeat: int, cpu: bool = False) -> dict:
    run_local(TrialConfig(**{**cfg.to_dict(), "seed": cfg.seed + 1000, "duration_s": 10}))   # caches
    now = time.process_time if cpu else time.perf_counter
    plain = []
    for _ in range(repeat):                      # untimed: what the wrappers cost shows against it
        t0 = now()
        r = run_local(cfg)
        plain.append(now() - t0)
    clock = Clock(now)
    instrument(clock)
    rows, walls = [], []
    for _ in range(repeat):
        clock.reset()
        t0 = now()
        r = run_local(cfg)
        wall = now() - t0
        walls.append(wall)
        parts = dict(clock.acc)
        parts["gaze"] = parts.get("gaze", 0.0) + parts.get("gaze choose", 0.0)
        parts["rest"] = wall - sum(v for k, v in parts.items() if k in PARTS and k != "rest")
        rows.append(parts)
    med = {p: statistics.median(row.get(p, 0.0) for row in rows) for p in (*PARTS, "gaze choose")}
    return {"strategy": cfg.strategy, "task": cfg.task, "transport": "local", "seed": cfg.seed,
            "duration_s": cfg.duration_s, "repeat": repeat, "clock": "cpu" if cpu else "wall",
            "wall_s": statistics.median(walls), "wall_untimed_s": statistics.median(plain), "parts_s": med,
            "physics_steps": clock.calls.get("physics engine", 0), "objects_placed": r.summary.get("objects_placed"),
            "fixations": r.summary.get("fixations"), "import_s": import_seconds(3)}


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


def breakdown_zenoh(cfg: TrialConfig, repeat: int) -> dict:
    import zenoh

    from orchestrator.run.cluster import LocalCluster
    from services.runtime.bus import ZenohBus

    t_up = time.perf_counter()
    with LocalCluster() as cluster:
        with zenoh.open(cluster.session_config()) as session:
            bus = ZenohBus(session)
            wait_for_workers(bus, cluster.workers, 60, cluster)
            startup = time.perf_counter() - t_up
            run_on_workers(bus, cluster.workers, TrialConfig(**{**cfg.to_dict(), "seed": cfg.seed + 1000,
                                                                 "duration_s": 10}))
            names = list(cluster.procs)
            rows, walls = [], []
            for _ in range(repeat):
                c0 = {n: process_cpu([cluster.procs[n].pid]) for n in names}
                o0 = time.process_time()
                t0 = time.perf_counter()
                r = run_on_workers(bus, cluster.workers, cfg)
                walls.append(time.perf_counter() - t0)
                row = {n: process_cpu([cluster.procs[n].pid]) - c0[n] for n in names}
                row["orchestrator"] = time.process_time() - o0
                rows.append(row)
    med = {n: statistics.median(row[n] for row in rows) for n in rows[0]}
    return {"strategy": cfg.strategy, "task": cfg.task, "transport": "zenoh", "seed": cfg.seed,
            "duration_s": cfg.duration_s, "repeat": repeat, "wall_s": statistics.median(walls),
            "cpu_s_by_process": med, "startup_s": startup, "objects_placed": r.summary.get("objects_placed")}


def show(res: dict) -> None:
    clock = "CPU" if res.get("clock") == "cpu" else "wall"
    print(f"{res['strategy']} {res['task']} seed {res['seed']}, {res['duration_s']:g} s trial, {res['transport']} "
          f"transport: {res['wall_s']:.3f} s {clock} (median of {res['repeat']}); placed {res['objects_placed']}")
    if res["transport"] == "local":
        w = res["wall_s"]
        print(f"  untimed run: {res['wall_untimed_s']:.3f} s (the wrappers cost the difference); "
              f"{res['physics_steps']} physics steps")
        for p in PARTS:
            v = res["parts_s"][p]
            print(f"  {p:<18}{v:>8.3f} s {100 * v / w:>5.1f}%")
        g = res["parts_s"]["gaze choose"]
        print(f"    of gaze, choose {g:.3f} s; physics engine step {1e6 * res['parts_s']['physics engine'] / max(res['physics_steps'], 1):.1f} us a step")
        print(f"  start-up (imports, once per process): {res['import_s']:.3f} s in a fresh interpreter")
        print(f"  trial wall / physics engine: {w / max(res['parts_s']['physics engine'], 1e-9):.2f}")
    else:
        for n, v in res["cpu_s_by_process"].items():
            print(f"  {n:<18}{v:>8.3f} s CPU")
        print(f"  router + workers start-up {res['startup_s']:.2f} s, once per cluster")


def pairs(cfg: TrialConfig, n: int) -> None:
    """Local and Zenoh trials alternate (same config and seed, so the same trial); the ratio is
    the median of the per-pair ratios (issue 2's benchmark)."""
    import zenoh

    from orchestrator.run.cluster import LocalCluster
    from services.runtime.bus import ZenohBus

    run_local(TrialConfig(**{**cfg.to_dict(), "seed": 99, "duration_s": 10}))
    with LocalCluster() as cluster:
        with zenoh.open(cluster.session_config()) as session:
            bus = ZenohBus(session)
            wait_for_workers(bus, cluster.workers, 60, cluster)
            run_on_workers(bus, cluster.workers, TrialConfig(**{**cfg.to_dict(), "seed": 99, "duration_s": 10}))
            local, zen = [], []
            for _ in range(n):
                t0 = time.perf_counter()
                rl = run_local(cfg)
                local.append(time.perf_counter() - t0)
                rz = run_on_workers(bus, cluster.workers, cfg)
                zen.append(rz.summary["wall_s"])
                assert rz.summary["objects_placed"] == rl.summary["objects_placed"]
    ratios = [z / lo for z, lo in zip(zen, local)]
    med = statistics.median
    print(f"local {med(local):.3f} s, zenoh {med(zen):.3f} s per trial; zenoh/local {med(ratios):.2f} "
          f"(median of {n} per-pair ratios, {min(ratios):.2f}-{max(ratios):.2f})")


def main():
    ap = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()),
                                 epilog="Every figure is a median over --repeat trials of the same seed (the "
                                        "same trial): the host is shared, so compare parts within one run.")
    ap.add_argument("--strategy", default="rug", choices=STRATEGIES, help="the gaze strategy (default rug)")
    ap.add_argument("--task", default="pickplace", choices=TASKS, help="the task (default pickplace)")
    ap.add_argument("--transport", default="local", choices=("local", "zenoh"),
                    help="local: one process, timed by part; zenoh: one process per service, CPU by process")
    ap.add_argument("--seed", type=int, default=3, help="the trial's seed (default 3, the issue's profile)")
    ap.add_argument("--duration", type=float, default=300.0, help="simulated seconds (default 300)")
    ap.add_argument("--repeat", type=int, default=3, help="trials timed (the median is printed)")
    ap.add_argument("--clock", default="wall", choices=("wall", "cpu"),
                    help="local: time parts in wall seconds, or in this process's CPU seconds (steadier on a "
                         "loaded host; each reading is then a system call, so the wrappers cost more)")
    ap.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    ap.add_argument("--pairs", type=int, default=0, metavar="N",
                    help="instead: N local/Zenoh pairs of the trial and their wall-time ratio")
    a = ap.parse_args()
    if a.repeat < 1:
        ap.error("--repeat must be >= 1")
    cfg = TrialConfig(strategy=a.strategy, task=a.task, seed=a.seed, duration_s=a.duration)
    if a.pairs:
        pairs(cfg, a.pairs)
        return
    res = breakdown_local(cfg, a.repeat, a.clock == "cpu") if a.transport == "local" else breakdown_zenoh(cfg, a.repeat)
    if a.json:
        print(json.dumps(res))
    else:
        show(res)


if __name__ == "__main__":
    main()
