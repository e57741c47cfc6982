"""The tasks by name: one `Task` object each, holding what every floor may know of a task.

Pick & place (Sec. 1.2, 3.1, 4), Johansson's task (Sec. 5) and the rewards task (Sec. 6) are each one `Task`, found by
name with `task_named`. Code that behaves differently per task asks the task object (its SMDP,
its start state, which arms act, its landmarks, whether its learning has episode rules) instead
of comparing the task's name; the parts of a task that live on higher floors (the arm service,
the gaze's view of an arm, the simulated world, the stored measures and the report section) are
kept in tables keyed by `Task.name` on their own floors (orchestrator/tasks.py gathers the
orchestrator's). This module and the task's own modules (robots/tasks/, the Johansson modules of
services/ and orchestrator/) are the only places a task's name is spelled out in a comparison
(tests/architecture/test_task_object.py checks that).

The names are those of protocol.config.TASKS, the wire contract's list; a test pins that both
list the same tasks.
"""
from __future__ import annotations

from dataclasses import dataclass

from robots.tasks import LANDMARK_IDS, johansson_layout
from robots.tasks.smdp import (JOHANSSON, JOHANSSON_START, PICKPLACE, PICKPLACE_START, REWARDS, REWARDS_START,
                               TaskSMDP)


@dataclass(frozen=True)
class Task:
    name: str                       # protocol.config.TASKS
    title: str                      # how a person calls it
    section: str                    # where the paper sets it
    smdp: TaskSMDP                  # its states, actions, durations (robots/tasks/smdp.py)
    start: tuple                    # the arm's state at a trial's start
    one_arm: bool                   # Sec. 5.1: one arm acts (which: `arms`); else both, left and right
    landmarks: tuple[str, ...]      # its fixed landmarks' ids; () when objects appear (Sec. 1.2)
    learning_variants: bool         # its Q-table has episode-rule and discount-unit variants
    named_in_labels: bool           # a condition's label names the task (pick & place, the paper's main task, goes unnamed)

    @property
    def arms(self) -> tuple[str, ...]:
        """The sides whose arm acts in this task (Johansson's: the one of robots/tasks/johansson.toml)."""
        return (johansson_layout().arm,) if self.one_arm else ("left", "right")


PICK_PLACE = Task(name=PICKPLACE.name, title="pick & place", section="Sec. 1.2, 4", smdp=PICKPLACE,
                  start=PICKPLACE_START, one_arm=False, landmarks=(), learning_variants=True,
                  named_in_labels=False)
JOHANSSONS = Task(name=JOHANSSON.name, title="Johansson's task", section="Sec. 5", smdp=JOHANSSON,
                  start=JOHANSSON_START, one_arm=True, landmarks=LANDMARK_IDS, learning_variants=False,
                  named_in_labels=True)

# the experiment the paper proposes to tell RU from RUG (Sec. 6): pick & place with HRLU and LRHU
# objects (robots/tasks/rewards.toml); one Q-table, learnt by the default episode rule
REWARDS_TASK = Task(name=REWARDS.name, title="the rewards task", section="Sec. 6", smdp=REWARDS,
                    start=REWARDS_START, one_arm=False, landmarks=(), learning_variants=False,
                    named_in_labels=True)

TASKS: dict[str, Task] = {t.name: t for t in (PICK_PLACE, JOHANSSONS, REWARDS_TASK)}
DEFAULT = PICK_PLACE                # a trial's task unless it says otherwise (protocol.config.TrialConfig.task)


def task_named(name: str | None) -> Task:
    """The task of this name ("" or None: the default, pick & place); ValueError naming the known ones."""
    if not name:
        return DEFAULT
    try:
        return TASKS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown task {name!r}; choose one of: {', '.join(TASKS)}") from None
