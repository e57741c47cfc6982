"""The numbers the paper leaves open as a sweep, and the models a variant camera needs for it.

The sweep `robustness` (`gazelab sweep robustness`) runs the experiments of Sec. 4.1
(sensitivity: thresholds) and Sec. 4.2 (observation noise) once per setting of the unknowns,
the product of
  camera            robots/gazebot.toml (calibrated: docs/choices.md, "The camera's noise,
                    calibrated"), or robots/gazebot-coarse.toml: the camera before that calibration,
                    acuity and odometry noise x1/0.6 (Sec. 3.4.1 names both sources and gives
                    neither number); its
                    observation model and Q-tables are learnt for it into the model cache
                    (services/models.py) before the sweep starts (`learn_missing_models`)
  forgetting_clock  timer | frames (docs/choices.md, "Switches")
  discount_unit     second | decision
with the paper's five strategies and ROBUSTNESS_TRIALS trials per cell. Each (experiment,
setting) is one experiment of the store, named `robustness-<experiment>:<setting>`.

The report's section on it is orchestrator/report/robustness.py. Pure but for
`learn_missing_models`, which writes learnt models into the cache.
"""
from __future__ import annotations

import dataclasses
import itertools
import sys

PREFIX = "robustness-"
BASES = ("sensitivity", "noise")             # Sec. 4.1 and 4.2
COARSE = "gazebot-coarse"
# field -> its values, gazebot's (the defaults) first
UNKNOWNS = {"robot": ("", COARSE), "forgetting_clock": ("timer", "frames"), "discount_unit": ("second", "decision")}
ROBUSTNESS_TRIALS = 8                        # 3200 trials, about 18 min on 2 cores: docs/results.md, "The unknowns"


def settings() -> list[dict]:
    """Every setting of the unknowns, gazebot's defaults first."""
    return [dict(zip(UNKNOWNS, combo)) for combo in itertools.product(*UNKNOWNS.values())]


def setting_key(setting: dict) -> str:
    """A setting as it is named in the experiments: `gazebot,timer,second`."""
    return ",".join([setting.get("robot") or "gazebot"] + [str(setting[k]) for k in list(UNKNOWNS)[1:]])


def camera_scale(robot: str) -> float:
    """A camera's noise against gazebot's (acuity sd over gazebot's acuity sd)."""
    from robots.description import robot_named
    return robot_named(robot).perception.acuity_sd_deg / robot_named("").perception.acuity_sd_deg


def setting_label(setting: dict) -> str:
    """What a reader sees: `camera x1.67, frames clock, per decision`."""
    return (f"camera x{camera_scale(setting.get('robot', '')):.3g}, {setting['forgetting_clock']} clock, "
            f"per {setting['discount_unit']}")


def experiment_name(base: str, setting: dict) -> str:
    return f"{PREFIX}{base}:{setting_key(setting)}"


def parse_name(name: str) -> tuple[str, str] | None:
    """(base experiment, setting key) of a robustness experiment's name, else None."""
    if not name.startswith(PREFIX) or ":" not in name:
        return None
    base, key = name[len(PREFIX):].split(":", 1)
    return base, key


def experiments(base_experiments: dict, strategies: tuple[str, ...]) -> dict:
    """The sweep's experiments (orchestrator.run.sweep.Experiment): each base experiment's grid with a
    setting's values fixed, for `strategies` (the paper's five: the oracle takes part in no claim)."""
    out = {}
    for s in settings():
        for base in BASES:
            b = base_experiments[base]
            name = experiment_name(base, s)
            out[name] = dataclasses.replace(b, name=name, fixed={**b.fixed, **s}, strategies=strategies)
    return out


def learn_missing_models(configs, say=lambda m: print(m, file=sys.stderr)) -> list[str]:
    """Learn into the model cache every model the trials need for a robot description other than
    the shipped gazebot (a variant such as gazebot-coarse) that has none made for it; returns the
    files written. The shipped gazebot's models are never relearnt here: a mismatch there is the
    trial's error, naming the command."""
    from robots.description import DEFAULT_ROBOT, robot_named
    from services import models as m

    written, seen = [], set()
    for c in configs:
        if (c.robot or DEFAULT_ROBOT.stem) == DEFAULT_ROBOT.stem:
            continue
        robot = robot_named(c.robot)
        for kind in ("arm", "gaze", "memory"):
            for model in m.models_of(kind, c, robot):
                key = (robot.sha256, model.what, model.path)
                if key in seen:
                    continue
                seen.add(key)
                if model.meta().get("robot_sha256") == robot.sha256:
                    continue
                path = m.cached_path(m.ROOT / model.path, robot)
                say(f"learning the {model.what} for robot {c.robot} ({robot.sha256[:12]}...) into {m.shown(path)}")
                _learn(model.what, c, robot, path)
                written.append(str(path))
    return written


def _learn(what: str, config, robot, path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    if what == "om":
        from services.perception.learn import learn_om
        from services.perception.triangulation import PerceptionParams
        learn_om(robot, PerceptionParams.of(robot, range_mode=config.range_mode)).save(path)
    elif what == "qtable":
        from services.arm.qlearning import learn_qtable
        learn_qtable(robot, task=config.task, rule=config.learning_rule, discount_unit=config.discount_unit).save(path)
    else:
        from services.gaze.learn_search import learn_search
        learn_search(robot).save(path)
