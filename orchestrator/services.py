"""Which services make one trial, and how to build each from its role name."""
from __future__ import annotations

from robots.description import robot_named

ROLES = ("sim", "perception", "memory", "arm-left", "arm-right", "gaze")
KIND_OF_ROLE = {"sim": "sim", "perception": "perception", "memory": "memory",
                "arm-left": "arm", "arm-right": "arm", "gaze": "gaze"}
KINDS = ("sim", "perception", "memory", "arm", "gaze")


def build(role: str, trial_id: str, config, bus, robot=None):
    """The service object for a role of a trial (imports are local: a worker loads only its own)."""
    robot = robot or robot_named(config.robot)
    if role == "sim":
        if config.driver == "kinematic":
            from robots.kinematic.driver import KinematicSimService
            return KinematicSimService(trial_id, config, bus, robot)
        from robots.sapien_sim.driver import SimService
        return SimService(trial_id, config, bus, robot)
    if role == "perception":
        from services.perception.service import PerceptionService
        return PerceptionService(trial_id, config, bus, robot)
    if role == "memory":
        from services.memory.service import MemoryService
        return MemoryService(trial_id, config, bus, robot)
    if role in ("arm-left", "arm-right"):
        from services.arm.service import ArmService
        return ArmService(trial_id, config, bus, robot, side=role.split("-")[1])
    if role == "gaze":
        from services.gaze.service import GazeService
        return GazeService(trial_id, config, bus, robot)
    raise ValueError(f"unknown role {role!r}; roles are {', '.join(ROLES)}")
