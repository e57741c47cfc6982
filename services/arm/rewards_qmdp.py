"""Q-MDP action selection in the rewards task (the paper's Sec. 6; Eq. 2 with each object's reward).

The rewards task's state adds the kind of the object the arm works on (objectReward, robots/tasks/
smdp.py REWARDS), so Q(s, a) differs between a high- and a low-reward object. Eq. (2) is evaluated
for each object in the state of its own kind, with pick & place's rule (`qmdp.action_values`, the
one Eq. 2):

* holding an object, every action is valued in the held object's state (its kind is the arm's);
* with an empty hand, object i's actions (moveToObject to i, graspObject when i is under the hand)
  are valued in state (s, kind(i)), and so are the actions that need no object and
  moveToContainer; an action's value is its best over the objects, and moveToObject's landmark the
  object of the best value (ties: the first listed);
* with an empty hand and no object in memory, the state of the first kind (`DEFAULT_KIND`), which
  learning never visits (Q = 0 there: the arm waits).

With every object of one kind this is pick & place's Eq. (2) exactly: the same row for every object.
"""
from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

from robots.tasks.rewards import KINDS, rewards_layout
from services.arm.qmdp import Selection, action_values, selection, selection_inputs
from services.arm.qlearning import QTable

DEFAULT_KIND = KINDS[0]


def kind_of(landmark_id: str) -> str:
    """The objectReward value of an object's landmark id (robots/tasks/rewards.toml's prefixes)."""
    k = rewards_layout().kind_of(landmark_id)
    if k is None:
        raise ValueError(f"rewards task: {landmark_id!r} is no object of the task (ids are "
                         f"{', '.join(f'{x.prefix}-<n>' for x in rewards_layout().kinds.values())})")
    return k.name


def q_rows(qtable: QTable, state: tuple[str, str, str]) -> dict[str, dict[str, float]]:
    """Q(s, .) by action name for each kind: the rows of (state, kind)."""
    return {k: dict(zip(qtable.actions, qtable.values(tuple(state) + (k,)).tolist())) for k in KINDS}


def rewards_action_values(rows: Mapping[str, Mapping[str, float]], kinds: Sequence[str], held_kind: str | None,
                          p_objects=None, p_container=None, p_grasp=None, grasp_index: int | None = None):
    """Eq. (2) for every action with each object in the state of its kind (module docstring).

    rows: kind -> Q(s, .) (`q_rows`); kinds: the kind of each of the n objects of p_objects (..., n);
    held_kind: the held object's kind, or None; p_grasp (...) belongs to object `grasp_index`.
    Returns ({action: value (...)}, best object index (...) or None), as `qmdp.action_values`."""
    n = 0 if p_objects is None else np.shape(p_objects)[-1]
    if held_kind is not None or n == 0:
        return action_values(rows[held_kind or DEFAULT_KIND], p_objects if n else None, p_container, p_grasp)
    p_objects = np.asarray(p_objects, dtype=float)
    per = [action_values(rows[kinds[i]], p_objects[..., i:i + 1], p_container,
                         p_grasp if i == grasp_index else None)[0] for i in range(n)]
    values = {a: np.max(np.stack([v[a] for v in per]), axis=0) for a in per[0]}
    reach = np.stack([v["moveToObject"] for v in per], axis=-1)                        # (..., n)
    return values, np.argmax(reach, axis=-1)                                           # ties: first listed


def select_rewards_action(qtable: QTable, state, objects: Mapping[str, np.ndarray], container: np.ndarray | None,
                          hand_xy=None, grasp_target: str | None = None, threshold: float = 0.01,
                          container_id: str | None = None, container_radius: float | None = None,
                          held: str | None = None) -> Selection:
    """Q-MDP selection of one arm's action in the rewards task (Eq. 2 per object kind); the arguments
    are `qmdp.select_action`'s (state: pick & place's three values), and `held`, the held object's id."""
    rows = q_rows(qtable, state)
    inp = selection_inputs(objects, container, hand_xy, grasp_target, threshold, container_radius)
    ids = inp.ids
    v, best = rewards_action_values(rows, [kind_of(i) for i in ids], None if held is None else kind_of(held),
                                    inp.p_obj if ids else None, inp.p_cont, inp.p_grasp,
                                    ids.index(grasp_target) if inp.p_grasp is not None else None)
    return selection(qtable.actions, v, best, inp, set(rows[DEFAULT_KIND]), container_id, grasp_target)
