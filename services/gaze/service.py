"""Gaze service: after every frame, choose the next fixation with the trial's strategy.

reads:  sim/event, memory/beliefs, arm/<side>/command (each arm's state and target)
writes: gaze/command (seq n: where to look after event n)
A fixation costs the robot's decision time plus its saccade (Sec. 5.3); the sim applies that.
"""
from __future__ import annotations

import numpy as np

from protocol import keys
from protocol.messages import ARMS
from services.gaze.strategies import GazeInput, make_strategy
from services.runtime.service import SeqBuffer, Service


class GazeService(Service):
    name = "gaze"

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.strategy = make_strategy(self.config.strategy, self.rng, robot=self.robot, config=self.config)
        self.events = SeqBuffer(keep=64)
        self.beliefs = SeqBuffer(keep=8)
        self.commands = {arm: SeqBuffer(keep=8) for arm in ARMS}
        self.arm_state: dict[str, dict] = {}
        self.pending: list[int] = []

    def inputs(self):
        d = {keys.sim_event(self.trial): ("event", self.on_event),
             keys.beliefs(self.trial): ("beliefs", self.on_beliefs)}
        for arm in ARMS:
            d[keys.arm_command(self.trial, arm)] = ("arm_command", self.on_arm)
        return d

    def on_event(self, msg):
        if msg["frame"]:
            self.events.put(msg)
            self.pending.append(msg["seq"])
            self._try()

    def on_beliefs(self, msg):
        self.beliefs.put(msg)
        self._try()

    def on_arm(self, msg):
        self.commands[msg["arm"]].put(msg)
        self._try()

    def _try(self):
        while self.pending:
            seq = self.pending[0]
            ev, bel = self.events.get(seq), self.beliefs.get(seq)
            if ev is None or bel is None or any(self.commands[a].get(seq) is None for a in ev["acting"]):
                return
            for a in ev["acting"]:
                self.arm_state[a] = self.commands[a].get(seq)
            self.pending.pop(0)
            self.decide(ev, bel)

    def decide(self, ev, bel):
        landmarks = {b["id"]: b["particles"] for b in bel["landmarks"]}
        kinds = {b["id"]: b["kind"] for b in bel["landmarks"]}
        choice = self.strategy.choose(GazeInput(landmarks, kinds, dict(self.arm_state)))
        if choice.landmark is None:
            x, y = self.robot.head.home_fixation
            target = [float(x), float(y), self.robot.landmark_height("object")]
        else:
            m = np.mean(landmarks[choice.landmark], axis=0)
            target = [float(m[0]), float(m[1]), self.robot.landmark_height(kinds[choice.landmark])]
        self.send(keys.gaze_command(self.trial), "gaze_command", seq=ev["seq"], target=target,
                  landmark=choice.landmark, strategy=self.config.strategy)
