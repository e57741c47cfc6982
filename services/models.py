"""The learnt models a trial's services use, and the check that they were made for its robot.

docs/architecture.md, 'The robot description'. Each model records the sha256 of the robot
description it was learnt for (meta.robot_sha256, written by `gazelab learn`); a service refuses
to start on a model made for another description, saying which file to relearn and how. The
orchestrator runs the same check before a trial starts (`check_models`), so a mismatch fails at
once, with the same message, on either transport.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from robots.description import Robot, check_made_for
from services.arm.qlearning import RULE, default_qtable, qtable_path
from services.gaze.search import DEFAULT_PATH, default_search_model
from services.perception.observation_model import default_model, shipped_path

ROOT = Path(__file__).resolve().parents[1]       # the repository (services/models.py)

MODEL_STRATEGIES = ("unc", "ru", "rug")       # the gaze models of Sec. 3.5: they read the OM and the Q-table


@dataclass(frozen=True)
class Model:
    what: str            # qtable | om | search
    path: str
    relearn: str         # the command that makes it again for the trial's robot

    loader: object       # () -> the model, as the services load it (cached)

    def meta(self) -> dict:
        return self.loader().meta


def shown(path: Path) -> str:
    """A model's path as a user in the repository types it."""
    try:
        return str(path.relative_to(ROOT))
    except ValueError:
        return str(path)


def _robot_flag(config) -> str:
    return f" --robot {config.robot}" if config.robot else ""


def qtable_model(config) -> Model:
    """The task's Q-table (pick & place: of the trial's episode rule; Johansson's has one)."""
    task, rule = config.task, config.learning_rule
    path = shown(qtable_path(task, rule))
    flag = "" if rule == RULE or task != "pickplace" else " --rule " + rule
    return Model("qtable", path, f"gazelab learn qtable --task {task}{flag}{_robot_flag(config)} --out {path}",
                 lambda: default_qtable(task, rule))


def om_model(config) -> Model:
    mode, path = config.range_mode, shown(shipped_path(config.range_mode))
    return Model("om", path, f"gazelab learn om{'' if mode == 'support_plane' else ' --range-mode ' + mode}"
                             f"{_robot_flag(config)} --out {path}", lambda: default_model(mode))


def search_model(config) -> Model:
    path = shown(DEFAULT_PATH)
    return Model("search", path, f"gazelab learn search{_robot_flag(config)} --out {path}", default_search_model)


def models_of(kind: str, config) -> list[Model]:
    """The learnt models a service kind reads in this trial."""
    if kind == "arm":
        return [qtable_model(config)]
    if kind == "gaze":
        out = []
        if config.strategy in MODEL_STRATEGIES or config.visual_search == "on":
            out += [qtable_model(config), om_model(config)]
        if config.visual_search == "on":
            out.append(search_model(config))
        return out
    return []


def check_models(config, robot: Robot, kinds=("arm", "gaze")) -> None:
    """Raise ModelMismatch (robots/description.py) for the first model of these kinds that was
    made for another robot description than `robot`."""
    seen = set()
    for kind in kinds:
        for m in models_of(kind, config):
            if m.path not in seen:
                seen.add(m.path)
                check_made_for(m.meta(), robot, m.path, m.relearn)
