"""Manipulation tasks as semi-Markov decision processes (Sec. 3.1, 5.1).

Owns the discrete state spaces, the action sets, the action durations and the
transition semantics of pick & place and of Johansson's task under full observability,
and which landmark each Johansson action depends on. A `TaskSMDP` is a factorised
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

Johansson's task (`JOHANSSON`, Sec. 5.1): armPosition (onTable, onBar, onTarget, onPos1..6,
onSupport) x handStatus (graspingBar, handEmpty) x targetStatus (targetTouched,
targetUntouched) = 40 states, the eleven actions of Sec. 5.1, one arm. Start: (onTable,
handEmpty, targetUntouched). The bar rests on the support surface; the obstacle stands between
the support and the target switch. Pos1..6 are via-points numbered along the bar's path
(`BAR_PATH`, our reading of Fig. 7b): onBar - Pos1 (the bar lifted off the support) - Pos2 -
Pos3 (over the obstacle, on the way out) - onTarget - Pos4 - Pos5 - Pos6 (over the obstacle,
on the way back) - onSupport (the bar set down on the support). `johansson_effect`:

* An empty hand moves anywhere: moveToPosN -> onPosN, moveToTarget -> onTarget (nothing is
  touched without the bar), moveToBar -> onBar (the grasp site).
* Carrying the bar, a move goes only to a neighbour on `BAR_PATH` (either way); any other move
  would swing the bar through the obstacle (or the switch), so the controller refuses it: the
  arm stays where it is ('blocked'). moveToBar carrying takes the bar back to its place on the
  support, onSupport, reachable only from Pos6. The first move off onBar lifts the bar
  ('lifted'); reaching onTarget with the bar touches the switch with its tip ('touched',
  targetTouched), reachable only from Pos3 (or Pos4).
* graspBar: onBar with an empty hand -> graspingBar ('grasped'); anywhere else no effect.
* releaseBar, when grasping: onSupport -> handEmpty, and with the target touched the task is
  done ('replaced', reward 0, terminal); untouched, 'released' (the bar lies on the support,
  grasp it again at onBar). onBar -> 'released' where it lay. Anywhere else (in the air) the bar
  falls ('dropped'): the world puts it back on the support, like pick & place's new object.
* noAction: nothing.
An action that changes nothing (a move to where the hand is, a refused move, a grasp away from
the bar, a release with an empty hand) takes noAction's time (`johansson_stays_put`), as in pick
& place. The landmark each action depends on (the fixation targets g, b, o, t, s of Sec. 5) is
`johansson_landmarks`; `LANDMARKS` gives their ids and letters.

Durations (Sec. 3.1): each action's completion time k_a is drawn from its Gaussian
(mean, sd) in the robot description, clipped below at `robot.min_duration`; noAction
is exactly its mean (0.01 s). The Johansson SMDP's `duration_of` maps its actions onto the
description's timing entries: every moveToX as moveToObject (2.65, 0.56) s (Sec. 5.1),
graspBar as graspObject, releaseBar as releaseObject.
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

# The rewards task (the paper's Sec. 6; robots/tasks/rewards.py): pick & place whose objects carry
# a reward of their kind. Its state adds the kind of the object the arm works on (the one it holds,
# else the one an action is directed at: Eq. 2 evaluates each object in its own state,
# services/arm/rewards_qmdp.py); the actions, durations and effects are pick & place's.
REWARDS = TaskSMDP(
    name="rewards",
    variables=PICKPLACE.variables + (("objectReward", ("high", "low")),),    # robots/tasks/rewards.KINDS
    actions=ACTIONS,
)
REWARDS_START = PICKPLACE_START + ("high",)
TASKS["rewards"] = REWARDS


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


# -- Johansson's task (Sec. 5.1) ------------------------------------------------------------

POSITIONS = ("onTable", "onBar", "onTarget", "onPos1", "onPos2", "onPos3", "onPos4", "onPos5", "onPos6", "onSupport")
JOHANSSON_ACTIONS = ("moveToBar", "moveToTarget", "moveToPos1", "moveToPos2", "moveToPos3", "moveToPos4",
                     "moveToPos5", "moveToPos6", "graspBar", "releaseBar", "noAction")
JOHANSSON = TaskSMDP(
    name="johansson",
    variables=(
        ("armPosition", POSITIONS),
        ("handStatus", ("graspingBar", "handEmpty")),
        ("targetStatus", ("targetTouched", "targetUntouched")),
    ),
    actions=JOHANSSON_ACTIONS,
    # Sec. 5.1: "the times used for each action are those defined in Section 3.1, where all
    # moveToX actions have a mean and standard deviation of (2.65, 0.56)"
    duration_of={**{a: "moveToObject" for a in JOHANSSON_ACTIONS if a.startswith("moveTo")},
                 "graspBar": "graspObject", "releaseBar": "releaseObject", "noAction": "noAction"},
)
JOHANSSON_START = ("onTable", "handEmpty", "targetUntouched")

# The bar's path around the obstacle (our reading of Fig. 7b; docs/choices.md "Johansson's task"):
# a chain in the vertical plane, support -> over the obstacle -> target -> over it again -> support.
BAR_PATH = ("onBar", "onPos1", "onPos2", "onPos3", "onTarget", "onPos4", "onPos5", "onPos6", "onSupport")
_NEIGHBOURS = {p: {BAR_PATH[j] for j in (i - 1, i + 1) if 0 <= j < len(BAR_PATH)} for i, p in enumerate(BAR_PATH)}

# The landmarks of Sec. 5 (the fixation targets): id -> letter of the fixation sequence (Sec. 5.2).
LANDMARKS = {"grasp_site": "g", "bar_tip": "b", "obstacle": "o", "target": "t", "support": "s"}

TASKS["johansson"] = JOHANSSON


@dataclass(frozen=True)
class JohanssonWorld:
    """The arm's world under full observability: the discrete state of Sec. 5.1 is all there is."""

    armPosition: str
    handStatus: str
    targetStatus: str

    def discrete(self) -> tuple[str, str, str]:
        return (self.armPosition, self.handStatus, self.targetStatus)


def _move_goal(action: str, world: JohanssonWorld) -> str:
    """Where a move takes the hand: moveToPosN -> onPosN, moveToTarget -> onTarget; moveToBar -> the
    bar's place on the support: onBar with an empty hand, onSupport when it brings the bar back."""
    if action == "moveToTarget":
        return "onTarget"
    if action == "moveToBar":
        return "onSupport" if world.handStatus == "graspingBar" else "onBar"
    return "on" + action[len("moveTo"):]


def johansson_effect(world: JohanssonWorld, action: str) -> tuple[JohanssonWorld, str | None]:
    """The Johansson transition (module docstring): the new world and an event.

    Events: 'grasped', 'lifted' (the bar leaves the support), 'touched' (the bar's tip on the
    target switch), 'replaced' (the bar released on the support with the target touched: the
    task is done), 'released' (let go on the support, target untouched), 'dropped' (let go away
    from the support), 'blocked' (a move with the bar that is not along `BAR_PATH`), or None.
    """
    if action not in JOHANSSON_ACTIONS:
        raise ValueError(f"johansson: unknown action {action!r}; actions are {JOHANSSON_ACTIONS}")
    arm, hand, target = world.armPosition, world.handStatus, world.targetStatus
    event = None
    if action.startswith("moveTo"):
        goal = _move_goal(action, world)
        if goal == arm:
            pass                                              # already there: nothing moves
        elif hand == "handEmpty":
            arm = goal                                        # the empty hand goes anywhere
        elif goal in _NEIGHBOURS.get(arm, ()):
            if arm == "onBar":
                event = "lifted"
            arm = goal
            if goal == "onTarget" and target == "targetUntouched":
                target, event = "targetTouched", "touched"
        else:
            event = "blocked"                                 # the bar would hit the obstacle: refused
    elif action == "graspBar":
        if arm == "onBar" and hand == "handEmpty":
            hand, event = "graspingBar", "grasped"
    elif action == "releaseBar":
        if hand == "graspingBar":
            hand = "handEmpty"
            if arm == "onSupport":
                event = "replaced" if target == "targetTouched" else "released"
            elif arm == "onBar":
                event = "released"                            # put down where it was picked up
            else:
                # let go in the air: the bar falls; the world puts it back at its start (as pick &
                # place makes a new object appear), the target stays as it is
                event = "dropped"
    return JohanssonWorld(arm, hand, target), event


def johansson_stays_put(world: JohanssonWorld, action: str) -> bool:
    """Whether an action changes nothing (a move to where the hand is, a refused move, a grasp
    away from the bar, a release with an empty hand): it takes noAction's time, as in pick & place."""
    if action == "noAction":
        return False
    new, event = johansson_effect(world, action)
    return new == world and event in (None, "blocked")


def johansson_landmarks(state, action: str) -> tuple[str, ...]:
    """The landmarks (ids of `LANDMARKS`) an action in a state depends on, first the one it is
    directed at; () for one that needs none. `state` is (armPosition, handStatus, targetStatus).

    moveToBar: the grasp site (empty hand) or the support (bringing the bar back). graspBar: the
    grasp site. moveToPos1, the lift: the bar's tip, which must clear the support (with an empty
    hand too: Pos1 is placed from the tip, robots/tasks/johansson.toml [moves]). moveToPos2..6:
    the obstacle (the via-points are placed around it). moveToTarget: the target, and the bar's
    tip when it carries the bar (the tip touches the switch). releaseBar: the support surface.
    """
    arm, hand, _ = tuple(state)
    carrying = hand == "graspingBar"
    if action == "moveToBar":
        return ("support",) if carrying else ("grasp_site",)
    if action == "graspBar":
        return ("grasp_site",)
    if action == "moveToPos1":
        return ("bar_tip",)              # the via-point is placed from the tip, hand empty or not
    if action.startswith("moveToPos"):
        return ("obstacle",)
    if action == "moveToTarget":
        return ("target", "bar_tip") if carrying else ("target",)
    if action == "releaseBar":
        return ("support",)
    if action == "noAction":
        return ()
    raise ValueError(f"johansson: unknown action {action!r}; actions are {JOHANSSON_ACTIONS}")
