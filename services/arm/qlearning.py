"""SMDP Q-learning of an arm's policy under complete observability (Sec. 3.3, Eq. 1).

Owns `QTable` (the learnt Q-values with how they were made, saved as versioned JSON),
`SMDPQLearner`, `learn_qtable` and `default_qtable` (the shipped table in data/).

Eq. (1): Q(s,a) <- Q(s,a) + alpha [r + gamma^{k_a} max_a' Q(s',a') - Q(s,a)], with
alpha = 0.2, gamma = 0.9 per second and k_a the sampled duration of a (seconds); a
terminal s' (all objects in containers) has value 0. Exploration is epsilon-greedy.
discount_unit "decision" (docs/choices.md, "Switches") reads the discount per decision
instead: k_a = 1 for every action, gamma = 0.9 per action taken.
After the paper's phase (constant alpha), alpha decays per (s, a) until the greedy policy
is stable (`learn_qtable`); the result is tested against `exact_smdp`.
"""
from __future__ import annotations

import functools
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from robots.description import Robot

from .learning_env import JOHANSSON_RULE, LEARNING_ENVS, fill_unvisited
from robots.tasks.registry import TASKS
from robots.tasks.smdp import TASKS as SMDPS, TaskSMDP

FORMAT = "gazelab-qtable"
FORMAT_VERSION = 1
DATA_DIR = Path(__file__).parent / "data"

ALPHA = 0.2               # Sec. 3.3
GAMMA = 0.9               # Sec. 3.3, per second of action duration
EPSILON = 0.1             # our choice (see learn_qtable)
EPISODES = 20_000         # our choice: the paper's phase (constant alpha)
DECAY_VISITS = 10         # our choice: then alpha / (1 + m/N), N = this (see learn_qtable)
BLOCK = 2000              # episodes between checks of the greedy policy
STABLE_BLOCKS = 5         # the policy counts as stable when unchanged over this many blocks
MAX_DECAY_EPISODES = 200_000
MAX_STEPS = 200           # actions per learning episode before it is cut (bootstrapped, not terminal)
RULE = "sequential-clear" # learning-episode rule, chosen by measurement: see learning_env
DISCOUNT_UNITS = ("second", "decision")   # Eq. (1)'s k_a: the action's duration in s (Sec. 3.3) | 1 per action


@dataclass(frozen=True)
class QTable:
    """Q-values of one task's SMDP: q[s, a], with visit counts and provenance (meta)."""

    task: str
    variables: tuple[tuple[str, tuple[str, ...]], ...]
    actions: tuple[str, ...]
    q: np.ndarray            # (n_states, n_actions)
    visits: np.ndarray       # (n_states, n_actions) updates of each pair during learning
    meta: dict = field(default_factory=dict)

    @property
    def smdp(self) -> TaskSMDP:
        t = SMDPS.get(self.task)
        if t is not None and t.variables == self.variables and t.actions == self.actions:
            return t
        return TaskSMDP(self.task, self.variables, self.actions)

    def values(self, state) -> np.ndarray:
        """Q(s, .) for a state (index, named tuple or dict)."""
        return self.q[self.smdp.index(state)]

    def value(self, state, action: str | None = None) -> float:
        """Q(s, a), or V(s) = max_a Q(s, a) when no action is given."""
        row = self.values(state)
        return float(row.max() if action is None else row[self.actions.index(action)])

    def best_action(self, state) -> str:
        """The greedy action; ties break to the action listed first."""
        return self.actions[int(np.argmax(self.values(state)))]

    def greedy_policy(self) -> dict[tuple, str]:
        return {tuple(s): self.best_action(s) for s in self.smdp.states()}

    def to_json(self) -> dict:
        return {"format": FORMAT, "version": FORMAT_VERSION, "task": self.task,
                "variables": [{"name": n, "values": list(v)} for n, v in self.variables],
                "actions": list(self.actions), "q": self.q.tolist(), "visits": self.visits.tolist(),
                "meta": self.meta}

    @classmethod
    def from_json(cls, d: dict, where: str = "qtable") -> "QTable":
        if d.get("format") != FORMAT or d.get("version") != FORMAT_VERSION:
            raise ValueError(f"{where}: not a {FORMAT} v{FORMAT_VERSION} file "
                             f"(format={d.get('format')!r}, version={d.get('version')!r}); relearn it with `gazelab learn qtable`")
        variables = tuple((v["name"], tuple(v["values"])) for v in d["variables"])
        actions = tuple(d["actions"])
        q, visits = np.asarray(d["q"], dtype=float), np.asarray(d["visits"], dtype=np.int64)
        n_states = int(np.prod([len(v) for _, v in variables]))
        if q.shape != (n_states, len(actions)) or visits.shape != q.shape:
            raise ValueError(f"{where}: q has shape {q.shape}, expected {(n_states, len(actions))}")
        return cls(d["task"], variables, actions, q, visits, dict(d.get("meta", {})))

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_json(), indent=1) + "\n")

    @classmethod
    def load(cls, path: str | Path) -> "QTable":
        path = Path(path)
        try:
            return cls.from_json(json.loads(path.read_text()), str(path))
        except FileNotFoundError:
            raise FileNotFoundError(f"Q-table {path} does not exist; create it with `gazelab learn qtable`") from None


class SMDPQLearner:
    """Eq. (1) on an environment with reset(rng) / fast_step(a, z), its Q and counts kept between runs.

    Q starts at 0, an upper bound on every return (all rewards are <= 0), so untried actions
    look good and get tried. Greedy ties break at random, so the start does not favour
    the first action. Behaviour is epsilon-greedy around the current Q.
    """

    def __init__(self, env, gamma: float = GAMMA, epsilon: float = EPSILON, max_steps: int = MAX_STEPS,
                 discount_unit: str = "second"):
        if discount_unit not in DISCOUNT_UNITS:
            raise ValueError(f"discount_unit must be one of {DISCOUNT_UNITS}, got {discount_unit!r}")
        self.env, self.gamma, self.epsilon, self.max_steps = env, gamma, epsilon, max_steps
        self.per_second = discount_unit == "second"
        n_s, n_a = env.task.n_states, env.task.n_actions
        self.q = [[0.0] * n_a for _ in range(n_s)]       # python lists: ~5x faster than numpy rows here
        self.visits = [[0] * n_a for _ in range(n_s)]    # updates of each (s, a), all runs
        self.decayed = [[0] * n_a for _ in range(n_s)]   # updates of each (s, a) under a decaying step
        self.episodes = 0

    def run(self, rng: np.random.Generator, episodes: int, alpha: float = ALPHA, decay: float | None = None,
            progress: Callable[[int], None] | None = None) -> None:
        """`episodes` more episodes of Eq. (1). decay None: the constant step alpha (Sec. 3.3);
        decay N: the step of a pair after m decaying updates is alpha / (1 + m / N)."""
        n_a, gamma, epsilon, env, per_second = self.env.task.n_actions, self.gamma, self.epsilon, self.env, self.per_second
        q, visits, decayed = self.q, self.visits, self.decayed
        every = max(1, episodes // 100)
        block, i = 4096, 4096
        for ep in range(episodes):
            s = env.reset(rng)
            for _ in range(self.max_steps):
                if i == block:
                    u, ra, z, ut = (rng.random(block).tolist(), rng.integers(n_a, size=block).tolist(),
                                    rng.standard_normal(block).tolist(), rng.random(block).tolist())
                    i = 0
                row = q[s]
                if u[i] < epsilon:
                    a = ra[i]
                else:
                    m = max(row)
                    best = [j for j in range(n_a) if row[j] == m]
                    a = best[0] if len(best) == 1 else best[int(ut[i] * len(best))]
                s2, r, k, done, _ = env.fast_step(a, z[i])
                i += 1
                target = r if done else r + (gamma ** k if per_second else gamma) * max(q[s2])   # Eq. (1)
                if decay is None:
                    step = alpha
                else:
                    step = alpha / (1.0 + decayed[s][a] / decay)
                    decayed[s][a] += 1
                row[a] += step * (target - row[a])
                visits[s][a] += 1
                if done:
                    break
                s = s2
            self.episodes += 1
            if progress is not None and ((ep + 1) % every == 0 or ep + 1 == episodes):
                progress(ep + 1)

    def greedy(self) -> tuple[int, ...]:
        """The greedy action of every state (-1 where nothing was ever updated); ties to the first."""
        return tuple(int(np.argmax(row)) if sum(n) else -1 for row, n in zip(self.q, self.visits))

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        return np.array(self.q), np.array(self.visits, dtype=np.int64)


def q_learning(env, rng: np.random.Generator, episodes: int, alpha: float = ALPHA, gamma: float = GAMMA,
               epsilon: float = EPSILON, max_steps: int = MAX_STEPS,
               progress: Callable[[int, int], None] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The paper's phase alone: Eq. (1) with the constant step alpha; returns (q, visits)."""
    learner = SMDPQLearner(env, gamma, epsilon, max_steps)
    learner.run(rng, episodes, alpha, progress=None if progress is None else (lambda n: progress(n, episodes)))
    return learner.arrays()


def learn_qtable(robot: Robot, episodes: int = EPISODES, seed: int = 0,
                 progress: Callable[[int, int], None] | None = None, *, task: str = "pickplace", rule: str = RULE,
                 epsilon: float = EPSILON, alpha: float = ALPHA, gamma: float = GAMMA,
                 max_steps: int = MAX_STEPS, decay: float = DECAY_VISITS, block: int = BLOCK,
                 stable_blocks: int = STABLE_BLOCKS, max_decay_episodes: int = MAX_DECAY_EPISODES,
                 discount_unit: str = "second") -> QTable:
    """Learn a task's Q-table by SMDP Q-learning (Eq. 1) in the learning simulator.

    `task`: "pickplace" (episodes by `rule`) or "johansson" (`JohanssonLearningEnv`; its one
    episode rule, whatever `rule` says: Sec. 5.1 learns "as described in Section 3.3").

    Two phases. The paper's: `episodes` episodes with alpha = 0.2, gamma = 0.9/s, gamma^k,
    epsilon-greedy. Then the same rule with the step of each (s, a) decaying as
    alpha / (1 + m/N) after its m-th update (N = `decay`), in blocks of `block` episodes,
    until the greedy policy of the visited states is unchanged over `stable_blocks`
    consecutive blocks (at most `max_decay_episodes`). A constant step leaves Q(s, a)
    fluctuating by about sqrt(alpha / (2 - alpha)) = 0.33 times the sd of its target
    (~0.1-0.4 here), more than the 0.05 that separates the best two actions in some
    states; steps with sum infinite and sum of squares finite (Robbins-Monro) make
    Q-learning converge (Bradtke & Duff 1995), on the aliased named states to the fixed
    point of the occupancy-weighted model (Singh, Jaakkola & Jordan 1994), which is what
    `exact_smdp.reference_policy` computes. See docs/choices.md "The arms".

    epsilon = 0.1: Q starts at 0, above every return, so untried actions are tried anyway;
    0.1 still tries every action in every visited state thousands of times, while the
    behaviour stays near-greedy. It stays 0.1 in both phases, so the behaviour, and with
    it the hidden object counts met in each named state, stay those of the paper's phase.

    discount_unit: "second" (Eq. 1's gamma^{k_a}, k_a in seconds) or "decision" (gamma per action).
    """
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    if task not in LEARNING_ENVS:
        raise ValueError(f"unknown task {task!r}; choose one of: {', '.join(TASKS)}")
    # a task with one episode rule (Johansson's) learns by it whatever `rule` says
    env = LEARNING_ENVS[task](robot, rule) if TASKS[task].learning_variants else LEARNING_ENVS[task](robot)
    rule = env.rule
    rng = np.random.default_rng(seed)
    learner = SMDPQLearner(env, gamma, epsilon, max_steps, discount_unit)
    t0 = time.perf_counter()
    cap = episodes + max_decay_episodes               # the progress bar's total until the policy is stable
    learner.run(rng, episodes, alpha, progress=None if progress is None else (lambda n: progress(n, cap)))
    history, decay_run = [learner.greedy()], 0
    stable = False
    while not stable and decay_run < max_decay_episodes:
        n = min(block, max_decay_episodes - decay_run)
        learner.run(rng, n, alpha, decay)
        decay_run += n
        if progress is not None:
            progress(learner.episodes, cap)
        history.append(learner.greedy())
        stable = len(history) > stable_blocks and len(set(history[-stable_blocks - 1:])) == 1
    changed = [j for j in range(1, len(history)) if history[j] != history[j - 1]]
    stable_since = episodes + block * changed[-1] if changed else episodes   # end of the block it last changed in
    if progress is not None:
        progress(learner.episodes, learner.episodes)      # done: the total becomes the episodes run
    q, visits = learner.arrays()
    task = env.task
    q, filled = fill_unvisited(q, visits, task) if env.fills_unvisited else (q, {})
    meta = {"alpha": alpha, "gamma": gamma, "discount_unit": discount_unit, "epsilon": epsilon, "episodes": episodes, "seed": seed,
            "max_steps": max_steps, "robot": robot.name, "robot_version": robot.version,
            "robot_sha256": robot.sha256,
            "durations": {a: list(task.duration_params(robot, a)) for a in task.actions},
            "min_duration": robot.min_duration, "env_rule": rule, "max_objects": env.max_objects,
            "decay": {"schedule": "alpha / (1 + m / N), m = decaying updates of (s, a) so far",
                      "N": decay, "block_episodes": block, "stable_blocks": stable_blocks,
                      "max_episodes": max_decay_episodes, "episodes_run": decay_run},
            "episodes_run": episodes + decay_run, "policy_stable": stable,
            "policy_stable_since_episode": stable_since,
            "filled_from": {"|".join(k): "|".join(v) for k, v in filled.items()},
            "learn_seconds": round(time.perf_counter() - t0, 2),
            **(env.meta() if hasattr(env, "meta") else {})}
    return QTable(task.name, task.variables, task.actions, q, visits, meta)


@functools.cache
def default_qtable(task: str = "pickplace", rule: str = RULE, discount_unit: str = "second") -> QTable:
    """The shipped Q-table for a task (services/arm/data/qtable-<task>-v1.json), cached; learnt with
    another episode rule or discount unit (docs/choices.md, "Switches"): qtable-<task>-<rule>-v1.json,
    qtable-<task>-per-decision-v1.json. Johansson's task has one rule (learning_env.JOHANSSON_RULE):
    its table is qtable-johansson-v1.json."""
    return QTable.load(qtable_path(task, rule, discount_unit))


def qtable_path(task: str = "pickplace", rule: str = RULE, discount_unit: str = "second") -> Path:
    """The shipped Q-table's file for a task, episode rule and discount unit (see `default_qtable`)."""
    if task in TASKS and not TASKS[task].learning_variants and rule in (RULE, JOHANSSON_RULE):
        rule = RULE
    parts = [task] + ([] if rule == RULE else [rule]) + ([] if discount_unit == "second" else [f"per-{discount_unit}"])
    return DATA_DIR / f"qtable-{'-'.join(parts)}-v{FORMAT_VERSION}.json"
