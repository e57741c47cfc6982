"""Which services make one trial, and how to build each from its role name."""
from __future__ import annotations

from robots.description import robot_named

ROLES = ("sim", "perception", "memory", "arm-left", "arm-right", "gaze")
KIND_OF_ROLE = {"sim": "sim", "perception": "perception", "memory": "memory",
                "arm-left": "arm", "arm-right": "arm", "gaze": "gaze"}
KINDS = ("sim", "perception", "memory", "arm", "gaze")
# Johansson's task (Sec. 5.1) has one arm: the left arm's role does not run (its worker idles)
TASK_ROLES = {"johansson": ("sim", "perception", "memory", "arm-right", "gaze")}


def roles(task: str) -> tuple[str, ...]:
    """The roles a trial of the task runs."""
    return TASK_ROLES.get(task, ROLES)


def build(role: str, trial_id: str, config, bus, robot=None):
    """The service object for a role of a trial (imports are local: a worker loads only its own)."""
    robot = robot or robot_named(config.robot)
    if role == "sim":               # the robot's driver, chosen by name (robots/registry.py)
        from robots.registry import driver_class
        return driver_class(config.driver)(trial_id, config, bus, robot)
    if role == "perception":
        from services.perception.service import PerceptionService
        return PerceptionService(trial_id, config, bus, robot)
    if role == "memory":
        from services.memory.service import MemoryService
        return MemoryService(trial_id, config, bus, robot)
    if role in ("arm-left", "arm-right"):
        if config.task == "johansson":
            if role not in roles(config.task):
                raise ValueError(f"Johansson's task has one arm: no role {role!r}")
            from services.arm.johansson_service import JohanssonArmService
            return JohanssonArmService(trial_id, config, bus, robot, side=role.split("-")[1])
        from services.arm.service import ArmService
        return ArmService(trial_id, config, bus, robot, side=role.split("-")[1])
    if role == "gaze":
        from services.gaze.service import GazeService
        return GazeService(trial_id, config, bus, robot)
    raise ValueError(f"unknown role {role!r}; roles are {', '.join(ROLES)}")
