"""Arm service of the rewards task (the paper's Sec. 6): pick & place's arm (`service.ArmService`:
the same wiring, proprioception and messages), whose selection values each object in the state of
its kind (`rewards_qmdp.select_rewards_action`, Eq. 2) with the rewards task's Q-table
(`qtable-rewards-v1.json`)."""
from __future__ import annotations

from services.arm.rewards_qmdp import select_rewards_action
from services.arm.service import ArmService


class RewardsArmService(ArmService):
    def select(self, state, objects: dict, container):
        return select_rewards_action(self.qtable, state, objects, container, self.hand_xy,
                                     self.at_object if self.at_object in objects else None, self.config.threshold_m,
                                     container_id=self.arm.container,
                                     container_radius=self.robot.reach_radius("container", self.config.threshold_m,
                                                                              self.config.container_reach),
                                     held=self.held)
