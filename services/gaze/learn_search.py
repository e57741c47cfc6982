"""Offline learning of the visual search's probabilities (Sec. 4.3, Eq. 9), in the simulator.

Owns the procedure behind data/search-v1.json:

* P(obj_new | vm_ms): short trials of the simulated world (a baseline gaze strategy, visual
  search off) at each of the paper's FoVs; at every fixation's end, for each arm, the number n
  of objects in visual memory it may reach for (belief mean in its reach, not held: what
  `models.arm_view` counts) against whether the world holds an object on its side (not held)
  that memory does not. The trials are run by whoever calls (`count`: a config -> its counted
  rows; the orchestrator's `orchestrator/run/search_trials.py` runs them in this process); this
  module turns the rows into P = (new + 1) / (samples + 2) per (FoV, n) (Laplace's rule: a
  count never met gives 1/2, not 0/0).
* P(obj_seeing | p_vs, obj_new): objects placed as the simulator spawns them (uniform over the
  arm's side of the spawn region), seen or not through the camera model (`robots.camera`) when
  fixating each search region, for each FoV.
"""
from __future__ import annotations

import time
from typing import Callable

import numpy as np

from protocol.config import TrialConfig
from protocol.messages import ARMS
from robots.description import Robot
from services.gaze.search import MAX_COUNT, PAPER_FOVS, REGION_GRID, SearchModel, in_view, search_regions

SEARCH_VERSION = 1
TRIAL_STRATEGY = "roundrobin"   # the baseline whose memory the counts come from
TRIALS_PER_FOV = 4              # seeds seed+1 .. seed+4
TRIAL_DURATION_S = 300.0        # Sec. 1.2: the trials the model is used in
SEE_SAMPLES = 20_000            # spawn positions per side for P(obj_seeing)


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


def learn_search(robot: Robot, count: Callable[[TrialConfig], np.ndarray], seed: int = 0,
                 trials: int = TRIALS_PER_FOV, duration_s: float = TRIAL_DURATION_S,
                 fovs=PAPER_FOVS, progress: Callable[[int, int], None] | None = None) -> SearchModel:
    """Learn both probabilities of Eq. (9) for each FoV; deterministic in seed. `count(config)`
    runs one learning trial and returns its (n objects in memory the arm may reach, an unseen
    object on its side) pairs, one per arm per fixation: (samples, 2) int."""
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
            rows = count(cfg)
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
