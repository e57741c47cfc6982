"""Which services make one trial, and how to build each from its role name."""
from __future__ import annotations

from orchestrator.tasks import task_hooks
from protocol.graph import WORKERS
from robots.description import robot_named
from robots.tasks.registry import task_named

# A trial's roles; each is also the login its worker serves under (protocol/graph.py, docs/security.md)
ROLES = WORKERS            # sim, perception, memory, arm-left, arm-right, gaze
KIND_OF_ROLE = {"sim": "sim", "perception": "perception", "memory": "memory",
                "arm-left": "arm", "arm-right": "arm", "gaze": "gaze"}
KINDS = ("sim", "perception", "memory", "arm", "gaze")


def roles(task: str | None) -> tuple[str, ...]:
    """The roles a trial of the task runs: an arm's role only for the task's arms (Johansson's task,
    Sec. 5.1, has one: the other arm's role does not run, its worker idles)."""
    arms = task_named(task).arms
    return tuple(r for r in ROLES if KIND_OF_ROLE[r] != "arm" or r.split("-")[1] in arms)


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
        if role not in roles(config.task):
            raise ValueError(f"{task_named(config.task).title} has one arm: no role {role!r}")
        return task_hooks(config.task).arm_service()(trial_id, config, bus, robot, side=role.split("-")[1])
    if role == "gaze":
        from services.gaze.service import GazeService
        return GazeService(trial_id, config, bus, robot)
    raise ValueError(f"unknown role {role!r}; roles are {', '.join(ROLES)}")
