"""The SAPIEN driver: the driver runtime (robots/runtime.py) around the simulated world.

What is left here is the simulator's own: making the world (robots/sapien_sim/world.py, which
implements the robot interface, detection camera included), the task's spawning (Sec. 1.2: the
initial objects, one more every spawn interval, and a new one whenever one is placed or falls)
and, for the oracle bound only, the ground truth the events carry. The clock, the protocol and
the log are the runtime's; the score is the orchestrator's (orchestrator/scoring.py).
"""
from __future__ import annotations

import math

from robots.runtime import DriverRuntime
from robots.sapien_sim.world import World


def make_world(config, robot):
    """The world of the trial's task: the one place the task chooses it. Pick & place: the table
    with its spawning objects and two arms (world.World); Johansson's task (Sec. 5): one arm, the
    bar, the obstacle, the target switch and the support (johansson_world.JohanssonTaskWorld), which
    spawns nothing and whose task ends (`task_done`) when the bar is replaced."""
    if config.task == "johansson":
        from robots.sapien_sim.johansson_world import JohanssonTaskWorld
        return JohanssonTaskWorld(robot, config.threshold_m, config.rng("sim.world"), fov=tuple(config.fov))
    return World(robot, config.threshold_m, config.rng("sim.world"), config.container_reach, fov=tuple(config.fov),
                 frames=config.frames)


class SapienDriver(DriverRuntime):
    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.world: World | None = None
        self.next_spawn = self.config.spawn_interval_s

    def make_robot(self) -> World:
        self.world = make_world(self.config, self.robot)
        return self.world

    def on_start(self):
        if getattr(self.world, "spawns", True):
            for _ in range(self.config.initial_objects):
                self.spawn()
        else:
            self.next_spawn = math.inf

    def timers(self):
        return [(self.next_spawn, "spawn")]

    def on_timer(self, name: str):
        self.spawn()
        self.next_spawn += self.config.spawn_interval_s

    def on_world_event(self, ev: dict):
        if getattr(self.world, "spawns", True) and ev["kind"] in ("placed", "fallen"):
            self.spawn()        # Sec. 1.2: a new object whenever one is placed or falls

    def spawn(self):
        lid = self.world.spawn_object()
        self.log("world", "spawned", {"landmark": lid, "xy": [float(v) for v in self.world.true_xy(lid)]})

    def seen(self, frame: dict) -> list[str]:
        """An image frame's landmarks in view, for the log: the simulator's ground truth, whatever
        perception will make of the picture."""
        if "detections" in frame:
            return super().seen(frame)
        return [lid for lid, *_ in self.world.in_view()]

    def truth(self) -> dict:
        """The oracle bound only (not in the paper): the true centre of every landmark on the table,
        for memory to hold as Dirac beliefs. No other strategy's events carry it."""
        if self.config.strategy != "oracle":
            return {}
        return {"truth": [{"landmark": lid, "kind": kind, "xy": [float(p[0]), float(p[1])]}
                          for lid, kind, p in self.world.landmarks()]}


SimService = SapienDriver       # the name tests and older code use
