"""The SAPIEN driver: the driver runtime (robots/runtime.py) around the simulated world.

What is left here is the simulator's own: making the world (robots/sapien_sim/world.py, which
implements the robot interface, detection camera included), the spawning and the oracle's ground truth
(robots/tabletop.py, shared with the kinematic driver). The clock, the protocol and
the log are the runtime's; the score is the orchestrator's (orchestrator/measures/scoring.py).
"""
from __future__ import annotations

from robots.tabletop import TabletopDriver
from robots.sapien_sim.world import World


def make_world(config, robot):
    """The world of the trial's task: the one place the task chooses it. Pick & place: the table
    with its spawning objects and two arms (world.World); Johansson's task (Sec. 5): one arm, the
    bar, the obstacle, the target switch and the support (johansson_world.JohanssonTaskWorld), which
    spawns nothing and whose task ends (`task_done`) when the bar is replaced."""
    return WORLDS[config.task](config, robot)


def _tabletop(config, robot) -> World:
    return World(robot, config.threshold_m, config.rng("sim.world"), config.container_reach, fov=tuple(config.fov),
                 frames=config.frames)


def _johansson(config, robot):
    from robots.sapien_sim.johansson_world import JohanssonTaskWorld
    return JohanssonTaskWorld(robot, config.threshold_m, config.rng("sim.world"), fov=tuple(config.fov))


def _rewards(config, robot) -> World:
    """The rewards task (Sec. 6): the pick & place table with its HRLU and LRHU objects."""
    from robots.tabletop_world import RewardsSpawn

    class RewardsWorld(RewardsSpawn, World):
        pass
    return RewardsWorld(robot, config.threshold_m, config.rng("sim.world"), config.container_reach,
                        fov=tuple(config.fov), frames=config.frames)


# this driver's world of each task, by the task's name (robots/tasks/registry.py)
WORLDS = {"pickplace": _tabletop, "johansson": _johansson, "rewards": _rewards}


class SapienDriver(TabletopDriver):
    def make_robot(self) -> World:
        self.world = make_world(self.config, self.robot)
        return self.world

    def seen(self, frame: dict) -> list[str]:
        """An image frame's landmarks in view, for the log: the simulator's ground truth, whatever
        perception will make of the picture."""
        if "detections" in frame:
            return super().seen(frame)
        return [lid for lid, *_ in self.world.in_view()]


SimService = SapienDriver       # the name tests and older code use
