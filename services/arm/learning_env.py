"""The per-arm task simulator for learning under complete observability (Sec. 3.3).

Owns the learning episodes: the hidden world (arm, hand, objects on the arm's side, objects
still to appear), Gaussian action durations (Sec. 3.1, clipped at robot.min_duration), the
reward (-1 per action, 0 for the action that leaves all objects in containers) and the
episode rule. Transitions are `smdp.pickplace_effect`, what the robot does at execution.
Every episode starts at (outsideTable, empty, objectsOnTable) with n ~ U{1..10} objects
(Sec. 3.3: "the number of objects appearing on the table is limited to 10").

Episode rules (`RULES`), measured with gamma = 0.9/s, alpha = 0.2, 20 000 episodes:
* "uniform-start" (a): n objects on the table at the start; the episode ends, reward 0,
  when the last is placed. 0/4 seeds pick: greedy policy moveToContainer forever
  (the onContainer self-loop, worth -1/(1-0.9^3.25) = -3.45, beats picking one of several
  objects: a cycle with -1 on the release is worth about -2.7 + 0.36 V(next)).
* "sequential" (b): one object at a time, the next appears when one is placed, up to n;
  reward 0 only for the n-th placement. 0/4 seeds pick (same stall; even holding an
  object at the container, it keeps moving rather than release).
* "per-arm-split": (a) with each of the n objects on this arm's side with prob. 1/2
  (docs/architecture.md, 'Robots': objects spawn on one arm's side). 0/4 seeds pick.
* "sequential-clear" (c, the default): as (b), but every placement that leaves the table
  empty, i.e. puts all objects that have appeared into containers, earns 0, not -1; the
  episode ends with the n-th placement. 24/24 runs (seeds 0-7 x epsilon 0.05/0.1/0.2)
  pick and place: from the start moveToObject (or, in near-ties, moveToContainer first),
  graspObject, moveToContainer, releaseObject.
* "split-clear": per-arm-split with the clear reward (same as per-arm-split: the table
  clears only at the end); stalls.
Why "sequential-clear": Sec. 3.3 speaks of objects *appearing* on the table (as in the
trials, where a new object appears whenever one is placed) and gives reward 0 "when all
objects are put in the containers", which with one object on the table at a time is every
placement; it is the only rule measured whose greedy policy does the task.

It never holds an object while another is on the table, so those states are unvisited;
`fill_unvisited` gives them the single-object values (see there).

Johansson's task (`JohanssonLearningEnv`, Sec. 5.1): one arm, one bar, episodes from (onTable,
handEmpty, targetUntouched); transitions `smdp.johansson_effect`; -1 per action, 0 for the
release on the support with the target touched, which ends the episode (Sec. 3.3's reward,
"learning occurs as described in Section 3.3 for one arm"). It has one episode rule,
`JOHANSSON_RULE`: there is nothing to appear.
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from robots.description import Robot

from robots.tasks.smdp import (JOHANSSON, JOHANSSON_START, PICKPLACE, PICKPLACE_START, REWARDS, JohanssonWorld, PickPlaceWorld,
                   TaskSMDP, duration_sampler, johansson_effect, johansson_stays_put, pickplace_effect)

MAX_OBJECTS = 10          # Sec. 3.3: "the number of objects appearing on the table is limited to 10"
RULES = ("uniform-start", "sequential", "per-arm-split", "sequential-clear", "split-clear")
JOHANSSON_RULE = "single-bar"   # Johansson's only episode rule: one bar, one target, episode ends at the replace


@dataclass(frozen=True)
class Step:
    state: int        # s' (state index)
    reward: float     # r: -1, or 0 for the action that leaves all objects in containers
    duration: float   # k_a, seconds
    done: bool        # the episode's last object is in a container (terminal, value 0)
    event: str | None


class PickPlaceLearningEnv:
    """One arm's pick & place episodes, fully observable; Gymnasium-like reset/step."""

    task: TaskSMDP = PICKPLACE
    fills_unvisited = True      # learning never holds one object with another on the table: `fill_unvisited`

    def __init__(self, robot: Robot, rule: str = "uniform-start", max_objects: int = MAX_OBJECTS):
        if rule not in RULES:
            raise ValueError(f"unknown learning-episode rule {rule!r}; choose one of {RULES}")
        self.robot, self.rule, self.max_objects = robot, rule, max_objects
        self._mean, self._sd, self._floor = (a.tolist() for a in duration_sampler(self.task, robot))
        self._noaction = self.task.actions.index("noAction")
        self._stays = [a not in ("moveToObject", "noAction") for a in self.task.actions]
        self._sequential = rule.startswith("sequential")
        self._zero_on_clear = rule.endswith("clear")
        self._effects: dict = {}
        self.world = PickPlaceWorld(*PICKPLACE_START[:2], 0)
        self.to_appear = 0

    def reset(self, rng: np.random.Generator) -> int:
        """Start an episode at (outsideTable, empty, objectsOnTable); returns the state index."""
        n = int(rng.integers(1, self.max_objects + 1))        # objects in this episode
        if self.rule in ("per-arm-split", "split-clear"):
            # n objects on the table, each on this arm's side with probability 1/2; at least one.
            n = max(1, int(rng.binomial(n, 0.5)))
        if self._sequential:
            on_table, self.to_appear = 1, n - 1
        else:
            on_table, self.to_appear = n, 0
        self.world = PickPlaceWorld(PICKPLACE_START[0], PICKPLACE_START[1], on_table)
        return self.task.index(self.world.discrete())

    def step(self, action: int, rng: np.random.Generator) -> Step:
        """Execute action (index) a: s', r, k_a (Gaussian duration, Sec. 3.1), done."""
        s, r, k, done, event = self.fast_step(action, float(rng.standard_normal()))
        return Step(s, r, k, done, event)

    def fast_step(self, action: int, z: float) -> tuple[int, float, float, bool, str | None]:
        """step() given the duration's standard-normal draw z; plain tuple, for the learning loop."""
        k = self._mean[action] + self._sd[action] * z
        if k < self._floor[action]:
            k = self._floor[action]
        key = (self.world, action)
        eff = self._effects.get(key)
        if eff is None:
            eff = self._effects[key] = pickplace_effect(self.world, self.task.actions[action])
        world, event = eff
        if event is None and world == self.world and self._stays[action]:
            k = self._mean[self._noaction]       # nothing moves: it takes noAction's time (smdp.stays_put)
        if event == "lost":   # unreachable from the start state; as in the trials a new object appears
            world = PickPlaceWorld(world.armPosition, world.handStatus, world.objects_on_table + 1)
        cleared = event == "placed" and world.objects_on_table == 0
        done = cleared and self.to_appear == 0
        if event == "placed" and self.to_appear > 0:           # sequential: the next object appears
            self.to_appear -= 1
            world = PickPlaceWorld(world.armPosition, world.handStatus, world.objects_on_table + 1)
        self.world = world
        reward = 0.0 if done or (cleared and self._zero_on_clear) else -1.0
        return self.task.index(world.discrete()), reward, k, done, event


def fill_unvisited(q: np.ndarray, visits: np.ndarray, task: TaskSMDP = PICKPLACE) -> tuple[np.ndarray, dict[tuple, tuple]]:
    """Give never-visited 'holding one, more on the table' states their single-object values.

    With one object on the table at a time, learning never holds an object while another
    is on the table, yet execution does (objects appear every 60 s). Holding one object,
    the right steps do not depend on the others: take it to the container and release.
    So such a state, if unvisited, takes the Q-values of the same state with tableStatus
    empty. Other unvisited states (an empty table with an empty hand) keep Q = 0, where
    Q-MDP's tie rule makes noAction win. Returns the new q and {filled: source}.
    `task`: pick & place, or the rewards task, whose further variable (the held object's kind)
    each such state keeps.
    """
    q = q.copy()
    filled = {}
    rest = list(itertools.product(*(v for _, v in task.variables[3:])))
    for arm in task.variables[0][1]:
        for more in rest:
            dst, src = (arm, "grasping", "objectsOnTable", *more), (arm, "grasping", "empty", *more)
            i, j = task.index(dst), task.index(src)
            if visits[i].sum() == 0 and visits[j].sum() > 0:
                q[i] = q[j]
                filled[dst] = src
    return q, filled


class JohanssonLearningEnv:
    """One arm's Johansson episodes (Sec. 5.1), fully observable; the same reset/fast_step as pick & place."""

    task: TaskSMDP = JOHANSSON
    max_objects = 1
    fills_unvisited = False     # every state a trial meets is one learning meets

    def __init__(self, robot: Robot, rule: str = JOHANSSON_RULE):
        if rule != JOHANSSON_RULE:
            raise ValueError(f"johansson has one learning-episode rule, {JOHANSSON_RULE!r}; got {rule!r}")
        self.robot, self.rule = robot, rule
        self._mean, self._sd, self._floor = (a.tolist() for a in duration_sampler(self.task, robot))
        self._noaction = self.task.actions.index("noAction")
        self._effects: dict = {}
        self.world = JohanssonWorld(*JOHANSSON_START)

    def reset(self, rng: np.random.Generator) -> int:
        """Start an episode at (onTable, handEmpty, targetUntouched); returns the state index."""
        self.world = JohanssonWorld(*JOHANSSON_START)
        return self.task.index(self.world.discrete())

    def step(self, action: int, rng: np.random.Generator) -> Step:
        s, r, k, done, event = self.fast_step(action, float(rng.standard_normal()))
        return Step(s, r, k, done, event)

    def fast_step(self, action: int, z: float) -> tuple[int, float, float, bool, str | None]:
        """step() given the duration's standard-normal draw z: s', r, k_a, done, event."""
        key = (self.world, action)
        eff = self._effects.get(key)
        if eff is None:
            name = self.task.actions[action]
            new, event = johansson_effect(self.world, name)
            eff = self._effects[key] = (new, event, johansson_stays_put(self.world, name))
        world, event, still = eff
        if still:
            k = self._mean[self._noaction]       # nothing moves: noAction's time
        else:
            k = self._mean[action] + self._sd[action] * z
            if k < self._floor[action]:
                k = self._floor[action]
        self.world = world
        done = event == "replaced"
        return self.task.index(world.discrete()), (0.0 if done else -1.0), k, done, event


class RewardsLearningEnv:
    """The rewards task's episodes (the paper's Sec. 6; robots/tasks/rewards.toml): pick & place's
    default rule, "sequential-clear" (one object at a time, the next appears when one is placed, up to
    n ~ U{1..10}), each object of a kind drawn uniformly from the task's kinds when the episode
    starts. The state adds the kind of the object on the table or in the hand (objectReward, the
    last variable: index = pick & place's index x kinds + kind). The reward is pick & place's, -1 per
    action, except that the placement that leaves the table clear earns the placed object's reward
    in place of pick & place's 0 (Sec. 3.3): a low-reward object (reward 0) is learnt exactly as
    pick & place's. The pick & place episode itself is `PickPlaceLearningEnv`'s, held inside."""

    task: TaskSMDP = REWARDS
    fills_unvisited = True

    def __init__(self, robot: Robot, rule: str = "sequential-clear", max_objects: int = MAX_OBJECTS):
        if rule != "sequential-clear":
            raise ValueError(f"the rewards task has one learning-episode rule, 'sequential-clear'; got {rule!r}")
        from robots.tasks.rewards import KINDS, rewards_layout
        self.base = PickPlaceLearningEnv(robot, rule, max_objects)
        self.robot, self.rule, self.max_objects = robot, rule, max_objects
        self.n_kinds = len(KINDS)
        self.rewards = [rewards_layout().kinds[k].reward for k in KINDS]
        self._kinds: list[int] = []
        self.kind = 0

    @property
    def world(self) -> PickPlaceWorld:
        return self.base.world

    def meta(self) -> dict:
        """What the learnt table records of the task description: each kind's reward, which
        `services.models.check_models` compares with the description a trial reads."""
        from robots.tasks.rewards import KINDS
        return {"task_rewards": dict(zip(KINDS, self.rewards))}

    def reset(self, rng: np.random.Generator) -> int:
        s = self.base.reset(rng)
        self._kinds = rng.integers(self.n_kinds, size=1 + self.base.to_appear).tolist()   # each object's kind
        self.kind = self._kinds.pop(0)
        return s * self.n_kinds + self.kind

    def step(self, action: int, rng: np.random.Generator) -> Step:
        s, r, k, done, event = self.fast_step(action, float(rng.standard_normal()))
        return Step(s, r, k, done, event)

    def fast_step(self, action: int, z: float) -> tuple[int, float, float, bool, str | None]:
        placed_kind = self.kind
        s, reward, k, done, event = self.base.fast_step(action, z)
        if event == "placed":
            if reward == 0.0:                       # the clearing placement: the object's own reward
                reward = self.rewards[placed_kind]
            if self._kinds:                         # the next object appeared: its kind
                self.kind = self._kinds.pop(0)
        return s * self.n_kinds + self.kind, reward, k, done, event


# the learning simulator of each task, by the task's name (robots/tasks/registry.py)
LEARNING_ENVS = {"pickplace": PickPlaceLearningEnv, "johansson": JohanssonLearningEnv, "rewards": RewardsLearningEnv}
