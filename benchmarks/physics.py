"""Benchmark: wall time of the SAPIEN world for 300 sim-seconds of pick & place on both arms.

Each arm repeats moveToObject (nearest object on its side, belief = truth + 3 mm noise),
graspObject, moveToContainer, releaseObject, with Sec. 3.1 durations; five objects are kept
on the table (a new one spawns when one is placed or lost). Run busy (actions back to back)
and with a 2.65 s gaze pause (Sec. 5.3: decide + saccade) before each action.

    .venv/bin/python benchmarks/physics.py [--sim 300] [--seed 0]
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from robots.description import load_robot
from robots.sapien_sim.world import World

CYCLE = ("moveToObject", "graspObject", "moveToContainer", "releaseObject")


def run(sim_s: float, seed: int, pause: float) -> dict:
    robot = load_robot()
    rng = np.random.default_rng(seed)
    w = World(robot, 0.01, np.random.default_rng(seed + 1))
    for _ in range(5):
        w.spawn_object()
    step = {"left": 0, "right": 0}
    target: dict[str, str | None] = {"left": None, "right": None}
    due: dict[str, float] = {}
    pausing = {"left": False, "right": False}
    counts = {"placed": 0, "fallen": 0, "grasps": 0, "grasped": 0}

    def start(arm: str) -> None:
        action = CYCLE[step[arm]]
        lm, xy = None, None
        if action == "moveToObject":
            mine = [(lid, c) for lid, k, c in w.landmarks() if k == "object" and robot.arms[arm].reaches(c)
                    and lid not in target.values()]
            if not mine:
                action = "noAction"
            else:
                hand = w.hand_xy(arm)
                lm, c = min(mine, key=lambda m: np.hypot(*(m[1][:2] - hand)))
                xy = c[:2] + rng.normal(0, 0.003, 2)
                target[arm] = lm
        elif action == "graspObject":
            lm = target[arm]
        elif action == "moveToContainer":
            lm = robot.arms[arm].container
            xy = w.true_xy(lm) + rng.normal(0, 0.003, 2)
        mean, sd = robot.actions[action]
        d = 1.0 if action == "noAction" else max(rng.normal(mean, sd), robot.min_duration)
        w.start_action(arm, action, d, xy, lm)
        due[arm] = w.time + d

    t0 = time.perf_counter()
    for arm in ("left", "right"):
        start(arm)
    while True:
        arm = min(due, key=due.get)
        if due[arm] > sim_s:
            break
        for e in w.advance(due[arm]):
            counts[e["kind"]] += 1
            w.spawn_object()
        r = w.finish_action(arm)
        if pausing[arm]:
            pausing[arm] = False
            start(arm)
            continue
        if r["action"] == "graspObject":
            counts["grasps"] += 1
            counts["grasped"] += r["outcome"] == "success"
        if r["action"] != "noAction":
            ok = r["outcome"] == "success" or r["action"] in ("moveToContainer", "releaseObject")
            step[arm] = (step[arm] + 1) % len(CYCLE) if ok else 0
            if step[arm] == 0:
                target[arm] = None
        if pause > 0 and not pausing[arm]:              # the arm waits for a fixation first
            pausing[arm] = True
            w.start_action(arm, "noAction", pause, None, None)
            due[arm] = w.time + pause
        else:
            pausing[arm] = False
            start(arm)
    for e in w.advance(sim_s):
        counts[e["kind"]] += 1
    wall = time.perf_counter() - t0
    return {"wall_s": wall, "sim_s": w.time, "steps_simulated": w.steps_simulated,
            "steps_skipped": w.steps_skipped, **counts}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sim", type=float, default=300.0, help="sim seconds")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    hz = load_robot().physics_rate_hz
    for name, pause in (("busy", 0.0), ("gaze pauses 2.65 s", 2.65)):
        r = run(args.sim, args.seed, pause)
        print(f"{name:>20}: {r['wall_s']:.2f} s wall for {r['sim_s']:.0f} sim s at {hz} Hz; "
              f"steps simulated {r['steps_simulated']}, skipped {r['steps_skipped']}; "
              f"placed {r['placed']}, fallen {r['fallen']}, grasps {r['grasped']}/{r['grasps']}")


if __name__ == "__main__":
    main()
