"""Q-MDP manipulation action selection under location uncertainty (Sec. 3.4.2, Eq. 2).

Owns the mapping from the visual memory's particle beliefs to an arm's action:
    a_ms = argmax_a (1/J) sum_j value(g^j, a)                                   (2)
value(g^j, a) = Q(s, a) if action a succeeds for particle g^j (the offset between the
hand's target and the particle is <= threshold, metres), else Q(s, a2) - 1, where a2 is
the second best action of state s ("it takes the Q-value of the second best action and
is punished by adding -1"): the ranking of Q(s, .) over the actions available now. The
mean over particles is p Q(s,a) + (1 - p)(Q(s,a2) - 1), p = `success_probability`.

Landmark-directed actions:
* moveToObject: the hand goes to the belief mean of an object; success iff the particle
  is within threshold of that mean. Every object in `objects` (the caller passes those in
  this arm's reach and not held) is evaluated; the best one is the landmark.
* moveToContainer: the same, on the arm's container belief.
* graspObject: the hand is where it last moved (hand_xy); success iff the particle of the
  object it moved to (grasp_target) is within threshold of hand_xy.
* releaseObject, moveToTable, noAction: no landmark, always succeed (value Q(s,a)).
An action whose landmark is not in memory (no object, container unseen, no grasp target)
is unavailable: value -inf, never chosen. Ties break to the action listed first in
ACTIONS, except that noAction wins exact ties (it is the do-nothing action).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import numpy as np

from .qlearning import QTable

ALWAYS_SUCCEED = ("releaseObject", "moveToTable", "noAction")


def success_probability(particles: np.ndarray, target_xy: np.ndarray, threshold: float) -> np.ndarray:
    """Fraction of particles within threshold (m) of the target: (..., J, 2), (..., 2) -> (...)."""
    particles = np.asarray(particles, dtype=float)
    target_xy = np.asarray(target_xy, dtype=float)
    d2 = np.sum((particles - target_xy[..., None, :]) ** 2, axis=-1)    # (..., J)
    return np.mean(d2 <= threshold * threshold, axis=-1)


def expected_value(p, q_a, q_second):
    """Eq. (2)'s particle mean for success probability p: p Q(s,a) + (1 - p)(Q(s,a2) - 1)."""
    return p * q_a + (1.0 - p) * (q_second - 1.0)


def switch_point(q_row, action: int) -> float:
    """The success probability above which Eq. (2) takes `action`, the best of its state, over the
    second best a2 when a2 succeeds for sure: p Q(a) + (1 - p)(Q(a2) - 1) = Q(a2), i.e.
    p* = 1 / (1 + Q(a) - Q(a2)). A small gap between the two makes the arm wait for near-certainty."""
    q = np.asarray(q_row, dtype=float)
    others = np.delete(q, action)
    if q[action] < others.max():
        raise ValueError(f"action {action} is not the best of its state: Q = {q.tolist()}")
    return float(1.0 / (1.0 + q[action] - others.max()))


def discrete_state(arm_position: str, hand_status: str, objects_on_table: bool) -> tuple[str, str, str]:
    """The pick & place SMDP state (Sec. 3.1) from the arm's pose, its hand and its table side."""
    if arm_position not in ("onObject", "onTable", "onContainer", "outsideTable"):
        raise ValueError(f"armPosition must be onObject/onTable/onContainer/outsideTable, got {arm_position!r}")
    if hand_status not in ("grasping", "empty"):
        raise ValueError(f"handStatus must be grasping/empty, got {hand_status!r}")
    return (arm_position, hand_status, "objectsOnTable" if objects_on_table else "empty")


@dataclass(frozen=True)
class Selection:
    """The chosen action, its landmark and where the hand aims, and every action's value."""

    action: str
    landmark: str | None
    target_xy: tuple[float, float] | None
    values: dict[str, float]              # Eq. (2) value of each action (-inf: unavailable)
    success: dict[str, float]             # success probability of each available action
    landmarks: dict[str, str | None]      # each action's best landmark


def _mean_xy(particles: np.ndarray) -> np.ndarray:
    return np.asarray(particles, dtype=float).reshape(-1, 2).mean(axis=0)


def available_actions(has_objects: bool, has_container: bool, has_grasp: bool) -> set[str]:
    """The actions Eq. (2) can evaluate now: those that need no landmark, and those whose landmark
    is in memory (an object to reach, the arm's container, an object under the hand to grasp)."""
    out = set(ALWAYS_SUCCEED)
    if has_objects:
        out.add("moveToObject")
    if has_container:
        out.add("moveToContainer")
    if has_grasp:
        out.add("graspObject")
    return out


def greedy(values: Mapping[str, float], actions) -> str:
    """The action of the highest value; noAction wins exact ties (it is the do-nothing action),
    other ties go to the action listed first in `actions`."""
    top = max(values[a] for a in actions)
    if "noAction" in values and values["noAction"] == top:
        return "noAction"
    return next(a for a in actions if values[a] == top)


def action_values(q: Mapping[str, float], p_objects=None, p_container=None, p_grasp=None):
    """Eq. (2) for every action of one state, given the success probability of each landmark action.

    The one place Eq. (2) is computed: the arm's selection (`select_action`) and the gaze models'
    look-ahead (Eq. 4, 7) both call it, the look-ahead with arrays of imagined probabilities.
    q: Q(s, .) by action name. p_objects (..., n): moveToObject's success probability for each
    of n objects (None or n = 0: unavailable); p_container (...) and p_grasp (...): None when
    unavailable. Returns ({action: value (...)}, best object index (...) or None); an
    unavailable action is -inf. Q(s, a2), the failure's value, is the second best Q among the
    available actions.
    """
    has_obj = p_objects is not None and np.shape(p_objects)[-1] > 0
    can = available_actions(has_obj, p_container is not None, p_grasp is not None)
    avail = [a for a in q if a in can]
    ranked = sorted((q[a] for a in avail), reverse=True)
    q_second = ranked[1] if len(ranked) > 1 else ranked[0]
    shape = np.shape(p_objects)[:-1] if has_obj else np.shape(p_container if p_container is not None else
                                                               (p_grasp if p_grasp is not None else 0.0))
    values = {a: np.full(shape, -np.inf) for a in q}
    for a in ALWAYS_SUCCEED:
        if a in q:
            values[a] = np.full(shape, float(q[a]))
    best_object = None
    if has_obj:
        v = expected_value(np.asarray(p_objects, dtype=float), q["moveToObject"], q_second)     # (..., n)
        best_object = np.argmax(v, axis=-1)                                                    # ties: first listed
        values["moveToObject"] = np.take_along_axis(v, best_object[..., None], axis=-1)[..., 0]
    if p_container is not None:
        values["moveToContainer"] = expected_value(np.asarray(p_container, dtype=float), q["moveToContainer"], q_second)
    if p_grasp is not None:
        values["graspObject"] = expected_value(np.asarray(p_grasp, dtype=float), q["graspObject"], q_second)
    return values, best_object


def best_value(values: Mapping[str, np.ndarray]) -> np.ndarray:
    """max_a of Eq. (2)'s values: the arm's current value max_a V^a (Eq. 7's second term)."""
    return np.max(np.stack(list(values.values())), axis=0)


def select_action(qtable: QTable, state, objects: Mapping[str, np.ndarray], container: np.ndarray | None,
                  hand_xy=None, grasp_target: str | None = None, threshold: float = 0.01,
                  container_id: str | None = None, container_radius: float | None = None) -> Selection:
    """Q-MDP selection of one arm's manipulation action (Eq. 2); see the module docstring.

    objects: id -> particles (J, 2) of the objects in this arm's reach (not the held one);
    container: the arm's container particles (J, 2) or None if unseen; hand_xy: where the
    hand last moved to (x, y); grasp_target: the object the hand moved to, if any;
    container_id names the container landmark in the Selection; container_radius: how far
    from the container's centre a moveToContainer succeeds (default: the threshold).
    """
    q = dict(zip(qtable.actions, qtable.values(state).tolist()))
    inp = selection_inputs(objects, container, hand_xy, grasp_target, threshold, container_radius)
    v, best = action_values(q, inp.p_obj if inp.ids else None, inp.p_cont, inp.p_grasp)
    return selection(qtable.actions, v, best, inp, set(q), container_id, grasp_target)


@dataclass(frozen=True)
class SelectionInputs:
    """What Eq. (2) needs of the clouds for one arm's selection: each object's success probability
    at its mean, the container's and the grasp target's at the hand (None where there is none)."""
    ids: list
    means: list
    p_obj: np.ndarray
    p_cont: float | None
    c_mean: np.ndarray | None
    p_grasp: float | None
    hxy: np.ndarray | None


def selection_inputs(objects: Mapping[str, np.ndarray], container: np.ndarray | None, hand_xy,
                     grasp_target: str | None, threshold: float, container_radius: float | None) -> SelectionInputs:
    """The success probabilities of `select_action`'s arguments (see there)."""
    if threshold <= 0:
        raise ValueError(f"threshold must be > 0 metres, got {threshold}")
    ids = list(objects)
    clouds = [np.asarray(objects[i], dtype=float) for i in ids]
    means = [_mean_xy(c) for c in clouds]
    p_obj = np.array([float(success_probability(c, m, threshold)) for c, m in zip(clouds, means)])
    p_cont = c_mean = None
    if container is not None:
        c_mean = _mean_xy(container)
        p_cont = float(success_probability(np.asarray(container, dtype=float), c_mean,
                                           threshold if container_radius is None else container_radius))
    p_grasp = hxy = None
    if grasp_target is not None and grasp_target in objects and hand_xy is not None:
        hxy = np.asarray(hand_xy, dtype=float)[:2]
        p_grasp = float(success_probability(np.asarray(objects[grasp_target], dtype=float), hxy, threshold))
    return SelectionInputs(ids, means, p_obj, p_cont, c_mean, p_grasp, hxy)


def selection(actions, v: Mapping[str, np.ndarray], best, inp: SelectionInputs, available,
              container_id: str | None, grasp_target: str | None) -> Selection:
    """The greedy action of Eq. (2)'s values `v` (best: the best object's index), with each action's
    success probability, landmark and target; `available`: the actions the Q-table has."""
    values = {a: float(v[a]) for a in actions}
    success: dict[str, float] = {a: 1.0 for a in ALWAYS_SUCCEED if a in available}
    landmarks: dict[str, str | None] = {a: None for a in actions}
    targets: dict[str, tuple[float, float] | None] = {a: None for a in actions}
    if best is not None:
        b = int(best)
        success["moveToObject"], landmarks["moveToObject"] = float(inp.p_obj[b]), inp.ids[b]
        targets["moveToObject"] = tuple(inp.means[b].tolist())
    if inp.p_cont is not None:
        success["moveToContainer"], landmarks["moveToContainer"] = inp.p_cont, container_id
        targets["moveToContainer"] = tuple(inp.c_mean.tolist())
    if inp.p_grasp is not None:
        success["graspObject"], landmarks["graspObject"] = inp.p_grasp, grasp_target
        targets["graspObject"] = tuple(inp.hxy.tolist())
    action = greedy(values, actions)
    return Selection(action, landmarks[action], targets[action], values, success, landmarks)
