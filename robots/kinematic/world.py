"""A table-top world without a physics engine: the same robot description, the same rules as
the SAPIEN world (robots/sapien_sim/world.py), in plain kinematics (docs/robot-driver.md).

What it keeps of the SAPIEN world, rule for rule (paper Sec. 1.2, 3.1; the rules both share are
written once, in robots/tabletop_world.py):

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

from robots.description import ACTIONS, Robot
from robots.minjerk import MinJerkPath     # pure Python: the arms' motion profile
from robots.tabletop_world import DESCENT_FRACTION, TABLE_POINT, TabletopWorld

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


class KinematicWorld(TabletopWorld):
    """The world of one trial; it implements the robot interface (`robots.interface.SimulatedRobot`)."""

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

    # ---- objects and landmarks --------------------------------------------------------------

    def spawn_object(self) -> str:
        """A new object at a uniform free spot of the spawn region (the SAPIEN world's draws)."""
        o = self.robot.objects
        x, y, oid = self._spawn_spot([c[:2] for c in self.containers.values()]
                                     + [p[:2] for p in self._objects.values()])
        self._objects[oid] = np.array([x, y, o.length / 2])
        return oid

    def _pos(self, oid: str) -> np.ndarray:
        """An object's centre; a held one moves with its hand."""
        for a in self.arms.values():
            if a.held == oid:
                h = a.path.position(self._clock)
                return np.array([h[0] + a.held_offset[0], h[1] + a.held_offset[1], self._objects[oid][2]])
        return self._objects[oid].copy()

    # ---- the head and its camera ----------------------------------------------------------------

    def frame(self) -> dict:
        """Every landmark whose true centre projects into the image at the head's pose, as a
        pixel centroid (the pinhole model of robots/camera.py)."""
        pan, tilt = self.head
        dets = [{"landmark": lid, "kind": kind, "u": u, "v": v} for lid, kind, u, v in self.in_view()]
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

    def _fire(self, a: _Arm) -> None:
        """The magnet closes, or the hand lets go, at its trigger time."""
        t = a.trigger_t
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
            self._fire(self.arms[side])            # at t, its trigger time
        self._clock = max(self._clock, float(t_end))
        events = []
        for t, kind, oid, cid in sorted(e for e in self._landing if e[0] <= t_end):
            del self._objects[oid]
            events.append({"t": t, "kind": kind, "landmark": oid, "container": cid})
        self._landing = [e for e in self._landing if e[0] > t_end]
        return events
