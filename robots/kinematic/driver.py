"""The kinematic driver: the driver runtime (robots/runtime.py) around KinematicWorld.

The runtime owns the clock, the protocol and the log. This module says only which robot it
drives; what else happens in its world as a simulator (the task's spawning, Sec. 1.2, and the
oracle bound's ground truth) is robots/tabletop.py's, shared with the SAPIEN driver. A real robot's driver needs `make_robot` alone
(docs/robot-driver.md).
"""
from __future__ import annotations

from robots.kinematic.world import KinematicWorld
from robots.tabletop import TabletopDriver


from robots.tabletop_world import RewardsSpawn



class KinematicRewardsWorld(RewardsSpawn, KinematicWorld):
    """The rewards task (Sec. 6) without physics: the kinematic table with HRLU and LRHU objects."""


# the tasks whose world this driver has, by the task's name (robots/tasks/registry.py)
WORLDS = {"pickplace": KinematicWorld, "rewards": KinematicRewardsWorld}


class KinematicDriver(TabletopDriver):
    """The `sim` role over KinematicWorld (registered as "kinematic")."""

    def make_robot(self) -> KinematicWorld:
        if self.config.task not in WORLDS:
            raise ValueError(f"the kinematic driver has the pick & place and rewards tasks only, not "
                             f"{self.config.task!r}: use --driver sapien")
        if self.config.frames != "detections":
            raise ValueError("the kinematic driver sends detection frames only (it renders no pictures): "
                             "use --driver sapien for --frames images")
        self.world = WORLDS[self.config.task](self.robot, self.config.threshold_m, self.config.rng("sim.world"),
                                              self.config.container_reach, fov=tuple(self.config.fov))
        return self.world
