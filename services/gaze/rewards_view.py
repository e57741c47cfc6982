"""How the gaze models see an arm of the rewards task (the paper's Sec. 6): pick & place's view
(`models.arm_view`) with the object it holds, and Eq. (2)'s value with each object in the state of
its kind (`services.arm.rewards_qmdp`, the arm's own function), so that Eq. (4)'s predicted value,
Eq. (5)'s best of it (RU) and Eq. (7)'s gain (RUG) carry each object's reward."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from services.arm.qmdp import best_value, success_probability
from services.arm.rewards_qmdp import kind_of, q_rows, rewards_action_values
from services.gaze.models import ArmView, arm_view, success_now


@dataclass(frozen=True)
class RewardsArmView(ArmView):
    held: str | None = None           # the object in its hand at its next decision


def rewards_view(robot, side: str, cmd: dict | None, means, kinds, project: bool = True) -> RewardsArmView:
    """`arm_view`, and the object the arm holds when it next decides: the one it holds, or the one
    the grasp under way takes (planning past a grasp)."""
    v = arm_view(robot, side, cmd, means, kinds, project)
    held = None
    if v.state[1] == "grasping" and cmd is not None:
        held = cmd.get("held") or cmd.get("at_object")
    return RewardsArmView(**vars(v), held=held)


class RewardsArmValue:
    """`models.ArmValue` for the rewards task: Q-MDP's best value for one arm (Eq. 2 maximised over
    actions and objects, each object in the state of its kind), with each candidate's success
    probability replaceable by imagined ones (Eq. 4)."""

    def __init__(self, qtable, view: RewardsArmView, threshold: float, container_radius: float,
                 clouds: dict[str, np.ndarray], p_now: dict[str, float] | None = None):
        self.view = view
        self.rows = q_rows(qtable, view.state)
        self.threshold = threshold
        self.objects = list(view.objects)
        self.kinds = [kind_of(i) for i in self.objects]
        self.held_kind = None if view.held is None else kind_of(view.held)
        if p_now is None:
            ids = [*self.objects, *([view.container] if view.container else [])]
            p_now = success_now(ids, np.stack([clouds[i] for i in ids]) if ids else np.zeros((0, 1, 2)),
                                np.array([container_radius if i == view.container else threshold for i in ids]))
        self.p_obj = np.array([p_now[i] for i in self.objects])                              # (n,)
        self.p_cont = None if view.container is None else p_now[view.container]
        self.grasps = view.grasp_target is not None and view.hand_xy is not None
        self.p_grasp = (float(success_probability(clouds[view.grasp_target], view.hand_xy, threshold))
                        if self.grasps else None)
        self.grasp_index = self.objects.index(view.grasp_target) if self.grasps else None

    def relevant(self, landmark: str) -> bool:
        return landmark in self.objects or landmark == self.view.container

    def _values(self, p_obj, p_cont, p_grasp):
        values, _ = rewards_action_values(self.rows, self.kinds, self.held_kind, p_obj if self.objects else None,
                                          p_cont, p_grasp, self.grasp_index)
        return values

    def value(self) -> float:
        """max_a (1/J) Σ_j value(g^j, a) with the clouds as they are: Eq. (2)'s best value."""
        return float(best_value(self._values(self.p_obj, self.p_cont, self.p_grasp)))

    def predicted(self, landmarks: list[str], p_new: np.ndarray, p_grasp_new: np.ndarray | None) -> np.ndarray:
        """V_ms^{p_i} of Eq. (4) for each candidate landmark i (C,), as `models.ArmValue.predicted`."""
        C, O = p_new.shape
        p_obj = np.broadcast_to(self.p_obj, (C, O, len(self.objects))).copy()               # (C, O, n)
        p_cont = None if self.p_cont is None else np.full((C, O), self.p_cont)
        p_grasp = None if self.p_grasp is None else np.full((C, O), self.p_grasp)
        for c, i in enumerate(landmarks):
            if i in self.objects:
                p_obj[c, :, self.objects.index(i)] = p_new[c]
                if i == self.view.grasp_target and p_grasp is not None and p_grasp_new is not None:
                    p_grasp[c] = p_grasp_new
            elif i == self.view.container:
                p_cont[c] = p_new[c]
        return best_value(self._values(p_obj, p_cont, p_grasp)).mean(axis=1)
