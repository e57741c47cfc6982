"""The learnt models a trial's services use, and the check that they were made for its robot.

docs/architecture.md, 'The robot description'. Each model records the sha256 of the robot
description it was learnt for (meta.robot_sha256, written by `gazelab learn`); a service refuses
to start on a model made for another description, saying which file to relearn and how. The
orchestrator runs the same check before a trial starts (`check_models`), so a mismatch fails at
once, with the same message, on either transport.

The shipped models are made for the shipped gazebot. A model made for another description (a
variant such as robots/gazebot-sharp.toml, a package's own robot, a description given by path)
lives in the model cache by the description's hash and the shipped file's name:
`<models home>/<sha256[:16]>/<file>`, the models home being $GAZELAB_HOME/models, else
$XDG_CACHE_HOME/gazelab/models, else ~/.cache/gazelab/models (a user's own folder, never the
installed package). `gazelab learn ... --robot NAME|PATH` writes there; a service uses the cached
file when there is one for its robot's hash, else the shipped one (`located`), and the hash check
names the robot and the command that makes its model. `gazelab sweep robustness` fills the cache
for the variants it runs (orchestrator/run/robustness.py); the local pool's workers see it,
workers on other hosts do not.
"""
from __future__ import annotations

import functools
import os
import shlex
from dataclasses import dataclass
from pathlib import Path

from robots.description import DEFAULT_ROBOT, ModelMismatch, Robot, check_made_for
from robots.tasks.registry import task_named
from services.arm.qlearning import RULE, QTable, qtable_path
from services.gaze.search_model import DEFAULT_PATH, SearchModel
from services.perception.observation_model import ObservationModel, shipped_path

ROOT = Path(__file__).resolve().parents[1]       # the repository (services/models.py)


def models_home() -> Path:
    """Where the models of robot descriptions other than gazebot are kept, by hash (module docstring)."""
    if os.environ.get("GAZELAB_HOME"):
        return Path(os.environ["GAZELAB_HOME"]).expanduser() / "models"
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base).expanduser() / "gazelab" / "models"


CACHE = models_home()                             # learnt models of other robot descriptions, by hash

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
    return f" --robot {shlex.quote(config.robot)}" if config.robot else ""


def _out(config, shipped: Path, robot: Robot | None) -> str:
    """Where the relearn command writes: for gazebot its shipped file (--out), for another robot
    nothing to add, since `gazelab learn --robot` writes into the model cache by the robot's hash."""
    return "" if robot is not None and not is_gazebot(config.robot) else f" --out {shown(shipped)}"


def is_gazebot(name: str) -> bool:
    """Whether a trial's robot is the shipped gazebot, whose models are the shipped files."""
    return (name or DEFAULT_ROBOT.stem) == DEFAULT_ROBOT.stem


def robot_label(config) -> str:
    """The trial's robot as the trial names it (a name or a path), for messages."""
    return config.robot or "gazebot"


def cached_path(shipped: Path, robot: Robot) -> Path:
    """Where the model cache keeps the model of `shipped`'s name made for `robot`."""
    return CACHE / robot.sha256[:16] / Path(shipped).name


def located(shipped: Path, robot: Robot | None) -> Path:
    """The file a service reads: the cached model for this robot's hash if there is one, else the shipped."""
    if robot is not None:
        c = cached_path(shipped, robot)
        if c.exists():
            return c
    return Path(shipped)


def _qtable_args(config) -> tuple[str, str, str]:
    return config.task, config.learning_rule, getattr(config, "discount_unit", "second")


def qtable_model(config, robot: Robot | None = None) -> Model:
    """The task's Q-table (pick & place: of the trial's episode rule and discount unit; Johansson's has one)."""
    task, rule, unit = _qtable_args(config)
    shipped = qtable_path(task, rule, unit)
    where = located(shipped, robot)
    path = shown(where)
    flag = "" if rule == RULE or not task_named(task).learning_variants else " --rule " + rule
    flag += "" if unit == "second" else " --discount-unit " + unit
    return Model("qtable", path, f"gazelab learn qtable --task {task}{flag}{_robot_flag(config)}"
                                 f"{_out(config, shipped, robot)}",
                 lambda: _load(QTable.load, where))


def om_model(config, robot: Robot | None = None) -> Model:
    mode = config.range_mode
    where = located(shipped_path(mode), robot)
    path = shown(where)
    return Model("om", path, f"gazelab learn om{'' if mode == 'support_plane' else ' --range-mode ' + mode}"
                             f"{_robot_flag(config)}{_out(config, shipped_path(mode), robot)}",
                 lambda: _om(where, mode))


def search_model(config, robot: Robot | None = None) -> Model:
    where = located(DEFAULT_PATH, robot)
    path = shown(where)
    return Model("search", path, f"gazelab learn search{_robot_flag(config)}{_out(config, DEFAULT_PATH, robot)}",
                 lambda: _load(SearchModel.load, where))


@functools.lru_cache(maxsize=16)
def _load(loader, path: Path):
    return loader(path)


def _om(path: Path, mode: str):
    om = _load(_om_loader(), path)
    made = om.meta.get("range_mode", mode)
    if made != mode:
        raise ValueError(f"{path} was learnt with range_mode {made!r}, not {mode!r}")
    return om


def _om_loader():
    return ObservationModel.load


def load_qtable(config, robot: Robot | None):
    """The Q-table a service of this trial reads (the cached one for a variant robot)."""
    return qtable_model(config, robot).loader()


def load_om(config, robot: Robot | None):
    """The observation model a service of this trial reads (the cached one for a variant robot)."""
    return om_model(config, robot).loader()


def load_search(config, robot: Robot | None):
    """The visual search model a service of this trial reads (the cached one for a variant robot)."""
    return search_model(config, robot).loader()


def models_of(kind: str, config, robot: Robot | None = None) -> list[Model]:
    """The learnt models a service kind reads in this trial."""
    if kind == "arm":
        return [qtable_model(config, robot)]
    if kind == "gaze":
        out = []
        if config.strategy in MODEL_STRATEGIES or config.visual_search == "on":
            out += [qtable_model(config, robot), om_model(config, robot)]
        if config.visual_search == "on":
            out.append(search_model(config, robot))
        return out
    if kind == "memory":
        return [] if config.strategy == "oracle" else [om_model(config, robot)]
    return []


def check_models(config, robot: Robot, kinds=("arm", "gaze", "memory")) -> None:
    """Raise ModelMismatch (robots/description.py) for the first model of these kinds that was
    made for another robot description than `robot`."""
    seen = set()
    for kind in kinds:
        for m in models_of(kind, config, robot):
            if m.path not in seen:
                seen.add(m.path)
                check_made_for(m.meta(), robot, m.path, m.relearn, robot_label(config))
                check_task_rewards(m.meta(), m.path, m.relearn)


def check_task_rewards(meta: dict, path, relearn: str) -> None:
    """Raise ModelMismatch if a Q-table learnt for the rewards task (meta `task_rewards`) was learnt
    with other rewards than robots/tasks/rewards.toml declares now."""
    made = meta.get("task_rewards")
    if made is None:
        return
    from robots.tasks.rewards import rewards_layout
    now = {k.name: k.reward for k in rewards_layout().kinds.values()}
    if {k: float(v) for k, v in made.items()} != now:
        raise ModelMismatch(f"{path} was learnt with the rewards {made}, not the {now} robots/tasks/rewards.toml "
                            f"declares: relearn it with `{relearn}`")
