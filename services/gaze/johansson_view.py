"""The gaze models' view of the one arm of Johansson's task (Sec. 5, 5.3): its state and Eq. 2's value.

The counterpart of `models.arm_view` / `models.ArmValue` for the Johansson SMDP: the look-ahead
(Eq. 3-8) is the models' own; this module says which landmarks the arm's actions depend on in
the state it will decide in, and how an imagined posterior changes max_a of Eq. (2), with the arm
controller's own functions (`services.arm.johansson_qmdp`). With one arm there is no gaze
allocation between motor systems: RU and RUG fixate alike (Sec. 5.3).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from services.arm.johansson_qmdp import action_values, at_hand, probabilities, used_landmarks
from services.arm.qmdp import success_probability
from robots.tasks.smdp import JOHANSSON_START, JohanssonWorld, johansson_effect


@dataclass(frozen=True)
class JohanssonView:
    """The arm as the gaze plans for it: its state at its next decision."""
    arm: str
    state: tuple[str, str, str]
    used: frozenset                    # landmarks its actions depend on in that state
    hand_xy: np.ndarray | None         # where its hand was last aimed
    grasp_target: str | None           # the landmark at the hand (grasp site, or support), if aimed at

    def uses(self, landmark: str) -> bool:
        return landmark in self.used


def johansson_view(side: str, cmd: dict | None, project: bool = True) -> JohanssonView:
    """With `project`, the state the arm's running action leads to if it succeeds (its next
    decision, `smdp.johansson_effect`); without, the state of its last selection."""
    if cmd is None:
        world, action, hxy, at = JohanssonWorld(*JOHANSSON_START), "noAction", None, None
    else:
        s = cmd["state"]
        world = JohanssonWorld(s["armPosition"], s["handStatus"], s.get("targetStatus", "targetUntouched"))
        action, at = cmd["action"], cmd.get("at_object")
        hxy = None if cmd.get("hand_target") is None else np.asarray(cmd["hand_target"], dtype=float)
    if project:
        world, _ = johansson_effect(world, action)
    state = world.discrete()
    here = at_hand(state)
    return JohanssonView(side, state, frozenset(used_landmarks(state)), hxy, here if here == at else None)


class JohanssonArmValue:
    """max_a of Eq. (2) for the arm, with any one landmark's success probability replaced by
    imagined ones (Eq. 4): the interface of `models.ArmValue`."""

    def __init__(self, qtable, view: JohanssonView, threshold: float, clouds: dict[str, np.ndarray],
                 p_now: dict[str, float]):
        self.view = view
        self.q = dict(zip(qtable.actions, qtable.values(view.state).tolist()))
        self.p_mean = {i: p_now[i] for i in clouds}
        self.grasps = view.grasp_target is not None and view.hand_xy is not None and view.grasp_target in clouds
        self.p_hand = (float(success_probability(clouds[view.grasp_target], view.hand_xy, threshold))
                       if self.grasps else None)

    def relevant(self, landmark: str) -> bool:
        return self.view.uses(landmark)

    def value(self) -> float:
        values = action_values(self.q, probabilities(self.view.state, self.p_mean, self.p_hand))
        return float(np.max([np.max(v) for v in values.values()]))

    def predicted(self, landmarks: list[str], p_new: np.ndarray, p_grasp_new: np.ndarray | None) -> np.ndarray:
        """V_ms^{p_i} of Eq. (4) for each candidate i (C,): p_new (C, O) its imagined success
        probabilities at its posterior means, p_grasp_new (O,) the at-hand landmark's at the hand."""
        out = np.empty(len(landmarks))
        for c, i in enumerate(landmarks):
            p_mean = dict(self.p_mean)
            p_mean[i] = p_new[c]
            p_hand = p_grasp_new if (i == self.view.grasp_target and p_grasp_new is not None) else self.p_hand
            values = action_values(self.q, probabilities(self.view.state, p_mean, p_hand))
            out[c] = np.max(np.stack([np.broadcast_to(v, p_new[c].shape) for v in values.values()]), axis=0).mean()
        return out
