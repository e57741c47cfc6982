"""The kinematic driver: the driver runtime (robots/runtime.py) around KinematicWorld.

The runtime owns the clock, the protocol and the log. This module says only which robot it
drives and what else happens in its world, as a simulator: the task's spawning (Sec. 1.2: the
initial objects, one more every spawn interval, and a new one whenever one is placed or falls)
and the oracle bound's ground truth; the same rules as the SAPIEN driver's
(robots/sapien_sim/driver.py). A real robot's driver needs `make_robot` alone
(docs/robot-driver.md).
"""
from __future__ import annotations

from robots.kinematic.world import KinematicWorld
from robots.runtime import DriverRuntime


class KinematicDriver(DriverRuntime):
    """The `sim` role over KinematicWorld (registered as "kinematic")."""

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.world: KinematicWorld | None = None
        self.next_spawn = self.config.spawn_interval_s

    def make_robot(self) -> KinematicWorld:
        if self.config.task != "pickplace":
            raise ValueError(f"the kinematic driver has the pick & place task only, not {self.config.task!r}: "
                             "use --driver sapien")
        if self.config.frames != "detections":
            raise ValueError("the kinematic driver sends detection frames only (it renders no pictures): "
                             "use --driver sapien for --frames images")
        self.world = KinematicWorld(self.robot, self.config.threshold_m, self.config.rng("sim.world"),
                                    self.config.container_reach, fov=tuple(self.config.fov))
        return self.world

    def on_start(self):
        for _ in range(self.config.initial_objects):
            self.spawn()

    def timers(self):
        return [(self.next_spawn, "spawn")]

    def on_timer(self, name: str):
        self.spawn()
        self.next_spawn += self.config.spawn_interval_s

    def on_world_event(self, ev: dict):
        self.spawn()

    def spawn(self):
        lid = self.world.spawn_object()
        self.log("world", "spawned", {"landmark": lid, "xy": [float(v) for v in self.world.true_xy(lid)]})

    def truth(self) -> dict:
        """The oracle bound only (not in the paper): every landmark on the table at its true centre."""
        if self.config.strategy != "oracle":
            return {}
        return {"truth": [{"landmark": lid, "kind": kind, "xy": [float(p[0]), float(p[1])]}
                          for lid, kind, p in self.world.landmarks()]}
