"""The kinematic driver: the sim's service with the SAPIEN world replaced by KinematicWorld.

Everything the protocol asks of a driver (the event clock, seq numbers, awaited answers,
timeouts, the camera frame, the log) is the shared driver code's; this module only says which
world it drives. A driver for a real robot replaces the world in the same way
(docs/robot-driver.md).
"""
from __future__ import annotations

import time

from protocol.messages import ARMS
from robots.kinematic.world import KinematicWorld
from robots.sapien_sim.driver import SimService


class KinematicSimService(SimService):
    """The `sim` role over KinematicWorld (config.driver = "kinematic")."""

    def start(self):
        # SimService.start with KinematicWorld for World (until the driver runtime takes a world)
        if self.config.task != "pickplace":
            raise ValueError(f"the kinematic driver has the pick & place task only, not {self.config.task!r}: "
                             "use --driver sapien")
        if self.config.frames != "detections":
            raise ValueError("the kinematic driver sends detection frames only (it renders no pictures): "
                             "use --driver sapien for --frames images")
        self.started_wall = time.perf_counter()
        self.world = KinematicWorld(self.robot, self.config.threshold_m, self.config.rng("sim.world"),
                                    self.config.container_reach, fov=tuple(self.config.fov))
        for _ in range(self.config.initial_objects):
            self.spawn()
        x, y = self.robot.head.home_fixation
        self.fixation = self.aim(None, [x, y, self.robot.landmark_height("object")])
        self.log("trial", "start", {"config": self.config.to_dict()})
        self.emit("start", acting=list(ARMS), frame=True)
