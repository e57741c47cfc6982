"""The rules both table-top worlds share (robots/sapien_sim/world.py with physics,
robots/kinematic/world.py without; docs/robot-driver.md; paper Sec. 1.2, 3.1), written once:
where a new object appears (the same draws from the same rng, in the same order), which
landmarks there are and where, what the camera sees of them, and how a move's result is judged
(the threshold, raised to the controllers' floor, or with container_reach "physics" the hand over
the container's footprint). What differs, how a hand and an object move (a physics scene or plain
kinematics), stays in each world: `_pos`, `_fire`, `spawn_object`, `start_action`, `advance`.

A world keeps `robot`, `fov`, `head`, `threshold`, `container_reach`, `rng`, `containers` (id ->
centre), `arms` (side -> its hand's state), `_objects` (id -> its object), `_clock` and
`_n_spawned`.
"""
from __future__ import annotations

import math

import numpy as np

from robots.camera import project

DESCENT_FRACTION = 0.4      # grasp/release: share of the duration spent descending to the magnet/drop point
TABLE_POINT = (0.22, 0.15)  # moveToTable goal (x, |y|): on the table, clear of spawn region and containers


class TabletopWorld:
    """The pick & place world's shared rules; it implements most of the robot interface
    (`robots.interface.SimulatedRobot`), the subclass the rest."""

    ARMS = ("left", "right")    # the arms that act
    spawns = True               # new objects appear (Sec. 1.2)
    task_done = False           # pick & place has no end but the trial's duration

    def duration_params(self, action: str) -> tuple[float, float]:
        """(mean, sd) s of an action's completion time (Sec. 3.1, the robot description)."""
        return self.robot.actions[action]

    @property
    def time(self) -> float:
        """Sim seconds."""
        return self._clock

    def objects(self) -> list[str]:
        """Ids of the objects still in the world (held ones included)."""
        return list(self._objects)

    def _spawn_spot(self, others) -> tuple[float, float, str]:
        """(x, y, id) of the next object: uniform in spawn_x x ±spawn_y, at least min_separation from
        every xy in `others` (the landmarks); its id 'obj-<n>'."""
        o = self.robot.objects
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
        return x, y, oid

    def _held_ids(self) -> set[str]:
        return {a.held for a in self.arms.values() if a.held is not None}

    def landmarks(self) -> list[tuple[str, str, np.ndarray]]:
        """(id, kind, true centre xyz) of every object not held and not yet placed/fallen, then the containers."""
        held = self._held_ids()
        out = [(oid, "object", self._pos(oid)) for oid in self._objects if oid not in held]
        return out + [(cid, "container", c.copy()) for cid, c in self.containers.items()]

    def true_xy(self, landmark_id: str) -> np.ndarray:
        """True (x, y) of a landmark; KeyError if it is not (or no longer) in the world."""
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

    def move_head(self, pan: float, tilt: float) -> None:
        """Point the camera; the simulated head gets there exactly (its saccade takes the
        description's gaze.saccade seconds of trial time, which the runtime schedules)."""
        self.head = (float(pan), float(tilt))

    def finish_action(self, arm: str) -> dict:
        """The action's result, called at its end time (after advance to it)."""
        a = self.arms[arm]
        if a.action is None:
            raise RuntimeError(f"finish_action({arm!r}): no action in progress")
        if a.trigger is not None:
            self._fire(a)
        action, lm = a.action, a.landmark
        if action in ("moveToObject", "moveToContainer"):
            hxy = np.array(a.path.end[:2])
            present = lm is not None and (lm in self.containers or (lm in self._objects and lm not in
                                          {o.held for o in self.arms.values() if o is not a}))
            a.offset = float(np.linalg.norm(hxy - self.true_xy(lm))) if present else None
            if action == "moveToContainer" and self.container_reach == "physics":
                # the hand is over the container: whether what it lets go lands inside is for physics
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
        """The container whose (outer or inner) footprint contains xy, if any."""
        (sx, sy, _), w = self.robot.containers.size, self.robot.containers.wall
        hx, hy = (sx / 2, sy / 2) if outer else (sx / 2 - w, sy / 2 - w)
        for cid, c in self.containers.items():
            if abs(xy[0] - c[0]) <= hx and abs(xy[1] - c[1]) <= hy:
                return cid
        return None

    def in_view(self) -> list[tuple[str, str, float, float]]:
        """Ground truth: (id, kind, u, v) of every landmark on the table whose true centre projects
        into the image at the head's pose (robots/camera.py's pinhole model)."""
        pan, tilt = self.head
        cam = self.robot.camera
        lms = self.landmarks()
        if not lms:
            return []
        pts = np.array([p for _, _, p in lms], dtype=float)
        uv, vis = project(np.asarray(self.robot.head.position), pan, tilt, pts, cam.width, cam.height, self.fov)
        return [(lid, kind, float(uv[i, 0]), float(uv[i, 1])) for i, (lid, kind, _) in enumerate(lms) if vis[i]]


class RewardsSpawn:
    """The rewards task's spawner (the paper's Sec. 6; robots/tasks/rewards.toml), mixed into a
    table-top world before it. A new object is of the kind that has fewer objects in the world now
    (held ones included), so the table offers both kinds in numbers within one of each other
    whatever a strategy picks; ties go to the kinds in turn, in the description's order (the first
    object is the first kind's, the second the other's, the third breaks the next tie: hr-1, lr-2, lr-3). Each kind appears uniformly in its own region, on either arm's side
    with probability 1/2, at least min_separation from every landmark: HRLU objects near the head
    and the midline, where the camera's noise is least; LRHU objects far and out to the side, where
    it is most (docs/choices.md, "The rewards task"). Its object ids are `<prefix>-<n>`, from which
    every service reads the kind. Everything else is the world's own."""

    _ties = 0

    def _next_kind(self):
        from robots.tasks.rewards import rewards_layout
        lay = rewards_layout()
        count = {k: 0 for k in lay.order}
        for oid in self._objects:
            k = lay.kind_of(oid)
            if k is not None and k.name in count:
                count[k.name] += 1
        fewest = min(count.values())
        tied = [k for k in lay.order if count[k] == fewest]
        if len(tied) == 1:
            return lay.kinds[tied[0]]
        kind = tied[self._ties % len(tied)]
        self._ties += 1
        return lay.kinds[kind]

    def _spawn_spot(self, others) -> tuple[float, float, str]:
        kind = self._next_kind()
        sep = self.robot.objects.min_separation
        for _ in range(1000):
            x = self.rng.uniform(*kind.spawn_x)
            y = self.rng.uniform(*kind.spawn_y) * (1.0 if self.rng.random() < 0.5 else -1.0)
            if all(math.hypot(x - p[0], y - p[1]) >= sep for p in others):
                break
        else:
            raise RuntimeError(f"spawn_object: no free spot for a {kind.label} object at least {sep} m from the "
                               f"{len(others)} landmarks after 1000 tries; spawn fewer objects")
        self._n_spawned += 1
        return x, y, f"{kind.prefix}-{self._n_spawned}"
