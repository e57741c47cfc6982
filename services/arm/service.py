"""Arm service: one arm's controller — its SMDP state and Q-MDP action selection (Sec. 3.4.2).

reads:  memory/beliefs of the events this arm acts at (seq n; they repeat the event's results,
        so the arm's own outcome and the memory after event n come in one message)
writes: arm/<side>/command (seq n: the next action, its landmark and target, the arm's state
        and the value of each action — what the gaze models read)
"""
from __future__ import annotations

import numpy as np

from protocol import keys
from services.arm.qmdp import discrete_state, select_action
from robots.tasks.smdp import stays_put
from services.memory import particle_filter as pf
from services.models import check_models, load_qtable
from services.runtime.service import Service


class ArmRole(Service):
    """What every task's arm does with memory's beliefs: take its own action results
    (`record`, proprioception) and, when it must act, select (`decide`)."""
    side: str

    def inputs(self):
        # only the events this arm must answer: memory publishes them in seq order
        return {keys.beliefs(self.trial, keys.arm_tags(self.side)): ("beliefs", self.on_beliefs)}

    def on_beliefs(self, msg):
        for r in msg["arm_results"]:
            if r["arm"] == self.side:
                self.record(r)
        if self.side in msg["acting"]:
            self.decide(msg["seq"], msg)


class ArmService(ArmRole):
    def __init__(self, trial_id, config, bus, robot=None, side: str = "left", qtable=None):
        self.side = side
        self.name = f"arm-{side}"
        super().__init__(trial_id, config, bus, robot)
        self.arm = self.robot.arms[side]
        if qtable is None:      # the shipped table must be made for this robot description
            check_models(config, self.robot, ("arm",))
        self.qtable = qtable or load_qtable(config, self.robot)
        self.arm_position, self.hand_status = "outsideTable", "empty"
        self.hand_xy: np.ndarray | None = None      # where the hand was last sent (its own command)
        self.at_object: str | None = None           # the object the hand went to
        self.held: str | None = None
        self.objects_known = False

    def record(self, r: dict):
        """Proprioception: the arm's discrete position and whether the magnet holds an object."""
        self.arm_position, self.hand_status = r["arm_position"], r["hand_status"]
        if r["action"] == "graspObject" and r["hand_status"] == "grasping":
            self.held = r["landmark"]
        if r["hand_status"] == "empty":
            self.held = None
        if r["arm_position"] != "onObject":
            self.at_object = None

    def stays_put(self, action: str) -> bool:
        """An action that would leave the arm's SMDP state as it is: a move to where the hand already
        is, a grasp while holding, a release while empty. The robot does not spend an action's
        duration on it; it waits (noAction) and decides again at the next frame."""
        return stays_put(self.arm_position, self.hand_status, self.objects_known, action)

    def select(self, state, objects: dict, container):
        """Eq. (2)'s selection in the arm's state, over the objects in its reach and its container."""
        return select_action(self.qtable, state, objects, container, self.hand_xy,
                             self.at_object if self.at_object in objects else None, self.config.threshold_m,
                             container_id=self.arm.container,
                             container_radius=self.robot.reach_radius("container", self.config.threshold_m,
                                                                      self.config.container_reach))

    def decide(self, seq: int, bel: dict):
        objects, container = {}, None
        for b in bel["landmarks"]:
            if b["id"] == self.arm.container:
                container = b["particles"]
            elif b["kind"] == "object" and b["id"] != self.held and self.arm.reaches(pf.mean(b["particles"])):
                objects[b["id"]] = b["particles"]
        self.objects_known = bool(objects)
        state = discrete_state(self.arm_position, self.hand_status, self.objects_known)
        sel = self.select(state, objects, container)
        action = sel.action
        if self.stays_put(action):
            action = "noAction"          # the hand is already there: wait for the next frame instead
        target = None if sel.target_xy is None or action == "noAction" else [float(v) for v in sel.target_xy]
        if action in ("moveToObject", "moveToContainer"):
            self.hand_xy = np.asarray(sel.target_xy, dtype=float)
            self.at_object = sel.landmark if action == "moveToObject" else None
        self.send(keys.arm_command(self.trial, self.side), "arm_command", seq=seq, arm=self.side,
                  action=action, landmark=None if action == "noAction" else sel.landmark, target=target,
                  state={"armPosition": self.arm_position, "handStatus": self.hand_status,
                         "tableStatus": "objectsOnTable" if objects else "empty"},
                  values={k: (float(v) if np.isfinite(v) else None) for k, v in sel.values.items()},
                  hand_target=None if self.hand_xy is None else [float(v) for v in self.hand_xy],
                  at_object=self.at_object, held=self.held,
                  p_success=None if action == "noAction" else float(sel.success.get(action, 1.0)))
