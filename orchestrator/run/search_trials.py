"""The learning trials behind the visual search's P(obj_new | vm_ms) (Sec. 4.3, Eq. 9): a trial
of the simulated world with every service in this process, its frames counted as they pass
(`count_frames`). The science that turns the counts into the model is
services/gaze/learn_search.py; `learn_search_in_sim` joins the two (`gazelab learn search`).
"""
from __future__ import annotations

import functools

import numpy as np

from orchestrator.run.collector import Collector
from orchestrator.run.services import ROLES, build
from orchestrator.run.trial import new_trial_id, start_local
from protocol import keys
from protocol.codec import decode, receive
from protocol.config import TrialConfig
from protocol.messages import ARMS
from robots.description import Robot, load_robot
from services.gaze.learn_search import learn_search
from services.gaze.search import DEFAULT_PATH, SearchModel
from services.memory import particle_filter as pf
from services.runtime.bus import LocalBus


def count_frames(config: TrialConfig, robot: Robot) -> np.ndarray:
    """One trial's (n objects in memory reachable by the arm, an unseen object on its side) pairs,
    one per arm per fixation: (samples, 2) int."""
    tid = new_trial_id()
    bus = LocalBus()
    col = Collector(bus, tid, snapshots=False)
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
    start_local(bus, tid, services, col)
    for s in services:
        s.detach()
    if col.summary is None or col.summary["status"] != "completed":
        raise RuntimeError(f"learning trial {config.strategy} seed {config.seed} fov {config.fov} did not complete: "
                           f"{col.fatal or (col.summary or {}).get('error')}")
    return np.array(rows, dtype=int).reshape(-1, 2)


def learn_search_in_sim(robot: Robot, **kw) -> SearchModel:
    """services.gaze.learn_search.learn_search with its trials run here (same keywords)."""
    return learn_search(robot, functools.partial(count_frames, robot=robot), **kw)


def main() -> None:
    """Regenerate the shipped search model with the defaults."""
    model = learn_search_in_sim(load_robot())
    DEFAULT_PATH.parent.mkdir(parents=True, exist_ok=True)
    model.save(DEFAULT_PATH)
    print(f"wrote {DEFAULT_PATH} in {model.meta['learn_seconds']} s")


if __name__ == "__main__":
    main()
