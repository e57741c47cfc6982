"""Arm service of Johansson's task (Sec. 5.1): the one arm's SMDP state and Q-MDP selection.

The same wiring as the pick & place arm (`service.ArmService`): it reads the beliefs of the events
it acts at and answers each with its arm_command; what differs is the state (armPosition,
handStatus, targetStatus), the Q-table (`qtable-johansson-v1.json`) and the selection
(`johansson_qmdp.select`). Proprioception: its own results (armPosition, handStatus), the
switch's touch, a successful moveToTarget carrying the bar (targetTouched), and where its hand was
aimed: a move's aim, or after a missed move (aborted, the hand back where it started) the aim it
had before.

reads:  memory/beliefs tagged for this arm
writes: arm/<side>/command (its action, the landmark it depends on, the aim, its state, Eq. 2's
        value of each action)
"""
from __future__ import annotations

import numpy as np

from protocol import keys
from services.arm.johansson_qmdp import select
from robots.tasks.smdp import JOHANSSON_START, JohanssonWorld, johansson_stays_put
from services.models import check_models, load_qtable
from services.arm.service import ArmRole


class JohanssonArmService(ArmRole):
    def __init__(self, trial_id, config, bus, robot=None, side: str = "right", qtable=None):
        self.side = side
        self.name = f"arm-{side}"
        super().__init__(trial_id, config, bus, robot)
        if qtable is None:      # the shipped table must be made for this robot description
            check_models(config, self.robot, ("arm",))
        self.qtable = qtable or load_qtable(config, self.robot)
        self.world = JohanssonWorld(*JOHANSSON_START)
        self.hand_xy: np.ndarray | None = None       # where the hand was last aimed (its own command)
        self.at: str | None = None                   # the landmark that aim was for
        self.before_move: tuple = (None, None)       # (hand_xy, at) before the move under way

    def record(self, r: dict):
        """Proprioception: where the arm is, whether it holds the bar, whether the bar's tip touched."""
        target = self.world.targetStatus
        if (r["action"] == "moveToTarget" and r["outcome"] == "success" and r["hand_status"] == "graspingBar"
                and r["arm_position"] == "onTarget"):
            target = "targetTouched"
        self.world = JohanssonWorld(r["arm_position"], r["hand_status"], target)
        if r["action"].startswith("moveTo") and r["outcome"] == "failure":
            # a missed move is aborted: the hand is back where it started, so is its aim (and the
            # grasp is judged there again, docs/choices.md "moving to a landmark")
            self.hand_xy, self.at = self.before_move

    def decide(self, seq: int, bel: dict):
        clouds = {b["id"]: b["particles"] for b in bel["landmarks"]}
        state = self.world.discrete()
        sel = select(self.qtable, state, clouds, self.config.threshold_m, self.hand_xy)
        action = sel.action
        if johansson_stays_put(self.world, action):
            action = "noAction"          # it would change nothing: wait for the next frame instead
        target = None if sel.target_xy is None or action == "noAction" else [float(v) for v in sel.target_xy]
        if action.startswith("moveTo") and target is not None:
            self.before_move = (self.hand_xy, self.at)
            self.hand_xy, self.at = np.asarray(target, dtype=float), sel.landmark
        self.send(keys.arm_command(self.trial, self.side), "arm_command", seq=seq, arm=self.side,
                  action=action, landmark=None if action == "noAction" else sel.landmark, target=target,
                  state={"armPosition": state[0], "handStatus": state[1], "targetStatus": state[2]},
                  values={k: (float(v) if np.isfinite(v) else None) for k, v in sel.values.items()},
                  hand_target=None if self.hand_xy is None else [float(v) for v in self.hand_xy],
                  at_object=self.at, held="bar" if state[1] == "graspingBar" else None,
                  p_success=None if action == "noAction" else float(sel.success.get(action, 1.0)))
