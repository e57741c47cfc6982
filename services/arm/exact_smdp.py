"""The exact pick & place SMDP over the full hidden state, solved exactly (Sec. 3.1, 3.3).

Owns `HiddenState`, the exact model (`build_model`: transitions, rewards, E[gamma^k]),
its exact solution (`solve`), the occupancy-weighted 16-state SMDP (`occupancy`, `aliased`)
and `reference_policy`, the greedy action of each named state reachable from the start.
It is the reference the learnt Q-table is tested against, written from the paper and
smdp.py's module docstring, not from the learning simulator's code (it calls neither
`smdp.pickplace_effect` nor `learning_env`; it takes only the state names from smdp).

Why the comparison is on the occupancy-weighted named states (docs/choices.md "The arms"):
the optimum over hidden states is not one action per named state (with many objects still
to come it heads for the container first, or never picks), and the arm sees only the named
state. Weighting each named state's hidden counts by their exact expected visits gives the
SMDP whose fixed point Q-learning on the named states converges to.

Hidden state h = (armPosition, handStatus, objects on the table, objects still to come).
The named state is (armPosition, handStatus, tableStatus) with tableStatus = objectsOnTable
iff objects on the table > 0: the named state aliases both counts.

Episodes ("sequential-clear", the learning rule; see learning_env): n ~ U{1..10} objects
(Sec. 3.3 "limited to 10"); the first is on the table at the start
(outsideTable, empty), the next appears when one is placed. Actions (Sec. 3.1):
* moveToObject: onObject if an object is on the table, else the arm stays where it is;
  always a real move, so always its Gaussian time.
* moveToTable -> onTable; moveToContainer -> onContainer.
* graspObject: onObject, empty hand, an object on the table -> grasping, one object fewer
  on the table. Otherwise nothing happens.
* releaseObject with an object in hand: onContainer -> placed; onObject or onTable -> the
  object is back on the table; outsideTable -> it falls and is lost, and (as in the trials)
  a new object appears on the table. With an empty hand nothing happens.
* noAction: nothing, exactly 0.01 s.
An action after which nothing has changed (a move to where the arm is, a grasp that cannot
take hold, a release with an empty hand) takes noAction's time.
A placement: if another object is still to come, it appears on the table.
Rewards (Sec. 3.3, minimal time to goal): -1 per action; 0 for a placement that leaves the
table empty (every object that has appeared is in a container); the placement of the
episode's last object is terminal (value 0).

Durations: k_a = max(X, robot.min_duration), X ~ N(mu_a, sd_a) (Sec. 3.1), so
E[gamma^k] = gamma^m Phi((m - mu)/sd) + exp(c mu + c^2 sd^2 / 2) Phi((mu + c sd^2 - m)/sd),
c = ln gamma, m the floor: the exact expectation of Eq. (1)'s gamma^{k_a}. Since k_a is
independent of where the action leads, Q(h,a) = r(h,a) + E[gamma^{k_a}] V(h') exactly.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from scipy.stats import norm

from robots.description import ACTIONS, Robot

from robots.tasks.smdp import PICKPLACE

ARM_POSITIONS = ("onObject", "onTable", "onContainer", "outsideTable")
MAX_OBJECTS = 10            # Sec. 3.3
GAMMA = 0.9                 # Sec. 3.3, per second
START_ARM, START_HAND = "outsideTable", "empty"


class HiddenState(NamedTuple):
    armPosition: str
    handStatus: str
    on_table: int
    to_come: int

    def named(self) -> tuple[str, str, str]:
        """The aliased 16-state SMDP state this hidden state shows as."""
        return (self.armPosition, self.handStatus, "objectsOnTable" if self.on_table > 0 else "empty")


def expected_discount(mean: float, sd: float, floor: float, gamma: float = GAMMA) -> float:
    """E[gamma^k] for k = max(X, floor), X ~ N(mean, sd) (module docstring); sd = 0: gamma^max(mean, floor)."""
    if sd == 0:
        return float(gamma ** max(mean, floor))
    c = np.log(gamma)
    below = gamma ** floor * norm.cdf((floor - mean) / sd)
    above = np.exp(c * mean + 0.5 * (c * sd) ** 2) * norm.cdf((mean + c * sd ** 2 - floor) / sd)
    return float(below + above)


def transition(h: HiddenState, action: str) -> tuple[HiddenState | None, float, bool]:
    """(h', r, nothing changed) of an action (module docstring); h' None: terminal."""
    arm, hand, on, come = h
    placed = False
    if action == "moveToObject":
        if on > 0:
            arm = "onObject"
    elif action == "moveToTable":
        arm = "onTable"
    elif action == "moveToContainer":
        arm = "onContainer"
    elif action == "graspObject":
        if arm == "onObject" and hand == "empty" and on > 0:
            hand, on = "grasping", on - 1
    elif action == "releaseObject":
        if hand == "grasping":
            hand = "empty"
            if arm == "onContainer":
                placed = True
            else:                       # back on the table, or lost and replaced by a new one
                on += 1
    elif action != "noAction":
        raise ValueError(f"unknown action {action!r}; actions are {ACTIONS}")
    new = HiddenState(arm, hand, on, come)
    unchanged = new == h and action != "moveToObject"
    if not placed:
        return new, -1.0, unchanged
    cleared = on == 0
    if come == 0 and cleared:
        return None, 0.0, False
    if come > 0:
        new = HiddenState(arm, hand, on + 1, come - 1)
    return new, 0.0 if cleared else -1.0, False


def start_states(max_objects: int = MAX_OBJECTS) -> list[tuple[HiddenState, float]]:
    """Episode starts and their probabilities: n ~ U{1..max_objects}, one on the table."""
    return [(HiddenState(START_ARM, START_HAND, 1, n - 1), 1.0 / max_objects) for n in range(1, max_objects + 1)]


@dataclass(frozen=True)
class SMDP:
    """A finite SMDP in arrays: Q(s,a) = R(s,a) + D(s,a) sum_s' P(s'|s,a) V(s'); missing mass is the terminal."""

    P: np.ndarray           # (S, A, S) probability of s' (rows sum to 1 - P(terminal))
    R: np.ndarray           # (S, A) expected reward
    D: np.ndarray           # (S, A) E[gamma^{k_a}]; k_a is independent of s'


@dataclass(frozen=True)
class ExactModel:
    """The SMDP on the hidden states reachable from the episode starts under any actions."""

    states: tuple[HiddenState, ...]
    actions: tuple[str, ...]
    smdp: SMDP
    start: np.ndarray        # (H,) episode-start probabilities

    def index(self, h: HiddenState) -> int:
        return self.states.index(h)


def action_discounts(robot: Robot, gamma: float = GAMMA, discount_unit: str = "second") -> dict[str, float]:
    """E[gamma^{k_a}] per action from the robot description; noAction is exact (0.01 s). Per
    decision (discount_unit "decision"): gamma for every action."""
    if discount_unit == "decision":
        return {a: float(gamma) for a in ACTIONS}
    out = {}
    for a in ACTIONS:
        mean, sd = robot.actions[a]
        out[a] = expected_discount(mean, sd, 0.0 if a == "noAction" else robot.min_duration, gamma)
    return out


def build_model(robot: Robot, gamma: float = GAMMA, max_objects: int = MAX_OBJECTS,
                discount_unit: str = "second") -> ExactModel:
    """Enumerate the hidden states reachable from the episode starts and tabulate the model."""
    disc = action_discounts(robot, gamma, discount_unit)
    stay = gamma ** robot.actions["noAction"][0] if discount_unit == "second" else gamma
    starts = start_states(max_objects)
    seen, frontier = set(), [h for h, _ in starts]
    while frontier:
        h = frontier.pop()
        if h not in seen:
            seen.add(h)
            frontier += [h2 for a in ACTIONS if (h2 := transition(h, a)[0]) is not None]
    states = tuple(sorted(seen, key=lambda h: (ARM_POSITIONS.index(h.armPosition), h.handStatus, h.on_table, h.to_come)))
    where = {h: i for i, h in enumerate(states)}
    n, m = len(states), len(ACTIONS)
    P, R, D = np.zeros((n, m, n)), np.zeros((n, m)), np.zeros((n, m))
    for i, h in enumerate(states):
        for j, a in enumerate(ACTIONS):
            h2, R[i, j], unchanged = transition(h, a)
            if h2 is not None:
                P[i, j, where[h2]] = 1.0
            D[i, j] = stay if unchanged else disc[a]
    start = np.zeros(n)
    for h, p in starts:
        start[where[h]] += p
    return ExactModel(states, ACTIONS, SMDP(P, R, D), start)


def backup(m: SMDP, v: np.ndarray) -> np.ndarray:
    """One Bellman backup, Eq. (1)'s fixed point in expectation: R + D * (P @ V), V(terminal) = 0."""
    return m.R + m.D * (m.P @ v)


def solve(m: SMDP, max_iter: int = 100) -> np.ndarray:
    """Q* (S, A) by policy iteration: value iteration's fixed point, each policy's value solved exactly.

    The self-loops of noAction discount by 0.9^0.01 = 0.99895, so plain value iteration
    would need ~30 000 sweeps to converge; a policy's value is one linear solve
    (I - D P_pi) V = R_pi, and greedy improvement stops after a few policies.
    """
    n = m.R.shape[0]
    rows = np.arange(n)
    pi = np.zeros(n, dtype=int)
    for _ in range(max_iter):
        v = np.linalg.solve(np.eye(n) - m.D[rows, pi, None] * m.P[rows, pi], m.R[rows, pi])
        q = backup(m, v)
        better = q.max(axis=1) > q[rows, pi] + 1e-12
        if not better.any():
            return q
        pi = np.where(better, q.argmax(axis=1), pi)
    raise RuntimeError("policy iteration did not converge")


def occupancy(model: ExactModel, behaviour: np.ndarray) -> np.ndarray:
    """Expected visits per episode of each hidden state (H,) under behaviour mu(a|h) (H, A).

    d = p0 + d P_mu, i.e. d = p0 (I - P_mu)^-1: the visit frequencies Q-learning samples
    each named state's hidden counts with.
    """
    p_mu = np.einsum("ha,hak->hk", behaviour, model.smdp.P)
    return np.linalg.solve((np.eye(len(model.states)) - p_mu).T, model.start)


def aliased(model: ExactModel, visits: np.ndarray) -> tuple[SMDP, np.ndarray]:
    """The named-state SMDP whose hidden counts are weighted by `visits` (H,); and its (16,) seen mask.

    P(s'|s,a) = sum_{h in s} w(h|s) P(named h' = s' | h, a) with w(h|s) = visits(h) /
    sum_{h in s} visits; likewise R. D depends only on the named state and the action.
    Under a fixed behaviour, Q-learning on the named states converges to this SMDP's Q*
    (Singh, Jaakkola & Jordan 1994).
    """
    named = np.array([PICKPLACE.index(h.named()) for h in model.states])
    to_named = np.zeros((len(model.states), PICKPLACE.n_states))
    to_named[np.arange(len(named)), named] = 1.0
    weight = to_named * visits[:, None]                              # (H, 16)
    total = weight.sum(axis=0)
    seen = total > 0
    w = np.divide(weight, total, out=np.zeros_like(weight), where=seen)   # w(h|s)
    m = model.smdp
    P = np.einsum("hs,hak,kt->sat", w, m.P, to_named)
    R = np.einsum("hs,ha->sa", w, m.R)
    D = np.einsum("hs,ha->sa", to_named, m.D) / np.maximum(to_named.sum(axis=0), 1)[:, None]
    return SMDP(P, R, D), seen


def epsilon_greedy(model: ExactModel, policy: np.ndarray, epsilon: float) -> np.ndarray:
    """mu(a|h) (H, A) of epsilon-greedy behaviour around a named-state policy (16,) of action indices."""
    named = np.array([PICKPLACE.index(h.named()) for h in model.states])
    n_a = len(model.actions)
    mu = np.full((len(model.states), n_a), epsilon / n_a)
    mu[np.arange(len(named)), policy[named]] += 1.0 - epsilon
    return mu


@dataclass(frozen=True)
class Reference:
    """The exact answer for each named state: its Q over the aliased SMDP, and what the hidden states say."""

    q: np.ndarray                           # (16, A) aliased Q*, nan for named states never reached
    hidden_greedy: dict[tuple, tuple[str, ...]]   # named state -> distinct greedy actions of its hidden states
    model: ExactModel
    q_hidden: np.ndarray                    # (H, A) Q* over the hidden states

    def reachable(self) -> list[tuple[str, str, str]]:
        return [tuple(PICKPLACE.state(s)) for s in range(PICKPLACE.n_states) if not np.isnan(self.q[s]).all()]

    def best_action(self, state) -> str:
        return PICKPLACE.actions[int(np.argmax(self.q[PICKPLACE.index(state)]))]

    def gap(self, state) -> float:
        """Q of the best action minus Q of the second best."""
        top = np.sort(self.q[PICKPLACE.index(state)])
        return float(top[-1] - top[-2])


def reference_policy(robot: Robot, epsilon: float, gamma: float = GAMMA, max_objects: int = MAX_OBJECTS,
                     max_iter: int = 20, discount_unit: str = "second") -> Reference:
    """The named-state policy the learner should end at, computed exactly (docs/choices.md "The arms").

    Start from any named policy; weight each named state's hidden counts by their exact
    occupancy under epsilon-greedy behaviour around it; solve that aliased SMDP; repeat
    with its greedy policy until the policy is its own fixed point.
    """
    model = build_model(robot, gamma, max_objects, discount_unit)
    q_hidden = solve(model.smdp)
    hidden_greedy: dict[tuple, tuple[str, ...]] = {}
    for h, row in zip(model.states, q_hidden):
        acts = hidden_greedy.get(h.named(), ())
        a = model.actions[int(np.argmax(row))]
        hidden_greedy[h.named()] = acts if a in acts else acts + (a,)
    policy = np.zeros(PICKPLACE.n_states, dtype=int)
    for _ in range(max_iter):
        m, seen = aliased(model, occupancy(model, epsilon_greedy(model, policy, epsilon)))
        q = solve(m)
        new = np.where(seen, q.argmax(axis=1), 0)
        if np.array_equal(new, policy):
            q[~seen] = np.nan
            return Reference(q, hidden_greedy, model, q_hidden)
        policy = new
    raise RuntimeError("no named-state policy is its own fixed point")


def start_return(model: ExactModel, policy: np.ndarray) -> float:
    """Expected discounted return from the episode start of a named-state policy (16,) of action indices.

    The objective a named-state policy can be judged by without any occupancy weights;
    measured over all 6^7 policies of the 7 reachable named states, the best (-3.4248) acts
    as `reference_policy` does in every state it reaches.
    """
    named = np.array([PICKPLACE.index(h.named()) for h in model.states])
    rows, a = np.arange(len(model.states)), policy[named]
    m = model.smdp
    v = np.linalg.solve(np.eye(len(rows)) - m.D[rows, a, None] * m.P[rows, a], m.R[rows, a])
    return float(v @ model.start)
