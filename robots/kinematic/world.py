"""A table-top world without a physics engine: the same robot description, the same rules as
the SAPIEN world (robots/sapien_sim/world.py), in plain kinematics (docs/robot-driver.md).

What it keeps of the SAPIEN world, rule for rule (paper Sec. 1.2, 3.1):

* objects appear at the same places (the same draws from the same rng, in the same order);
* a hand goes to where it is sent plus the controller's noise N(0, controller_sd) per axis,
  along a minimum-jerk path at hover height;
* moveToObject (and moveToContainer with container_reach "threshold") succeeds iff the hand
  ends within the threshold (raised to the controllers' floor) of the landmark's true centre;
  with container_reach "physics" a move to a container succeeds iff the hand ends over the
  container's footprint;
* graspObject is a magnet that closes DESCENT_FRACTION into the action: it takes the object iff
  the hand is within the threshold of it then; a grasp while holding, or a release while empty,
  fails and the hand stays;
* releaseObject lets go DESCENT_FRACTION into the action; the object falls straight down:
  inside a container's inner footprint it is `placed`, off the table it has `fallen` (both end
  its life as a landmark, after the fall's time), anywhere else it stands on the table there.

What it leaves out: contacts. A failed grasp does not push the object, a released object does
not tip over a container's wall or roll, and objects never touch each other. Same rng seed and
call sequence give the same world.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from robots.camera import project
from robots.description import ACTIONS, Robot
from robots.minjerk import MinJerkPath     # pure Python: the arms' motion profile

DESCENT_FRACTION = 0.4       # as the SAPIEN world: the magnet closes / the hand lets go this far into the action
TABLE_POINT = (0.22, 0.15)   # moveToTable goal (x, |y|), as the SAPIEN world
GRAVITY = 9.81               # m/s^2: how long a released object takes to land


@dataclass
class _Arm:
    path: MinJerkPath
    arm_position: str = "outsideTable"
    action: str | None = None
    landmark: str | None = None
    outcome: bool = True
    offset: float | None = None
    held: str | None = None
    held_offset: np.ndarray | None = None     # object centre - hand centre (x, y) when grasped
    trigger: str | None = None                # "magnet" | "detach", due at trigger_t
    trigger_t: float = 0.0


class KinematicWorld:
    """The world of one trial; it implements the robot interface (`robots.interface.SimulatedRobot`)."""

    ARMS = ("left", "right")    # the arms that act
    spawns = True               # new objects appear (Sec. 1.2)
    task_done = False           # pick & place has no end but the trial's duration

    def __init__(self, robot: Robot, threshold_m: float, rng: np.random.Generator,
                 container_reach: str = "threshold", fov: tuple[float, float] | None = None):
        self.robot = robot
        self.fov = tuple(float(v) for v in (robot.camera.fov if fov is None else fov))   # the trial's zoom
        self.head = (0.0, 0.0)          # pan, tilt (degrees): where move_head last pointed the camera
        self.threshold = max(float(threshold_m), robot.hand.threshold_floor)   # Sec. 3.1: floor 0.5 cm
        self.container_reach = container_reach
        self.rng = rng
        self._clock = 0.0
        self._n_spawned = 0
        self._objects: dict[str, np.ndarray] = {}          # id -> centre (x, y, z)
        self._landing: list[tuple[float, str, str, str | None]] = []   # (t, kind, object, container)
        self.z_hover = robot.hand.hover_height
        self.containers = {robot.arms[s].container: np.array([*getattr(robot.containers, s),
                                                              robot.landmark_height("container")])
                           for s in ("left", "right")}
        self.arms = {s: _Arm(MinJerkPath.still(tuple(robot.arms[s].home), 0.0)) for s in ("left", "right")}

    def duration_params(self, action: str) -> tuple[float, float]:
        """(mean, sd) s of an action's completion time (Sec. 3.1, the robot description)."""
        return self.robot.actions[action]

    # ---- objects and landmarks --------------------------------------------------------------

    @property
    def time(self) -> float:
        return self._clock

    def spawn_object(self) -> str:
        """A new object at a uniform free spot of the spawn region (the SAPIEN world's draws)."""
        o = self.robot.objects
        others = [c[:2] for c in self.containers.values()] + [p[:2] for p in self._objects.values()]
        for _ in range(1000):
            x = self.rng.uniform(*o.spawn_x)
            y = self.rng.uniform(*o.spawn_y) * (1.0 if self.rng.random() < 0.5 else -1.0)
            if all(math.hypot(x - p[0], y - p[1]) >= o.min_separation for p in others):
                break
        else:
            raise RuntimeError(f"spawn_object: no free spot at least {o.min_separation} m from the "
                               f"{len(others)} landmarks after 1000 tries; spawn fewer objects")
        self._n_spawned += 1
        oid = f"obj-{self._n_spawned}"
        self._objects[oid] = np.array([x, y, o.length / 2])
        return oid

    def objects(self) -> list[str]:
        return list(self._objects)

    def _held_ids(self) -> set[str]:
        return {a.held for a in self.arms.values() if a.held is not None}

    def landmarks(self) -> list[tuple[str, str, np.ndarray]]:
        """(id, kind, true centre xyz) of every object not held, then the containers."""
        held = self._held_ids()
        out = [(oid, "object", self._pos(oid)) for oid in self._objects if oid not in held]
        return out + [(cid, "container", c.copy()) for cid, c in self.containers.items()]

    def _pos(self, oid: str) -> np.ndarray:
        """An object's centre; a held one moves with its hand."""
        for a in self.arms.values():
            if a.held == oid:
                h = a.path.position(self._clock)
                return np.array([h[0] + a.held_offset[0], h[1] + a.held_offset[1], self._objects[oid][2]])
        return self._objects[oid].copy()

    def true_xy(self, landmark_id: str) -> np.ndarray:
        if landmark_id in self.containers:
            return self.containers[landmark_id][:2].copy()
        if landmark_id in self._objects:
            return self._pos(landmark_id)[:2]
        raise KeyError(f"no landmark {landmark_id!r} in the world (placed, fallen or never spawned)")

    def hand_xy(self, arm: str) -> np.ndarray:
        return np.array(self.arms[arm].path.position(self._clock)[:2])

    def held(self, arm: str) -> str | None:
        return self.arms[arm].held

    def arm_position(self, arm: str) -> str:
        return self.arms[arm].arm_position

    # ---- the head and its camera ----------------------------------------------------------------

    def move_head(self, pan: float, tilt: float) -> None:
        """Point the camera; the head gets there exactly (the runtime times the saccade)."""
        self.head = (float(pan), float(tilt))

    def frame(self) -> dict:
        """Every landmark whose true centre projects into the image at the head's pose, as a
        pixel centroid (the pinhole model of robots/camera.py)."""
        pan, tilt = self.head
        cam, lms = self.robot.camera, self.landmarks()
        pts = np.array([p for _, _, p in lms], dtype=float).reshape(-1, 3)
        uv, vis = project(np.asarray(self.robot.head.position), pan, tilt, pts, cam.width, cam.height, self.fov)
        dets = [{"landmark": lid, "kind": kind, "u": float(uv[i, 0]), "v": float(uv[i, 1])}
                for i, (lid, kind, _) in enumerate(lms) if vis[i]]
        return {"pan": pan, "tilt": tilt, "fov": list(self.fov), "detections": dets}

    # ---- actions -----------------------------------------------------------------------------

    def start_action(self, arm: str, action: str, duration: float,
                     target_xy: np.ndarray | None, landmark: str | None) -> None:
        if action not in ACTIONS:
            raise ValueError(f"unknown action {action!r}; actions are {ACTIONS}")
        a = self.arms[arm]
        t0, T = self._clock, max(float(duration), 1e-3)
        p0 = a.path.position(t0)
        a.action, a.landmark, a.trigger, a.outcome, a.offset = action, landmark, None, True, None
        if action in ("moveToObject", "moveToContainer"):
            if target_xy is None:
                raise ValueError(f"{action} needs target_xy (the belief mean of {landmark!r})")
            goal = np.asarray(target_xy, dtype=float) + self.rng.normal(0.0, self.robot.hand.controller_sd, 2)
            a.path = MinJerkPath.through([p0, (goal[0], goal[1], self.z_hover)], [t0, t0 + T])
        elif action == "moveToTable":
            sgn = 1.0 if self.robot.arms[arm].home[1] >= 0 else -1.0
            a.path = MinJerkPath.through([p0, (TABLE_POINT[0], sgn * TABLE_POINT[1], self.z_hover)], [t0, t0 + T])
        elif action == "graspObject" and a.held is None:
            a.path, a.outcome = MinJerkPath.still(p0, t0), False
            a.trigger, a.trigger_t = "magnet", t0 + DESCENT_FRACTION * T
        elif action == "releaseObject" and a.held is not None:
            a.path = MinJerkPath.still(p0, t0)
            a.trigger, a.trigger_t = "detach", t0 + DESCENT_FRACTION * T
        else:   # noAction, or a grasp while holding / a release while empty: the hand stays, and fails
            a.path = MinJerkPath.still(p0, t0)
            a.outcome = action == "noAction"

    def finish_action(self, arm: str) -> dict:
        """The action's result, called at its end time (after advance to it)."""
        a = self.arms[arm]
        if a.action is None:
            raise RuntimeError(f"finish_action({arm!r}): no action in progress")
        if a.trigger is not None:
            self._fire(a, a.trigger_t)
        action, lm = a.action, a.landmark
        if action in ("moveToObject", "moveToContainer"):
            hxy = np.array(a.path.end[:2])
            present = lm is not None and (lm in self.containers or (
                lm in self._objects and lm not in {o.held for o in self.arms.values() if o is not a}))
            a.offset = float(np.linalg.norm(hxy - self.true_xy(lm))) if present else None
            if action == "moveToContainer" and self.container_reach == "physics":
                a.outcome = present and self._over_container(hxy, outer=True) == lm
            else:
                a.outcome = a.offset is not None and a.offset <= self.threshold
            a.arm_position = ("onObject" if action == "moveToObject" else "onContainer") if a.outcome else "onTable"
        elif action == "moveToTable":
            a.arm_position = "onTable"
        a.action = None
        return {"action": action, "outcome": "success" if a.outcome else "failure",
                "arm_position": a.arm_position, "hand_status": "grasping" if a.held else "empty",
                "offset_m": a.offset, "landmark": lm}

    def _over_container(self, xy, outer: bool) -> str | None:
        (sx, sy, _), w = self.robot.containers.size, self.robot.containers.wall
        hx, hy = (sx / 2, sy / 2) if outer else (sx / 2 - w, sy / 2 - w)
        for cid, c in self.containers.items():
            if abs(xy[0] - c[0]) <= hx and abs(xy[1] - c[1]) <= hy:
                return cid
        return None

    def _fire(self, a: _Arm, t: float) -> None:
        """The magnet closes, or the hand lets go, at time t."""
        kind, a.trigger = a.trigger, None
        hxy = np.array(a.path.position(t)[:2])
        if kind == "magnet":
            lm = a.landmark
            ok = lm is not None and lm in self._objects and lm not in self._held_ids()
            a.offset = float(np.linalg.norm(hxy - self._objects[lm][:2])) if ok else None
            a.outcome = a.offset is not None and a.offset <= self.threshold
            if a.outcome:
                a.held, a.held_offset = lm, self._objects[lm][:2] - hxy
            return
        oid, xy = a.held, hxy + a.held_offset          # "detach": the object falls straight down
        a.held, a.outcome = None, True
        t_table = math.sqrt(2 * max(self.z_hover - self.robot.objects.length / 2, 0.0) / GRAVITY)
        self._objects[oid] = np.array([xy[0], xy[1], self.robot.objects.length / 2])
        t_ = self.robot.table
        if (cid := self._over_container(xy, outer=False)) is not None:
            self._landing.append((t + t_table, "placed", oid, cid))
        elif not (t_.x[0] <= xy[0] <= t_.x[1] and t_.y[0] <= xy[1] <= t_.y[1]):
            self._landing.append((t + t_table, "fallen", oid, None))

    # ---- time --------------------------------------------------------------------------------

    def advance(self, t_end: float) -> list[dict]:
        """Move the clock to t_end: close magnets and let go on the way, and return the objects
        that landed in a container or off the table, in time order."""
        if t_end < self._clock - 1e-12:
            raise ValueError(f"advance({t_end}): the world is already at t = {self._clock}")
        while True:
            due = [(a.trigger_t, s) for s, a in self.arms.items() if a.trigger is not None and a.trigger_t <= t_end]
            if not due:
                break
            t, side = min(due)
            self._clock = max(self._clock, t)
            self._fire(self.arms[side], t)
        self._clock = max(self._clock, float(t_end))
        events = []
        for t, kind, oid, cid in sorted(e for e in self._landing if e[0] <= t_end):
            del self._objects[oid]
            events.append({"t": t, "kind": kind, "landmark": oid, "container": cid})
        self._landing = [e for e in self._landing if e[0] > t_end]
        return events
