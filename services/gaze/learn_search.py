"""Offline learning of the visual search's probabilities (Sec. 4.3, Eq. 9), in the simulator.

Owns the procedure behind data/search-v1.json:

* P(obj_new | vm_ms): short trials of the simulated world (all services in this process, a
  baseline gaze strategy, visual search off) at each of the paper's FoVs; at every fixation's
  end, for each arm, the number n of objects in visual memory it may reach for (belief mean in
  its reach, not held: what `models.arm_view` counts) against whether the world holds an
  object on its side (not held) that memory does not. P = (new + 1) / (samples + 2) per (FoV, n)
  (Laplace's rule: a count never met gives 1/2, not 0/0).
* P(obj_seeing | p_vs, obj_new): objects placed as the simulator spawns them (uniform over the
  arm's side of the spawn region), seen or not through the camera model (`robots.camera`) when
  fixating each search region, for each FoV.
"""
from __future__ import annotations

import time
from typing import Callable

import numpy as np

from protocol import keys
from protocol.codec import decode, encode, receive
from protocol.config import TrialConfig
from protocol.messages import ARMS, make
from robots.description import Robot
from services.gaze.search import MAX_COUNT, PAPER_FOVS, REGION_GRID, SearchModel, in_view, search_regions
from services.memory import particle_filter as pf

SEARCH_VERSION = 1
TRIAL_STRATEGY = "roundrobin"   # the baseline whose memory the counts come from
TRIALS_PER_FOV = 4              # seeds seed+1 .. seed+4
TRIAL_DURATION_S = 300.0        # Sec. 1.2: the trials the model is used in
SEE_SAMPLES = 20_000            # spawn positions per side for P(obj_seeing)


def count_frames(config: TrialConfig, robot: Robot) -> np.ndarray:
    """One trial's (n objects in memory reachable by the arm, an unseen object on its side) pairs,
    one per arm per fixation: (samples, 2) int."""
    from orchestrator.collector import Collector
    from orchestrator.services import ROLES, build
    from orchestrator.trial import new_trial_id
    from services.runtime.bus import LocalBus

    tid = new_trial_id()
    bus = LocalBus()
    col = Collector(bus, tid)
    services = [build(role, tid, config, bus, robot) for role in ROLES]
    sim = services[0]
    held: dict[str, str | None] = {a: None for a in ARMS}
    rows: list[tuple[int, int]] = []

    def on_arm(key, payload):
        m = decode(payload)
        held[m["arm"]] = m.get("held")

    def on_beliefs(key, payload):
        bel = receive(payload, "beliefs")
        if not bel["frame"] or sim.world is None:
            return
        known = {b["id"]: pf.mean(b["particles"]) for b in bel["landmarks"] if b["kind"] == "object"}
        world = [(i, xyz) for i, kind, xyz in sim.world.landmarks() if kind == "object"]   # not held
        for side in ARMS:
            arm = robot.arms[side]
            n = sum(1 for i, m in known.items() if i != held[side] and arm.reaches(m))
            unseen = any(i not in known and arm.reaches(xyz) for i, xyz in world)
            rows.append((n, int(unseen)))

    for a in ARMS:
        bus.subscribe(keys.arm_command(tid, a), on_arm)
    bus.subscribe(keys.beliefs(tid, keys.frame_tags()), on_beliefs)
    for s in services:
        s.attach()
    bus.publish(keys.control(tid), encode(make("control", command="start")))
    bus.drain(stop=lambda: col.finished)
    for s in services:
        s.detach()
    if col.summary is None or col.summary["status"] != "completed":
        raise RuntimeError(f"learning trial {config.strategy} seed {config.seed} fov {config.fov} did not complete: "
                           f"{col.fatal or (col.summary or {}).get('error')}")
    return np.array(rows, dtype=int).reshape(-1, 2)


def p_seeing(robot: Robot, fov, rng: np.random.Generator, n: int = SEE_SAMPLES) -> dict[str, np.ndarray]:
    """Per side, per search region (K,): the fraction of objects spawned on that side (uniform over
    spawn_x x its |y| range, at object height) that the camera sees fixating the region."""
    o = robot.objects
    z = robot.landmark_height("object")
    out = {}
    for side, pts in search_regions(robot).items():
        sgn = 1.0 if robot.arms[side].reach_y[1] > 0 else -1.0
        objs = np.column_stack([rng.uniform(*o.spawn_x, n), sgn * rng.uniform(*o.spawn_y, n), np.full(n, z)])
        out[side] = np.array([in_view(robot, fov, p, objs).mean() for p in pts])
    return out


def learn_search(robot: Robot, seed: int = 0, trials: int = TRIALS_PER_FOV, duration_s: float = TRIAL_DURATION_S,
                 fovs=PAPER_FOVS, progress: Callable[[int, int], None] | None = None) -> SearchModel:
    """Learn both probabilities of Eq. (9) for each FoV; deterministic in seed."""
    t0 = time.perf_counter()
    fovs = [tuple(map(float, f)) for f in fovs]
    total, done = len(fovs) * trials, 0
    p_new = np.zeros((len(fovs), MAX_COUNT + 1))
    samples = np.zeros((len(fovs), MAX_COUNT + 1), dtype=int)
    new = np.zeros((len(fovs), MAX_COUNT + 1), dtype=int)
    p_see = {side: [] for side in ARMS}
    rng = np.random.default_rng(seed)
    for f, fov in enumerate(fovs):
        for k in range(trials):
            cfg = TrialConfig(strategy=TRIAL_STRATEGY, fov=fov, seed=seed + 1 + k, duration_s=duration_s,
                              visual_search="off")
            rows = count_frames(cfg, robot)
            n = np.minimum(rows[:, 0], MAX_COUNT)
            samples[f] += np.bincount(n, minlength=MAX_COUNT + 1)
            new[f] += np.bincount(n, weights=rows[:, 1], minlength=MAX_COUNT + 1).astype(int)
            done += 1
            if progress is not None:
                progress(done, total)
        p_new[f] = (new[f] + 1) / (samples[f] + 2)
        for side, v in p_seeing(robot, fov, rng).items():
            p_see[side].append(v)
    meta = {
        "version": SEARCH_VERSION, "made_by": "services.gaze.learn_search.learn_search", "seed": int(seed),
        "p_new": {"how": f"{trials} trials per FoV of {duration_s:g} s, strategy {TRIAL_STRATEGY}, visual search "
                         "off, seeds seed+1..seed+trials; per arm per fixation: objects in memory it may reach "
                         "for vs an object on its side not in memory; (new + 1) / (samples + 2)",
                  "samples": samples.tolist(), "new": new.tolist(), "count_bins": f"0..{MAX_COUNT - 1}, {MAX_COUNT}+"},
        "p_see": {"how": f"{SEE_SAMPLES} spawn positions per side and FoV, seen through robots.camera "
                         "fixating each region", "samples": SEE_SAMPLES},
        "region_grid": list(REGION_GRID),
        "robot": {"name": robot.name, "version": robot.version}, "robot_sha256": robot.sha256,
    }
    model = SearchModel(np.array(fovs), p_new, {s: np.array(v) for s, v in p_see.items()},
                        search_regions(robot), meta)
    model.meta["learn_seconds"] = round(time.perf_counter() - t0, 2)
    return model


def main() -> None:
    """Regenerate the shipped search model with the defaults."""
    from robots.description import load_robot
    from services.gaze.search import DEFAULT_PATH
    model = learn_search(load_robot())
    DEFAULT_PATH.parent.mkdir(parents=True, exist_ok=True)
    model.save(DEFAULT_PATH)
    print(f"wrote {DEFAULT_PATH} in {model.meta['learn_seconds']} s")


if __name__ == "__main__":
    main()
