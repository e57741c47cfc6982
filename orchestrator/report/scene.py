"""A stored trial at one moment, as `gazelab replay` draws it (orchestrator/report/replay.py): what the
event log and the stored clouds say at sim time t. Pure: no I/O, no drawing.

* the clouds: the snapshot of the last fixation that ended at or before t (the memory after that
  look, on which the gaze chose the next one; orchestrator/results/snapshots.py);
* the fixation: the last `fixation` record at or before t (where the head looked, what it saw);
  the chosen fixation: the target of the one after it (commanded at that frame, logged when it
  ends), with the gaze's `decision` record of that frame (each arm's best candidate and its score,
  Eq. 3, 5 or 7 by strategy, and the arm the gaze went to);
* each arm: its last `action` record (action, landmark, target, drawn duration) and where its hand
  is, replayed from the actions as the table-top worlds move it (robots/sapien_sim/world.py: a
  minimum-jerk path to the commanded target for moveToObject / moveToContainer, to the table
  point for moveToTable, in place otherwise; Johansson's moves to their logged targets the same
  way, a straight approximation of that world's paths). The hand's controller error (1.5 mm sd)
  is not logged, so the hand drawn is the commanded one;
* the true positions: where each object was spawned (`spawned` records), carried with the hand
  that grasped it until it is let go, gone once placed or fallen; the containers where the robot
  description puts them. A push by a failed grasp is not logged, so an object pushed keeps its
  spawn mark.
"""
from __future__ import annotations

from bisect import bisect_right
from dataclasses import dataclass, field

import numpy as np

from robots.camera import look_at, pixel_rays
from robots.minjerk import MinJerkPath
from robots.tabletop_world import TABLE_POINT

MOVES_TO_TARGET = ("moveToObject", "moveToContainer", "moveToBar", "moveToTarget",
                   "moveToPos1", "moveToPos2", "moveToPos3", "moveToPos4", "moveToPos5", "moveToPos6")


@dataclass
class ArmState:
    arm: str
    hand: tuple[float, float]
    action: str | None = None           # the last action started (None: none yet)
    landmark: str | None = None
    target: tuple[float, float] | None = None
    t_start: float | None = None
    duration: float | None = None
    held: str | None = None             # the object it holds (a grasp succeeded, not let go since)

    def left(self, t: float) -> float | None:
        """Seconds of its action still to run at t (0: it has ended and the arm waits; None: none yet)."""
        return None if self.t_start is None else max(0.0, self.t_start + self.duration - t)


@dataclass
class Scene:
    t: float
    clouds: list[dict]                  # snapshots.decode: id, kind, mean, cov, particles (the last look's)
    clouds_t: float | None              # the time of that snapshot (None: no snapshot yet or none stored)
    fixation: dict | None               # the last fixation record: t and data
    chosen: dict | None                 # the next fixation record (t, data): the fixation chosen at `fixation`
    decision: dict | None               # the decision of that frame (its data), None for a strategy without one
    arms: dict[str, ArmState]
    truth: dict[str, tuple[float, float]]   # landmark -> true (x, y), as far as the log says
    spawned: list[str] = field(default_factory=list)


class Timeline:
    """A trial's event log indexed by time, and its snapshots, to make Scenes from."""

    def __init__(self, events: list[dict], snapshots: list[tuple[float, list[dict]]], robot, arms,
                 containers: bool = True):
        self.events = sorted(events, key=lambda e: e["seq"])
        self.snapshots = sorted(snapshots, key=lambda s: s[0])
        self.snapshot_t = [s[0] for s in self.snapshots]
        self.robot = robot
        self.arm_names = list(arms)
        self.containers = containers            # the task's landmarks include the description's containers
        self.fixations = [e for e in self.events if e["kind"] == "fixation"]
        self.fixation_t = [e["t"] for e in self.fixations]
        self.decisions = [e for e in self.events if e["kind"] == "decision"]
        self.end_t = max([e["t"] for e in self.events] or [0.0])

    def frame_times(self, lo: float = 0.0, hi: float = float("inf")) -> list[float]:
        """The times of the fixations that ended within [lo, hi] (one picture each in a video)."""
        return [t for t in self.fixation_t if lo - 1e-9 <= t <= hi + 1e-9]

    def _hands(self, t: float) -> dict[str, ArmState]:
        arms = {}
        for name in self.arm_names:
            home = self.robot.arms[name].home
            arms[name] = ArmState(name, (float(home[0]), float(home[1])))
        paths = {a: MinJerkPath.still(tuple(self.robot.arms[a].home), 0.0) for a in self.arm_names}
        for e in self.events:
            if e["t"] > t:
                break
            a = e["source"]
            if a not in arms:
                continue
            d = e["data"]
            if e["kind"] == "action":
                p0 = paths[a].position(e["t"])
                k = float(d["duration"])
                goal = None
                if d["action"] in MOVES_TO_TARGET and d.get("target") is not None:
                    goal = (float(d["target"][0]), float(d["target"][1]), p0[2])
                elif d["action"] == "moveToTable":
                    sgn = 1.0 if self.robot.arms[a].home[1] >= 0 else -1.0
                    goal = (TABLE_POINT[0], sgn * TABLE_POINT[1], p0[2])
                paths[a] = (MinJerkPath.through([p0, goal], [e["t"], e["t"] + max(k, 1e-9)]) if goal is not None
                            else MinJerkPath.still(p0, e["t"]))
                s = arms[a]
                s.action, s.landmark, s.t_start, s.duration = d["action"], d.get("landmark"), e["t"], k
                s.target = None if goal is None else (goal[0], goal[1])
            elif e["kind"] == "outcome":
                if d["action"] in ("graspObject", "graspBar") and d["outcome"] == "success":
                    arms[a].held = d.get("landmark")
                elif d["action"] in ("releaseObject", "releaseBar"):
                    arms[a].held = None
        for a, s in arms.items():
            x, y, _ = paths[a].position(t)
            s.hand = (float(x), float(y))
        return arms

    def _truth(self, t: float, arms: dict[str, ArmState]) -> tuple[dict, list[str]]:
        truth: dict[str, tuple[float, float]] = {}
        c = self.robot.containers
        for name, arm in self.robot.arms.items() if self.containers else ():
            xy = c.left if arm.container.endswith("left") else c.right
            truth[arm.container] = (float(xy[0]), float(xy[1]))
        spawned = []
        for e in self.events:
            if e["t"] > t:
                break
            if e["kind"] == "spawned":
                truth[e["data"]["landmark"]] = tuple(float(v) for v in e["data"]["xy"])
                spawned.append(e["data"]["landmark"])
            elif e["kind"] in ("placed", "fallen"):
                truth.pop(e["data"]["landmark"], None)
        for s in arms.values():
            if s.held in truth:
                truth[s.held] = s.hand
        return truth, spawned

    def at(self, t: float) -> Scene:
        i = bisect_right(self.fixation_t, t + 1e-9) - 1
        fixation = self.fixations[i] if i >= 0 else None
        chosen = self.fixations[i + 1] if 0 <= i < len(self.fixations) - 1 else None
        decision = None
        if fixation is not None:
            # the decision logged at that frame, after its fixation record (none for Random, Round Robin)
            later = [d for d in self.decisions if d["seq"] > fixation["seq"]
                     and (chosen is None or d["seq"] < chosen["seq"])]
            decision = later[0]["data"] if later else None
        j = bisect_right(self.snapshot_t, t + 1e-9) - 1
        clouds, clouds_t = (self.snapshots[j][1], self.snapshots[j][0]) if j >= 0 else ([], None)
        arms = self._hands(t)
        truth, spawned = self._truth(t, arms)
        return Scene(t, clouds, clouds_t, fixation, chosen, decision, arms, truth, spawned)


def ellipse(cov, k: float = 2.0) -> tuple[float, float, float]:
    """The k-sigma ellipse of a 2 x 2 covariance in (x, y): (width along its major axis, height, angle
    of the major axis from x in degrees), full lengths (2 k sigma)."""
    w, v = np.linalg.eigh(np.asarray(cov, dtype=float))
    w = np.clip(w, 0.0, None)
    major = v[:, 1]
    return 2 * k * float(np.sqrt(w[1])), 2 * k * float(np.sqrt(w[0])), float(np.degrees(np.arctan2(major[1], major[0])))


def footprint(robot, target_xyz, fov, far: float = 3.0) -> np.ndarray:
    """The field of view on the table plane (z = 0) when the head looks at target_xyz, aimed as the
    driver aims it (robots/runtime.py `aim`: pan and tilt within the head's limits): the image's
    border, 16 points a side, back-projected (robots/camera.py `pixel_rays`); a ray that does not
    come down to the table is cut `far` m out. (N, 2) x, y."""
    head = np.asarray(robot.head.position, dtype=float)
    pan, tilt = look_at(head, np.asarray(target_xyz, dtype=float))
    pan = float(np.clip(pan, *robot.head.pan_limits))
    tilt = float(np.clip(tilt, *robot.head.tilt_limits))
    w, h = robot.camera.width, robot.camera.height
    s = np.linspace(0.0, 1.0, 16)
    border = np.concatenate([np.stack([s * w, 0 * s], 1), np.stack([w + 0 * s, s * h], 1),
                             np.stack([(1 - s) * w, h + 0 * s], 1), np.stack([0 * s, (1 - s) * h], 1)])
    rays = pixel_rays(head, pan, tilt, border, w, h, tuple(fov))
    down = rays[:, 2] < -1e-6
    dist = np.where(down, -head[2] / np.where(down, rays[:, 2], -1.0), far)
    dist = np.minimum(dist, far)
    return (head[None, :2] + rays[:, :2] * dist[:, None])
