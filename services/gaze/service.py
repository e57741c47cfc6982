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

    def inputs(self):
        tags = keys.frame_tags()                # only the events that end a fixation
        d = {keys.sim_event(self.trial, tags): ("event", self.on_event),
             keys.beliefs(self.trial, tags): ("beliefs", self.on_beliefs)}
        for arm in ARMS:
            d[keys.arm_command(self.trial, arm)] = ("arm_command", self.on_arm)
        return d

    def on_event(self, msg):
        if msg["frame"]:
            self.events.put(msg)
            self.expect(msg["seq"])

    def on_beliefs(self, msg):
        self.beliefs.put(msg)
        self.catch_up()

    def on_arm(self, msg):
        self.commands[msg["arm"]].put(msg)
        self.catch_up()

    def ready(self, seq):
        ev = self.events.get(seq)
        return (ev is not None and self.beliefs.get(seq) is not None
                and all(self.commands[a].get(seq) is not None for a in ev["acting"]))

    def run(self, seq):
        ev = self.events.pop(seq)
        for a in ev["acting"]:
            self.arm_state[a] = self.commands[a].get(seq)
        self.decide(ev, self.beliefs.get(seq))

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
