"""Q-MDP action selection for Johansson's task (Sec. 3.4.2, Eq. 2, over the SMDP of Sec. 5.1).

The same rule as pick & place (`qmdp`): a_ms = argmax_a (1/J) sum_j value(g^j, a), value =
Q(s, a) if action a succeeds for particle g^j, else Q(s, a2) - 1 with a2 the second best action
available (`qmdp.expected_value`, `qmdp.greedy`). What differs is which landmark each action
depends on and where its success is judged:

* a move (moveToBar, moveToTarget, moveToPos1..6) is aimed at the belief mean of the landmark it
  is directed at (`smdp.johansson_landmarks`, its first landmark); it succeeds for a particle
  within the threshold of that mean;
* graspBar is judged at where the hand was sent for the grasp site (the hand's aim, `hand_xy`,
  from the arm's own last move), and releaseBar at onSupport at where it was sent for the support;
  releaseBar anywhere else needs no landmark (letting go always happens);
* noAction needs none.
An action whose landmark is not in visual memory is unavailable (-inf), as in `qmdp`.

`probabilities` gives each action's success probability from the clouds' probabilities (at
their means, and the at-hand one), scalars or arrays of any common shape: the arm's selection
(`select`) and the gaze models' look-ahead (Eq. 4, 7; services/gaze/johansson_view.py) share it.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import numpy as np

from .qlearning import QTable
from .qmdp import expected_value, greedy, success_probability
from robots.tasks.smdp import JOHANSSON_ACTIONS, johansson_landmarks

AT_HAND = {"graspBar": ("onBar", "grasp_site"), "releaseBar": ("onSupport", "support")}


def aimed_landmark(state, action: str) -> str | None:
    """The landmark an action's success depends on in a state, or None (module docstring)."""
    if action == "releaseBar" and tuple(state)[0] != "onSupport":
        return None
    lms = johansson_landmarks(state, action)
    return lms[0] if lms else None


def at_hand(state) -> str | None:
    """The landmark the hand is at, whose success is judged at the hand's aim: the grasp site on
    the bar with an empty hand, the support at onSupport carrying; else None."""
    pos, hand = tuple(state)[:2]
    if pos == "onBar" and hand == "handEmpty":
        return "grasp_site"
    if pos == "onSupport" and hand == "graspingBar":
        return "support"
    return None


def used_landmarks(state) -> set[str]:
    """The landmarks whose beliefs the actions of a state depend on."""
    return {lm for a in JOHANSSON_ACTIONS if (lm := aimed_landmark(state, a)) is not None}


def probabilities(state, p_mean: Mapping[str, object], p_hand=None) -> dict[str, object]:
    """Each action's success probability, None where its landmark is not in memory.

    p_mean: landmark -> probability that it lies within the threshold of its own belief mean;
    p_hand: that the landmark the hand is at (`at_hand`) lies within the threshold of the hand's
    aim (None: unknown, the at-hand action is unavailable)."""
    here = at_hand(state)
    out: dict[str, object] = {}
    for a in JOHANSSON_ACTIONS:
        lm = aimed_landmark(state, a)
        if lm is None:
            out[a] = 1.0
        elif a in AT_HAND:
            out[a] = p_hand if lm == here else (None if lm not in p_mean else p_mean[lm])
        else:
            out[a] = p_mean.get(lm)
    return out


def action_values(q: Mapping[str, float], probs: Mapping[str, object]) -> dict[str, np.ndarray]:
    """Eq. (2) for every action, given each one's success probability (None: unavailable, -inf).
    Q(s, a2), the failure's value, is the second best Q among the available actions."""
    avail = [a for a in q if probs.get(a) is not None]
    ranked = sorted((q[a] for a in avail), reverse=True)
    q_second = ranked[1] if len(ranked) > 1 else ranked[0]
    shape = np.broadcast_shapes(*(np.shape(probs[a]) for a in avail))
    values = {}
    for a in q:
        p = probs.get(a)
        values[a] = (np.full(shape, -np.inf) if p is None else
                     np.broadcast_to(expected_value(np.asarray(p, dtype=float), q[a], q_second), shape))
    return values


@dataclass(frozen=True)
class Selection:
    action: str
    landmark: str | None
    target_xy: tuple[float, float] | None
    values: dict[str, float]
    success: dict[str, float]


def means_and_probabilities(clouds: Mapping[str, np.ndarray], threshold: float) -> tuple[dict, dict]:
    """Each cloud's mean (2,) and the probability it lies within the threshold of it."""
    means = {i: np.asarray(c, dtype=float).reshape(-1, 2).mean(axis=0) for i, c in clouds.items()}
    return means, {i: float(success_probability(clouds[i], means[i], threshold)) for i in clouds}


def select(qtable: QTable, state, clouds: Mapping[str, np.ndarray], threshold: float,
           hand_xy=None) -> Selection:
    """Q-MDP selection of the arm's action (Eq. 2) in Johansson's task; see the module docstring.

    clouds: landmark id -> particles (J, 2) in visual memory; hand_xy: where the hand was last
    aimed (x, y), for the at-hand landmark's grasp or release."""
    if threshold <= 0:
        raise ValueError(f"threshold must be > 0 metres, got {threshold}")
    means, p_mean = means_and_probabilities(clouds, threshold)
    here = at_hand(state)
    p_hand = None
    if here is not None and here in clouds and hand_xy is not None:
        p_hand = float(success_probability(clouds[here], np.asarray(hand_xy, dtype=float)[:2], threshold))
    probs = probabilities(state, p_mean, p_hand)
    q = dict(zip(qtable.actions, qtable.values(state).tolist()))
    v = action_values(q, probs)
    values = {a: float(v[a]) for a in qtable.actions}
    action = greedy(values, qtable.actions)
    lm = aimed_landmark(state, action)
    target = None
    src = None if lm is None else (hand_xy if action in AT_HAND else means.get(lm))
    if src is not None:
        target = tuple(np.asarray(src, dtype=float)[:2].tolist())
    success = {a: float(p) for a, p in probs.items() if p is not None}
    return Selection(action, lm, target, values, success)
