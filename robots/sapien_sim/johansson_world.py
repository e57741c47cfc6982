"""Johansson's task in SAPIEN 3 (paper Sec. 5, Fig. 7): one arm, a bar, an obstacle, a target switch.

Owns the physics scene of the task (CPU PhysX, collision shapes only, as the pick & place `World`):
the table, the support surface, the obstacle and the target switch (static boxes), the bar (a
dynamic box resting on the support; kinematic while held) and the right hand (a kinematic sphere
on minimum-jerk paths). The geometry is the task description, `robots/tasks/johansson.toml`.
It executes the eleven actions of Sec. 5.1 with the transition semantics of
`robots.tasks.smdp.johansson_effect` and location uncertainty on top, as the pick & place world
does for its six (docs/choices.md, "Johansson's task"):

* A move is aimed at the belief mean of the landmark it depends on (`target_xy`; which landmark:
  `smdp.johansson_landmarks`), plus the task description's offset for where it goes (`[moves]`)
  and the controller's noise. It succeeds iff the hand ends within the threshold of where that
  offset puts it from the landmark's true position. A move that misses is aborted: the hand (and
  the bar) come back to where they started; armPosition is unchanged, the time is spent. Moves
  the SMDP refuses (blocked by the obstacle) and moves to where the hand is are never started
  (the arm sends noAction instead); if one comes, the hand stays and the outcome is a failure.
* graspBar at onBar: the hand comes down to the grasp site; the magnet holds the bar iff the hand
  is within the threshold of the true grasp site (Sec. 3.1), and aligns it in the hand (its pose
  relative to the hand is the description's `grasp_offset`). The bar stays on the support until
  the first move lifts it. A failed grasp rises back: armPosition onTable (not on the bar).
* releaseBar holding: at onSupport or onBar the bar is let go where it is and settles by physics;
  elsewhere it would fall, and the world puts it back at its resting place (as pick & place makes
  a new object appear). Released on the support with the target touched: the task is done.
* World events: 'lifted' when a move carries the bar off its rest (the grasp site and the bar's
  tip leave the support: they are not in the camera's landmarks until the bar is set down, and
  memory drops their beliefs, docs/choices.md), 'set_down' when it rests again, 'replaced' when
  the task is done.

No object spawns: the task has its one bar. Same rng seed and call sequence give identical results.
"""
from __future__ import annotations

import math
import warnings

import numpy as np

from robots.camera import project
from robots.description import Robot
from robots.tasks import MOVING, JohanssonLayout, johansson_layout
from robots.tasks.smdp import JOHANSSON, JOHANSSON_ACTIONS, JOHANSSON_START, JohanssonWorld as SMDPWorld, johansson_effect

warnings.filterwarnings("ignore", message="Failed to find system libvulkan")
import sapien  # noqa: E402
from sapien import physx  # noqa: E402

from robots.minjerk import MinJerkPath  # noqa: E402

DESCENT_FRACTION = 0.4       # grasp: share of the duration spent coming down to the grasp site
RELEASE_RISE = 0.03          # release: the hand rises this far after letting go, m
FRICTION = (0.6, 0.5)


class JohanssonTaskWorld:
    """The one-arm world of Johansson's task; see the module docstring. It implements the robot
    interface (`robots.interface.SimulatedRobot`) but for `spawn_object`: nothing spawns."""

    ARMS = ("right",)           # the arms that act (Sec. 5.1: S_right.arm)
    spawns = False              # no new objects appear

    def __init__(self, robot: Robot, threshold_m: float, rng: np.random.Generator,
                 fov: tuple[float, float] | None = None, layout: JohanssonLayout | None = None):
        self.robot = robot
        self.fov = tuple(float(v) for v in (robot.camera.fov if fov is None else fov))   # the trial's zoom
        self.head = (0.0, 0.0)      # pan, tilt (degrees): where move_head last pointed the camera
        self.layout = layout or johansson_layout()
        self.arm = self.layout.arm
        self.ARMS = (self.arm,)
        self.threshold = max(float(threshold_m), robot.hand.threshold_floor)   # Sec. 3.1: floor 0.5 cm
        self.rng = rng
        self.dt = 1.0 / robot.physics_rate_hz
        self._k = 0
        self._clock = 0.0
        self.steps_simulated = 0
        self.steps_skipped = 0
        self.state = SMDPWorld(*JOHANSSON_START)
        self.lifted = False                 # the bar is off its rest (carried through the air)
        self.task_done = False
        self._pending: list[dict] = []      # world events of the next advance
        self._action: dict | None = None
        self._material = physx.PhysxMaterial(FRICTION[0], FRICTION[1], 0.0)
        self.scene = sapien.Scene([physx.PhysxCpuSystem()])
        self.scene.set_timestep(self.dt)
        self._physx = self.scene.physx_system
        L = self.layout
        t = robot.table
        self._static("table", ((t.x[0] + t.x[1]) / 2, (t.y[0] + t.y[1]) / 2, -t.thickness / 2),
                     ((t.x[1] - t.x[0]), (t.y[1] - t.y[0]), t.thickness))
        for name in ("support", "obstacle", "target"):
            box = getattr(L, name)
            self._static(name, (*box.centre, box.size[2] / 2), box.size)
        b = self.scene.create_actor_builder()
        b.add_box_collision(half_size=[s / 2 for s in L.bar.size], material=self._material,
                            density=L.bar_mass / float(np.prod(L.bar.size)))
        self.bar = b.build(name="bar")
        self.bar_body = self.bar.find_component_by_type(physx.PhysxRigidDynamicComponent)
        self.rest_pose = sapien.Pose([*L.bar.centre, L.support.size[2] + L.bar.size[2] / 2])
        self.bar.set_pose(self.rest_pose)
        self._tip_in_bar = np.array(L.tip_offset) - np.array(L.grasp_offset)   # the tip in the bar's frame
        h = self.scene.create_actor_builder()
        h.add_sphere_collision(radius=robot.hand.radius, material=self._material)
        self.hand = h.build_kinematic(name=f"hand-{self.arm}")
        home = robot.arms[self.arm].home
        self.hand.set_pose(sapien.Pose(list(home)))
        self.hand_body = self.hand.find_component_by_type(physx.PhysxRigidDynamicComponent)
        self.path = MinJerkPath.still(home, 0.0)

    def _static(self, name, centre, size):
        b = self.scene.create_actor_builder()
        b.add_box_collision(half_size=[s / 2 for s in size], material=self._material)
        e = b.build_static(name=name)
        e.set_pose(sapien.Pose(list(centre)))

    # ---- the task ------------------------------------------------------------------------------

    def duration_params(self, action: str) -> tuple[float, float]:
        """(mean, sd) s of an action (Sec. 5.1: every moveToX as moveToObject, (2.65, 0.56))."""
        return JOHANSSON.duration_params(self.robot, action)

    @property
    def time(self) -> float:
        return self._clock

    # ---- landmarks -----------------------------------------------------------------------------

    def _bar_points(self) -> dict[str, np.ndarray]:
        pose = self.bar.pose
        centre = np.asarray(pose.p, dtype=float)
        tip = np.asarray((pose * sapien.Pose(list(self._tip_in_bar))).p, dtype=float)
        return {"grasp_site": centre, "bar_tip": tip}

    def _true(self, landmark: str) -> np.ndarray:
        if landmark in MOVING:
            return self._bar_points()[landmark]
        return np.array(self.layout.landmarks[landmark], dtype=float)

    def landmarks(self) -> list[tuple[str, str, np.ndarray]]:
        """(id, kind, true xyz) of the landmarks the camera can detect: the five of Sec. 5, but the
        grasp site and the bar's tip only while the bar rests (carried, they are in the hand)."""
        out = []
        for lid in self.layout.landmarks:
            if lid in MOVING and self.lifted:
                continue
            out.append((lid, lid, self._true(lid)))
        return out

    def true_xy(self, landmark_id: str) -> np.ndarray:
        if landmark_id not in self.layout.landmarks:
            raise KeyError(f"no landmark {landmark_id!r} in Johansson's task ({', '.join(self.layout.landmarks)})")
        return self._true(landmark_id)[:2].copy()

    def hand_position(self, arm: str) -> np.ndarray:
        self._check_arm(arm)
        return np.array(self.path.position(self._clock))

    def hand_xy(self, arm: str) -> np.ndarray:
        return self.hand_position(arm)[:2]

    def held(self, arm: str) -> str | None:
        self._check_arm(arm)
        return "bar" if self.state.handStatus == "graspingBar" else None

    def arm_position(self, arm: str) -> str:
        self._check_arm(arm)
        return self.state.armPosition

    def _check_arm(self, arm: str):
        if arm != self.arm:
            raise KeyError(f"Johansson's task has one arm, {self.arm!r}; got {arm!r}")

    # ---- the head and its camera (robots/interface.py) ----------------------------------------------

    def move_head(self, pan: float, tilt: float) -> None:
        """Point the camera; the simulated head gets there exactly (as world.World)."""
        self.head = (float(pan), float(tilt))

    def frame(self) -> dict:
        """The detection camera: every landmark of `landmarks()` whose point projects into the image
        at the head's pose, as a pixel centroid (robots/camera.py's pinhole model)."""
        pan, tilt = self.head
        cam = self.robot.camera
        lms = self.landmarks()
        pts = np.array([p for _, _, p in lms], dtype=float)
        uv, vis = project(np.asarray(self.robot.head.position), pan, tilt, pts, cam.width, cam.height, self.fov)
        dets = [{"landmark": lid, "kind": kind, "u": float(uv[i, 0]), "v": float(uv[i, 1])}
                for i, (lid, kind, _) in enumerate(lms) if vis[i]]
        return {"pan": pan, "tilt": tilt, "fov": list(self.fov), "detections": dets}

    # ---- actions ---------------------------------------------------------------------------------

    def start_action(self, arm: str, action: str, duration: float, target_xy, landmark: str | None) -> None:
        """Begin an action at the current time, lasting duration s (module docstring)."""
        self._check_arm(arm)
        if action not in JOHANSSON_ACTIONS:
            raise ValueError(f"unknown Johansson action {action!r}; actions are {JOHANSSON_ACTIONS}")
        t0, T = self._clock, max(float(duration), self.dt)
        p0 = self.path.position(t0)
        new, event = johansson_effect(self.state, action)
        a = {"action": action, "landmark": landmark, "new": new, "event": event, "ok": action == "noAction",
             "offset": None, "t0": t0}
        carrying = self.state.handStatus == "graspingBar"
        if action.startswith("moveTo") and event != "blocked" and new.armPosition != self.state.armPosition:
            lm, off = self.layout.moves[new.armPosition]
            if target_xy is None:
                raise ValueError(f"{action} needs target_xy (the belief mean of {lm!r})")
            aim = np.asarray(target_xy, dtype=float)[:2] + self.rng.normal(0.0, self.robot.hand.controller_sd, 2)
            goal = (aim[0] + off[0], aim[1] + off[1], self.layout.landmarks[lm][2] + off[2])
            a["offset"] = float(np.linalg.norm(aim - self._true(lm)[:2]))
            a["ok"] = a["offset"] <= self.threshold
            a["landmark"] = lm
            if a["ok"]:
                self.path = MinJerkPath.through([p0, goal], [t0, t0 + T])
            else:                                   # missed: aborted, back to where it started
                self.path = MinJerkPath.through([p0, goal, p0], [t0, t0 + T / 2, t0 + T])
            if carrying and self.state.armPosition == "onBar":
                self.lifted = True
                self._pending.append({"t": t0, "kind": "lifted", "landmark": "bar", "container": None})
        elif action == "graspBar" and event == "grasped":
            low = (p0[0], p0[1], p0[2] - self.layout.moves["onBar"][1][2] - self.layout.grasp_offset[2])
            a["offset"] = float(math.hypot(low[0] - self._true("grasp_site")[0], low[1] - self._true("grasp_site")[1]))
            a["ok"] = a["offset"] <= self.threshold
            a["landmark"] = "grasp_site"
            t_low = t0 + DESCENT_FRACTION * T
            pts = [p0, low, low] if a["ok"] else [p0, low, p0]
            self.path = MinJerkPath.through(pts, [t0, t_low, t0 + T])
        elif action == "releaseBar" and carrying:
            a["ok"] = True
            up = (p0[0], p0[1], p0[2] + RELEASE_RISE)
            self.path = MinJerkPath.through([p0, up], [t0, t0 + T])
            self._let_go(event, t0)
        else:       # noAction, or an action that changes nothing: the hand stays
            self.path = MinJerkPath.still(p0, t0)
        self._action = a

    def _let_go(self, event: str, t: float):
        """Release the bar at time t: it settles where it is, or (dropped in the air) back at its rest."""
        self.bar_body.set_kinematic(False)
        if event == "dropped":
            self.bar.set_pose(self.rest_pose)
        self.bar_body.set_linear_velocity([0.0, 0.0, 0.0])
        self.bar_body.set_angular_velocity([0.0, 0.0, 0.0])
        self.bar_body.wake_up()
        if self.lifted:
            self.lifted = False
            self._pending.append({"t": t, "kind": "set_down", "landmark": "bar", "container": None})

    def finish_action(self, arm: str) -> dict:
        """The action's result, called at its end time (after advance to it)."""
        self._check_arm(arm)
        a, self._action = self._action, None
        if a is None:
            raise RuntimeError(f"finish_action({arm!r}): no action in progress")
        action, new, event, ok = a["action"], a["new"], a["event"], a["ok"]
        if ok and action != "noAction":
            if action == "graspBar":
                self.bar_body.set_kinematic(True)       # the magnet holds it, aligned in the hand
            self.state = new
            if event == "replaced":
                self.task_done = True
                self._pending.append({"t": self._clock, "kind": "replaced", "landmark": "bar", "container": None})
        elif action == "graspBar" and event == "grasped":
            self.state = SMDPWorld("onTable", self.state.handStatus, self.state.targetStatus)   # not on the bar
        elif action.startswith("moveTo") and self.lifted and self.state.armPosition == "onBar":
            self.lifted = False                          # a lift that missed: the bar is back at rest
            self._pending.append({"t": self._clock, "kind": "set_down", "landmark": "bar", "container": None})
        return {"action": action, "outcome": "success" if ok else "failure",
                "arm_position": self.state.armPosition, "hand_status": self.state.handStatus,
                "target_status": self.state.targetStatus, "event": event if ok else None,
                "offset_m": a["offset"], "landmark": a["landmark"]}

    # ---- physics ---------------------------------------------------------------------------------

    def _held_pose(self, p) -> sapien.Pose:
        g = self.layout.grasp_offset
        return sapien.Pose([p[0] + g[0], p[1] + g[1], p[2] + g[2]])

    def advance(self, t_end: float) -> list[dict]:
        """Step physics up to t_end; the world events on the way, in time order."""
        if t_end < self._clock - 1e-12:
            raise ValueError(f"advance({t_end}): the world is already at t = {self._clock}")
        k_end = int(math.floor(t_end / self.dt + 1e-9))
        # the hand's positions at every step to come, in one call (the path does not change inside
        # advance; `MinJerkPath.positions` equals `position` bit for bit); past its end it stays there
        k0 = self._k
        k1 = min(k_end, max(k0 + 1, int(math.ceil(self.path.t_end / self.dt)) + 1))
        rows = self.path.positions((np.arange(k0, k1) + 1) * self.dt).tolist() if k0 < k_end else []
        end = list(self.path.end)
        while self._k < k_end:
            if self._k * self.dt >= self.path.t_end and (self.bar_body.kinematic or self.bar_body.is_sleeping):
                self.steps_skipped += k_end - self._k
                self._k = k_end
                break
            i = self._k - k0
            p = rows[i] if i < len(rows) else end
            self.hand_body.set_kinematic_target(sapien.Pose(p))
            if self.bar_body.kinematic:
                self.bar_body.set_kinematic_target(self._held_pose(p))
            self._physx.step()
            self._k += 1
            self.steps_simulated += 1
        if self.bar_body.kinematic:           # held: the bar is where the hand holds it, also when skipped
            self.bar.set_pose(self._held_pose(self.path.position(max(t_end, self._clock))))
        self._clock = max(self._clock, float(t_end))
        events = [e for e in self._pending if e["t"] <= self._clock + 1e-9]
        self._pending = [e for e in self._pending if e["t"] > self._clock + 1e-9]
        return events
