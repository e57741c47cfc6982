"""Manipulation tasks as semi-Markov decision processes (Sec. 3.1, 5.1).

Owns the discrete state spaces, the action sets, the action durations and the
pick & place transition semantics under full observability. A `TaskSMDP` is a factorised
state space (named state variables, each with named values) plus named actions; a state
index is the row-major position of its values (the first variable varies slowest).

Pick & place (`PICKPLACE`, Sec. 3.1): armPosition x handStatus x tableStatus = 16 states,
the six actions of `robots.description.ACTIONS`. What each action does, on the world
(arm position, hand, objects on the arm's side of the table), is `pickplace_effect`; the
simulated robot does exactly this at execution, with location uncertainty on top:

* moveToObject -> onObject, if an object is on the table; else the arm stays where it is.
* moveToTable -> onTable.   moveToContainer -> onContainer.
* graspObject: onObject & empty -> grasping (the object leaves the table); else no effect.
* releaseObject, when grasping: onContainer -> the object is placed, hand empty;
  onObject / onTable (on or over the table) -> the object is put back on the table, hand
  empty; outsideTable -> the object falls and is lost, hand empty. Empty hand: no effect.
* noAction: nothing.
No arm action leads to outsideTable: it is only the start (rest) position.

Durations (Sec. 3.1): each action's completion time k_a is drawn from its Gaussian
(mean, sd) in the robot description, clipped below at `robot.min_duration`; noAction
is exactly its mean (0.01 s). A Johansson task (Sec. 5.1: 10 arm positions x grasp x
target, 11 actions, every moveToX timed as moveToObject) is another `TaskSMDP` whose
`duration_of` maps its actions onto the description's timing entries.
"""
from __future__ import annotations

import itertools
from collections import namedtuple
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from robots.description import ACTIONS, Robot


@dataclass(frozen=True)
class TaskSMDP:
    """A factorised discrete SMDP: state variables (name, values) and named actions."""

    name: str
    variables: tuple[tuple[str, tuple[str, ...]], ...]
    actions: tuple[str, ...]
    duration_of: Mapping[str, str] = field(default_factory=dict)  # action -> robot.actions key
    state_type: Any = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "state_type", namedtuple(f"{self.name.title()}State", self.variable_names))

    @property
    def variable_names(self) -> tuple[str, ...]:
        return tuple(n for n, _ in self.variables)

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(len(v) for _, v in self.variables)

    @property
    def n_states(self) -> int:
        return int(np.prod(self.shape))

    @property
    def n_actions(self) -> int:
        return len(self.actions)

    def index(self, state) -> int:
        """State index of a named state: a tuple/namedtuple of values, a dict, or an int."""
        if isinstance(state, (int, np.integer)):
            if not 0 <= state < self.n_states:
                raise ValueError(f"{self.name}: state index {state} outside 0..{self.n_states - 1}")
            return int(state)
        if isinstance(state, Mapping):
            state = tuple(state[n] for n in self.variable_names)
        if len(state) != len(self.variables):
            raise ValueError(f"{self.name}: a state has {len(self.variables)} values {self.variable_names}, got {state!r}")
        idx = []
        for (name, values), v in zip(self.variables, state):
            if v not in values:
                raise ValueError(f"{self.name}: {name} must be one of {values}, got {v!r}")
            idx.append(values.index(v))
        return int(np.ravel_multi_index(idx, self.shape))

    def state(self, index: int):
        """The named state (a namedtuple) at a state index."""
        idx = np.unravel_index(int(index), self.shape)
        return self.state_type(*(values[i] for (_, values), i in zip(self.variables, idx)))

    def states(self):
        return [self.state_type(*vals) for vals in itertools.product(*(v for _, v in self.variables))]

    def action_index(self, action: str) -> int:
        try:
            return self.actions.index(action)
        except ValueError:
            raise ValueError(f"{self.name}: unknown action {action!r}; actions are {self.actions}") from None

    def duration_params(self, robot: Robot, action: str) -> tuple[float, float]:
        """(mean, sd) in seconds of an action's completion time, from the robot description."""
        return robot.actions[self.duration_of.get(action, action)]


PICKPLACE = TaskSMDP(
    name="pickplace",
    variables=(
        ("armPosition", ("onObject", "onTable", "onContainer", "outsideTable")),
        ("handStatus", ("grasping", "empty")),
        ("tableStatus", ("objectsOnTable", "empty")),
    ),
    actions=ACTIONS,
)
PICKPLACE_START = ("outsideTable", "empty", "objectsOnTable")

TASKS: dict[str, TaskSMDP] = {"pickplace": PICKPLACE}


def duration_sampler(task: TaskSMDP, robot: Robot) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-action (mean, sd, floor) arrays, for vectorised duration draws."""
    mean = np.array([task.duration_params(robot, a)[0] for a in task.actions])
    sd = np.array([task.duration_params(robot, a)[1] for a in task.actions])
    floor = np.array([0.0 if a == "noAction" else robot.min_duration for a in task.actions])
    return mean, sd, floor


def sample_duration(task: TaskSMDP, robot: Robot, action: str, rng: np.random.Generator, size=None):
    """Completion time k_a (s) of an action: Gaussian (Sec. 3.1), clipped at robot.min_duration."""
    mean, sd = task.duration_params(robot, action)
    if action == "noAction":
        return np.full(size, mean) if size is not None else float(mean)
    k = np.maximum(rng.normal(mean, sd, size), robot.min_duration)
    return k if size is not None else float(k)


@dataclass(frozen=True)
class PickPlaceWorld:
    """The arm's world under full observability: its discrete pose and the objects on its side."""

    armPosition: str
    handStatus: str
    objects_on_table: int

    def discrete(self) -> tuple[str, str, str]:
        return (self.armPosition, self.handStatus, "objectsOnTable" if self.objects_on_table > 0 else "empty")


def pickplace_effect(world: PickPlaceWorld, action: str) -> tuple[PickPlaceWorld, str | None]:
    """The pick & place transition (module docstring): the new world and an event.

    Events: 'grasped', 'placed' (into the container), 'returned' (put back on the table),
    'lost' (fell off the table), or None.
    """
    arm, hand, n = world.armPosition, world.handStatus, world.objects_on_table
    event = None
    if action == "moveToObject":
        if n > 0:
            arm = "onObject"
    elif action == "moveToTable":
        arm = "onTable"
    elif action == "moveToContainer":
        arm = "onContainer"
    elif action == "graspObject":
        if arm == "onObject" and hand == "empty" and n > 0:
            hand, n, event = "grasping", n - 1, "grasped"
    elif action == "releaseObject":
        if hand == "grasping":
            hand = "empty"
            if arm == "onContainer":
                event = "placed"
            elif arm == "outsideTable":
                event = "lost"
            else:
                n, event = n + 1, "returned"
    elif action != "noAction":
        raise ValueError(f"pickplace: unknown action {action!r}; actions are {ACTIONS}")
    return PickPlaceWorld(arm, hand, n), event


def stays_put(arm_position: str, hand_status: str, objects_on_table: bool, action: str) -> bool:
    """Whether an action leaves the pick & place state exactly as it is: a move to where the hand
    already is, a grasp that cannot take hold, a release with an empty hand.

    Such an action costs no motion, so it completes in noAction's time, in learning and at
    execution alike (the arm then waits for the next frame). moveToObject is always a real
    move (to an object, perhaps another one) and noAction is itself.
    """
    if action in ("moveToObject", "noAction"):
        return False
    w = PickPlaceWorld(arm_position, hand_status, int(objects_on_table))
    new, event = pickplace_effect(w, action)
    return new == w and event is None
