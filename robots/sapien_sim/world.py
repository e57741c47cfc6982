"""The simulated robot's physical world in SAPIEN 3 (docs/architecture.md, 'Robots'; paper Sec. 1.2, 3.1).

Owns the physics scene (CPU PhysX, collision shapes only, so no GPU or renderer is needed; image
frames are rendered from a separate visual twin, robots/sapien_sim/render.py, which only reads it):
a static table whose top is z = 0, two static open containers (bottom plate + four walls),
dynamic 4 cm cylinders standing on the table, and two kinematic spherical hands moved along
minimum-jerk paths. It executes the six manipulation actions of Sec. 3.1 with their success
rules: reaching and grasping succeed iff the offset between the hand centre and the landmark's
true centre is within the threshold, raised to the controllers' floor of 0.5 cm; grasping is a
magnet (Sec. 2.1). With container_reach = "physics" (the trial default) a move to a container
arrives when the hand ends over the container's footprint, whatever the threshold.
Contacts are real: a failed grasp comes down on the object's edge and can
push it, and a released object falls by physics, into a container, onto the table or off it.

Time is discrete at robot.physics_rate_hz; stretches where no hand moves and every object sleeps
are skipped (the clock just advances). Same rng seed and call sequence give identical results.
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import numpy as np

from robots.description import ACTIONS, Robot

warnings.filterwarnings("ignore", message="Failed to find system libvulkan")
import sapien  # noqa: E402  (after the warnings filter: sapien warns about libvulkan at import)
from sapien import physx  # noqa: E402

from robots.minjerk import MinJerkPath  # noqa: E402
from robots.tabletop_world import DESCENT_FRACTION, TABLE_POINT, TabletopWorld  # noqa: E402

PRISM_SIDES = 32            # an object is a 32-sided prism standing on its end (a cylinder to 0.1 mm)
PUSH_FRACTION = 0.15        # failed grasp: share spent pressing on down to the push depth
PUSH_DEPTH = 0.006          # failed grasp: the hand's lowest point goes this far below the object's top, m
DROP_GAP = 0.005            # release: the held object's bottom stops this far above the surface below, m
REST_SPEED = 0.01           # an object slower than this (m/s) ...
REST_SPIN = 0.2             # ... and spinning slower than this (rad/s) is at rest
FRICTION = (0.6, 0.5)       # static, dynamic; restitution 0 (objects do not bounce)


@dataclass
class _Arm:
    """One hand's mutable state (internal)."""
    name: str
    entity: sapien.Entity
    body: physx.PhysxRigidDynamicComponent
    path: MinJerkPath
    arm_position: str = "outsideTable"
    action: str | None = None
    landmark: str | None = None
    trigger: str | None = None          # 'magnet' | 'detach', due at trigger_t
    trigger_t: float = 0.0
    t_end: float = 0.0                  # grasp: when the action ends ...
    z_back: float = 0.0                 # ... and the height the hand rises back to
    outcome: bool = True
    offset: float | None = None
    held: str | None = None
    held_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    held_q: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))
    target: tuple | None = None         # the last kinematic target set, and what the hand held then
    target_held: str | None = None
    planned: MinJerkPath | None = None  # the path whose positions at physics steps k0 .. k1 - 1 ...
    plan_k0: int = 0
    plan_k1: int = 0
    plan: list = field(default_factory=list)    # ... are these (computed at once, `_plan`), and
    plan32: np.ndarray | None = None    # ... in float32, as a pose takes them (and what it holds, at its offset)
    plan_held32: np.ndarray | None = None
    plan_held: str | None = None        # what the hand held when the plan was made, in what turn
    plan_held_q32: np.ndarray | None = None
    plan_ends: bool = False             # the path ends by step plan_k1: after it the hand is at its end


@dataclass
class _Object:
    entity: sapien.Entity
    body: physx.PhysxRigidDynamicComponent
    settled: bool = False   # asleep and found neither fallen nor in a container: a sleeping body
                            # does not move, so it needs no new check until it wakes
    rest_p: np.ndarray | None = None    # its position when it was found settled (valid while settled)


class World(TabletopWorld):
    """The table-top world of one trial; see the module docstring. It implements the robot
    interface (`robots.interface.SimulatedRobot`)."""

    def __init__(self, robot: Robot, threshold_m: float, rng: np.random.Generator, container_reach: str = "threshold",
                 fov: tuple[float, float] | None = None, frames: str = "detections"):
        self.robot = robot
        self.fov = tuple(float(v) for v in (robot.camera.fov if fov is None else fov))   # the trial's zoom
        self.frames = frames        # "images": frame() renders pictures (render.py), made at the first
        self._renderer = None
        self.head = (0.0, 0.0)      # pan, tilt (degrees): where move_head last pointed the camera
        self.threshold = max(float(threshold_m), robot.hand.threshold_floor)   # Sec. 3.1: floor 0.5 cm
        self.container_reach = container_reach    # "physics": a move over the container's footprint arrives
        self.rng = rng
        self.dt = 1.0 / robot.physics_rate_hz
        self._k = 0                 # physics steps done; physics time = _k * dt
        self._clock = 0.0           # sim seconds (>= _k * dt)
        self.steps_simulated = 0
        self.steps_skipped = 0
        self._n_spawned = 0
        self._objects: dict[str, _Object] = {}
        h = robot.hand
        self.z_hover = h.hover_height
        self.z_engage = robot.objects.length + h.radius + h.grasp_clearance   # hand centre at the magnet point
        self.z_push = robot.objects.length + h.radius - PUSH_DEPTH            # failed grasp: lowest hand centre
        self._material = physx.PhysxMaterial(FRICTION[0], FRICTION[1], 0.0)
        # Objects are PRISM_SIDES-gon prisms, not SAPIEN's cylinder: its custom-geometry contacts
        # miss a sphere coming down on the rim for some approach directions.
        ang = 2 * np.pi * np.arange(PRISM_SIDES) / PRISM_SIDES
        ring = np.stack([np.cos(ang), np.sin(ang)], axis=1) * (robot.objects.diameter / 2)     # (sides, 2)
        half = robot.objects.length / 2
        self._prism = np.concatenate([np.c_[ring, np.full(PRISM_SIDES, -half)],
                                      np.c_[ring, np.full(PRISM_SIDES, half)]]).astype(np.float32)
        self._prism_volume = 0.5 * PRISM_SIDES * (robot.objects.diameter / 2) ** 2 * np.sin(
            2 * np.pi / PRISM_SIDES) * robot.objects.length

        # PhysX's persistent contact manifolds (PCM) miss a sphere coming down on the rim of a
        # cylinder (or a many-sided convex) for some approach directions: build without them.
        # The config is read when the system is made; put the global back for everyone else.
        before = physx.get_scene_config()
        cfg = physx.get_scene_config()
        cfg.enable_pcm = False
        physx.set_scene_config(cfg)
        try:
            system = physx.PhysxCpuSystem()
        finally:
            physx.set_scene_config(before)
        self.scene = sapien.Scene([system])
        self.scene.set_timestep(self.dt)
        self._physx = system            # stepped directly: Scene.step only calls it
        self._build_table()
        self.containers: dict[str, np.ndarray] = {}
        for side in ("left", "right"):
            cid = robot.arms[side].container
            centre = getattr(robot.containers, side)
            self.containers[cid] = np.array([centre[0], centre[1], robot.landmark_height("container")])
            self._build_container(cid, centre)
        self.arms: dict[str, _Arm] = {side: self._build_hand(side) for side in ("left", "right")}

    # ---- building ---------------------------------------------------------------------------

    def _build_table(self) -> None:
        t = self.robot.table
        b = self.scene.create_actor_builder()
        b.add_box_collision(half_size=[(t.x[1] - t.x[0]) / 2, (t.y[1] - t.y[0]) / 2, t.thickness / 2],
                            material=self._material)
        table = b.build_static(name="table")
        table.set_pose(sapien.Pose([(t.x[0] + t.x[1]) / 2, (t.y[0] + t.y[1]) / 2, -t.thickness / 2]))

    def _build_container(self, cid: str, centre) -> None:
        (sx, sy, sz), w = self.robot.containers.size, self.robot.containers.wall
        b = self.scene.create_actor_builder()
        m = self._material
        b.add_box_collision(sapien.Pose([0, 0, w / 2]), half_size=[sx / 2, sy / 2, w / 2], material=m)
        for sgn in (-1, 1):
            b.add_box_collision(sapien.Pose([sgn * (sx - w) / 2, 0, sz / 2]), half_size=[w / 2, sy / 2, sz / 2], material=m)
            b.add_box_collision(sapien.Pose([0, sgn * (sy - w) / 2, sz / 2]), half_size=[sx / 2 - w, w / 2, sz / 2], material=m)
        c = b.build_static(name=cid)
        c.set_pose(sapien.Pose([centre[0], centre[1], 0.0]))

    def _build_hand(self, side: str) -> _Arm:
        home = self.robot.arms[side].home
        b = self.scene.create_actor_builder()
        b.add_sphere_collision(radius=self.robot.hand.radius, material=self._material)
        e = b.build_kinematic(name=f"hand-{side}")
        e.set_pose(sapien.Pose(list(home)))
        body = e.find_component_by_type(physx.PhysxRigidDynamicComponent)
        return _Arm(side, e, body, MinJerkPath.still(home, 0.0))

    # ---- objects and landmarks --------------------------------------------------------------

    def spawn_object(self) -> str:
        """A new object standing on the table at a uniform position in spawn_x x ±spawn_y, at least
        min_separation from every landmark (and every other object); returns its id 'obj-<n>'."""
        o = self.robot.objects
        x, y, oid = self._spawn_spot([self.containers[c][:2] for c in self.containers]
                                     + [self._pos(i)[:2] for i in self._objects])
        body = physx.PhysxRigidDynamicComponent()
        shape = physx.PhysxCollisionShapeConvexMesh(vertices=self._prism, scale=np.ones(3, dtype=np.float32),
                                                    material=self._material)
        shape.set_collision_groups([1, 1, 0, 0])      # what ActorBuilder gives every shape
        shape.set_density(o.mass / self._prism_volume)
        body.attach(shape)
        body.name = oid
        e = sapien.Entity()
        e.name = oid
        e.add_component(body)
        e.pose = sapien.Pose([x, y, o.length / 2])
        self.scene.add_entity(e)
        self._objects[oid] = _Object(e, body)
        return oid

    def object_poses(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Every object's pose (centre xyz, wxyz quaternion), held ones included: what a camera
        sees (robots/sapien_sim/render.py). Reads the physics state, changes nothing."""
        return {oid: (np.asarray(o.entity.pose.p, dtype=float), np.asarray(o.entity.pose.q, dtype=float))
                for oid, o in self._objects.items()}

    def _pos(self, oid: str) -> np.ndarray:
        return np.asarray(self._objects[oid].entity.pose.p, dtype=float)

    def hand_position(self, arm: str) -> np.ndarray:
        return np.array(self.arms[arm].path.position(self._clock))

    # ---- the head and its camera (robots/interface.py) ----------------------------------------

    def frame(self) -> dict:
        """The camera at the head's pose. Detection frames: the landmarks `in_view`, as pixel
        centroids. Image frames: the world rendered by SAPIEN (robots/sapien_sim/render.py) as a
        PNG, and the legend of the landmarks' hues; the renderer is made at the first picture."""
        pan, tilt = self.head
        if self.frames == "images":
            from protocol.image import encode   # only image trials load OpenCV and the renderer
            from .render import Renderer
            if self._renderer is None:
                self._renderer = Renderer(self.robot)
            rgb, legend = self._renderer.frame(self, pan, tilt, self.fov)
            return {"pan": pan, "tilt": tilt, "fov": list(self.fov), "image": encode(rgb), "legend": legend}
        dets = [{"landmark": lid, "kind": kind, "u": u, "v": v} for lid, kind, u, v in self.in_view()]
        return {"pan": pan, "tilt": tilt, "fov": list(self.fov), "detections": dets}

    # ---- actions -----------------------------------------------------------------------------

    def start_action(self, arm: str, action: str, duration: float,
                     target_xy: np.ndarray | None, landmark: str | None) -> None:
        """Begin an action at the current time, lasting duration s (see module docstring)."""
        if action not in ACTIONS:
            raise ValueError(f"unknown action {action!r}; actions are {ACTIONS}")
        a = self.arms[arm]
        t0, T = self._clock, max(float(duration), self.dt)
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
            a.path = MinJerkPath.through([p0, (p0[0], p0[1], self.z_engage)], [t0, t0 + DESCENT_FRACTION * T])
            a.trigger, a.trigger_t, a.outcome = "magnet", t0 + DESCENT_FRACTION * T, False
            a.t_end, a.z_back = t0 + T, p0[2]
        elif action == "releaseObject" and a.held is not None:
            obj = self._objects[a.held]
            bottom = float(obj.body.compute_global_aabb_tight()[0][2])
            oxy = self._pos(a.held)[:2]
            surface = self.robot.containers.size[2] if self._over_container(oxy, outer=True) else 0.0
            z_drop = p0[2] - max(0.0, bottom - (surface + DROP_GAP))
            t_mid = t0 + DESCENT_FRACTION * T
            a.path = MinJerkPath.through([p0, (p0[0], p0[1], z_drop), p0], [t0, t_mid, t0 + T])
            a.trigger, a.trigger_t = "detach", t_mid
        else:   # noAction, or a grasp while holding / a release while empty: the hand stays, and fails
            a.path = MinJerkPath.still(p0, t0)
            a.outcome = action == "noAction"

    def _fire(self, a: _Arm) -> None:
        """The mid-action event at the bottom of a descent: the magnet, or letting go."""
        kind, t = a.trigger, a.trigger_t
        a.trigger = None
        bottom = a.path.end
        if kind == "magnet":
            t_end, z_back = a.t_end, a.z_back
            lm = a.landmark
            ok = lm is not None and lm in self._objects and lm not in self._held_ids()
            a.offset = float(math.hypot(*(np.array(bottom[:2]) - self._pos(lm)[:2]))) if ok else None
            a.outcome = a.offset is not None and a.offset <= self.threshold
            up = (bottom[0], bottom[1], z_back)
            if a.outcome:
                obj = self._objects[lm]
                pose = obj.entity.pose
                a.held, a.held_q = lm, np.array(pose.q, dtype=float)
                a.held_offset = tuple(float(v) for v in np.asarray(pose.p) - np.array(bottom))
                obj.body.set_kinematic(True)
                a.path = MinJerkPath.through([bottom, up], [t, t_end])
            else:
                low = (bottom[0], bottom[1], self.z_push)
                t_low = t + PUSH_FRACTION * (t_end - t) / (1.0 - DESCENT_FRACTION)
                a.path = MinJerkPath.through([bottom, low, up], [t, t_low, t_end])
        elif kind == "detach":
            obj = self._objects[a.held]
            p = a.path.position(t)
            obj.entity.set_pose(sapien.Pose([p[i] + a.held_offset[i] for i in range(3)], a.held_q))
            obj.body.set_kinematic(False)
            obj.body.set_linear_velocity([0.0, 0.0, 0.0])
            obj.body.set_angular_velocity([0.0, 0.0, 0.0])
            obj.body.wake_up()
            a.held = None
            a.outcome = True

    # ---- physics -----------------------------------------------------------------------------

    def _busy_until(self) -> float:
        """Until when some hand is on a path (inf while a trigger is pending)."""
        if any(a.trigger is not None for a in self.arms.values()):
            return math.inf
        return max(a.path.t_end for a in self.arms.values())

    def _quiet(self, held: set[str]) -> bool:
        """Nothing moves: no hand on a path (checked by the caller) and every free object asleep."""
        return all(o.body.is_sleeping for oid, o in self._objects.items() if oid not in held)

    def _wake_near(self, a: _Arm, p, held: set[str]) -> None:
        """Wake the free objects a low hand (or what it holds) may touch: PhysX does not wake a
        sleeping body for a kinematic one moving into it. A settled object is where it was found
        asleep (a sleeping body does not move), so its position is not read again."""
        r = self.robot.hand.radius + self.robot.objects.diameter + 0.01
        if a.held is not None:
            r += math.hypot(a.held_offset[0], a.held_offset[1]) + self.robot.objects.diameter / 2
        x, y = p[0], p[1]
        for oid, o in self._objects.items():
            if oid in held:
                continue
            if o.settled:               # its distance first: most are far, and then PhysX is not asked
                q = o.rest_p
                if math.hypot(q[0] - x, q[1] - y) < r and o.body.is_sleeping:
                    o.body.wake_up()
            elif o.body.is_sleeping:
                q = o.entity.pose.p
                if math.hypot(q[0] - x, q[1] - y) < r:
                    o.body.wake_up()

    def _plan(self, a: _Arm, k: int, k_end: int) -> None:
        """The hand's positions at physics steps k .. (times (k + 1) dt), up to k_end or the end
        of its path, in one vectorised call (`MinJerkPath.positions`, equal to the per-step
        `position` bit for bit): a path is known when its action starts, so its positions need
        not be worked out one physics step at a time."""
        path = a.path
        k_last = max(k + 1, int(math.ceil(path.t_end / self.dt)) + 1)     # past it: the path's end
        k1 = min(k_end, k_last)
        a.planned, a.plan_k0, a.plan_k1, a.plan_ends, a.plan_held = path, k, k1, k1 == k_last, a.held
        pos = path.positions((np.arange(k, k1) + 1) * self.dt)
        a.plan = list(map(tuple, pos.tolist()))
        # a pose holds float32: the doubles rounded once, here or in the pose's constructor alike
        a.plan32 = pos.astype(np.float32)
        if a.held is not None:
            o = a.held_offset
            a.plan_held32 = np.column_stack([pos[:, 0] + o[0], pos[:, 1] + o[1], pos[:, 2] + o[2]]).astype(np.float32)
            a.plan_held_q32 = a.held_q.astype(np.float32)

    def advance(self, t_end: float) -> list[dict]:
        """Step physics up to t_end; the world events on the way, in time order."""
        if t_end < self._clock - 1e-12:
            raise ValueError(f"advance({t_end}): the world is already at t = {self._clock}")
        events: list[dict] = []
        k_end = int(math.floor(t_end / self.dt + 1e-9))
        arms = tuple(self.arms.values())
        busy_until = self._busy_until()
        held = self._held_ids()
        calm = False        # every free object settled at the last check and nothing able to wake one since
        while self._k < k_end:
            if self._k * self.dt >= busy_until and self._quiet(held):
                self.steps_skipped += k_end - self._k
                self._k = k_end
                break
            t = (self._k + 1) * self.dt
            for a in arms:
                if a.trigger is not None and a.trigger_t <= t:
                    self._fire(a)       # a new path, and maybe a grasp or a release
                    busy_until, held = self._busy_until(), self._held_ids()
                    calm = False
            k = self._k
            for a in arms:
                if a.planned is not a.path or k >= a.plan_k1 or a.held != a.plan_held:
                    if a.planned is a.path and a.plan_ends and a.held == a.plan_held and k >= a.plan_k1:
                        i = a.plan_k1 - 1 - a.plan_k0         # the path's end, as its last planned step
                    else:
                        self._plan(a, k, k_end)
                        i = 0
                else:
                    i = k - a.plan_k0
                p = a.plan[i]
                if p == a.target and a.held == a.target_held:
                    continue        # a hand that stays where it is needs no new target
                a.target, a.target_held = p, a.held
                a.body.set_kinematic_target(sapien.Pose(a.plan32[i]))
                if p[2] < self.z_hover - 1e-6:
                    self._wake_near(a, p, held)
                    calm = False
                if a.held is not None:
                    self._objects[a.held].body.set_kinematic_target(
                        sapien.Pose(a.plan_held32[i], a.plan_held_q32))
            self._physx.step()
            self._k += 1
            self.steps_simulated += 1
            if not calm:
                calm = self._check_objects(t, events, held)
        self._clock = max(self._clock, float(t_end))
        return events

    def _check_objects(self, t: float, events: list[dict], held: set[str]) -> bool:
        """Remove objects that fell below fall_z or came to rest inside a container. A settled
        object (asleep, neither fallen nor placed) costs one question, whether it still sleeps.

        Returns whether every free object is settled. Until something can wake one, the next
        steps' checks would find just that, and `advance` skips them: a sleeping body is woken
        only by an awake body touching it (there is none), by a wake call (a low hand's
        `_wake_near`, a release in `_fire`) or by a hand moving into it (a hand above the hover
        height touches no free object), and each of those makes `advance` check again."""
        rim = self.robot.containers.size[2]
        fall_z = self.robot.fall_z
        gone = None
        calm = True
        for oid, o in self._objects.items():
            if oid in held:
                continue
            body = o.body
            if body.is_sleeping:
                if o.settled:
                    continue
                p = o.entity.get_pose().p
                resting = True
            else:
                o.settled = calm = False
                p = o.entity.get_pose().p
                if p[2] >= fall_z and p[2] >= rim:
                    continue
                v = body.get_linear_velocity()      # |v| as np.linalg.norm computes it, to the bit
                resting = np.sqrt(v.dot(v)) < REST_SPEED
                if resting:
                    w = body.get_angular_velocity()
                    resting = np.sqrt(w.dot(w)) < REST_SPIN
            if p[2] < fall_z:
                events.append({"t": t, "kind": "fallen", "landmark": oid, "container": None})
            elif resting and p[2] < rim and (cid := self._over_container(p, outer=False)) is not None:
                events.append({"t": t, "kind": "placed", "landmark": oid, "container": cid})
            else:
                o.settled = body.is_sleeping
                o.rest_p = p
                calm = calm and o.settled
                continue
            gone = [oid] if gone is None else [*gone, oid]
        for oid in gone or ():
            self.scene.remove_entity(self._objects[oid].entity)
            del self._objects[oid]
        return calm and gone is None
