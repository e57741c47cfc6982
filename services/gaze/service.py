"""Gaze service: after every frame, choose the next fixation with the trial's strategy.

reads:  memory/beliefs of frame events (seq n, naming the arms that act at n), and, for the
        strategies that read the arms (the models), arm/<side>/command (each arm's state and target)
writes: gaze/command (seq n: where to look after event n)
A fixation costs the robot's decision time plus its saccade (Sec. 5.3); the sim applies that.
Random and Round Robin read no arm, so they answer as soon as the beliefs come, and receive
no arm traffic at all, unless the trial has visual search on (Sec. 4.3, search.py: Eq. 9
needs each arm's state).
"""
from __future__ import annotations

import numpy as np

from protocol import keys
from protocol.messages import ARMS
from services.gaze.search import with_visual_search
from services.gaze.registry import make_strategy
from services.gaze.strategies import GazeInput, fixation_point
from services.models import check_models
from services.runtime.service import SeqBuffer, Service


class GazeService(Service):
    name = "gaze"

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        check_models(self.config, self.robot, ("gaze",))     # its learnt models, made for this robot
        self.strategy = with_visual_search(      # Sec. 4.3: the search as one more perceptual action, if on
            make_strategy(self.config.strategy, self.rng, robot=self.robot, config=self.config), self.robot, self.config)
        self.beliefs = SeqBuffer(keep=64)
        self.commands = {arm: SeqBuffer(keep=64) for arm in ARMS}
        self.arm_state: dict[str, dict] = {}

    def inputs(self):
        # beliefs of the events that end a fixation: they say which arms act at the same seq
        d = {keys.beliefs(self.trial, keys.frame_tags()): ("beliefs", self.on_beliefs)}
        if self.strategy.reads_arms:
            for arm in ARMS:
                key = keys.arm_command(self.trial, arm)
                d[key] = ("arm_command", self.speaks_for(key, "arm", arm, self.on_arm))
        return d

    def on_beliefs(self, msg):
        if msg["frame"]:
            why = self.beliefs.put(msg)
            if why:
                self.reject(f"beliefs {why}")
                return
            self.expect(msg["seq"])

    def on_arm(self, msg):
        why = self.commands[msg["arm"]].put(msg)
        if why:
            self.reject(f"arm_command of the {msg['arm']} arm: {why}")
            return
        self.catch_up()

    def arm_seqs(self, bel) -> dict[str, int]:
        """The arm_command each arm's state comes from at event n: the one it answers n with if
        it acts at n, else the last one the sim applied (messages from different services may
        arrive in any order, so the gaze waits for exactly these)."""
        return {a: bel["seq"] if a in bel["acting"] else bel["commands"][a] for a in ARMS}

    def ready(self, seq):
        bel = self.beliefs.get(seq)
        return bel is not None and (not self.strategy.reads_arms or all(
            s < 0 or self.commands[a].get(s) is not None for a, s in self.arm_seqs(bel).items()))

    def run(self, seq):
        bel = self.beliefs.pop(seq)
        self.beliefs.advance(seq + 1)
        if self.strategy.reads_arms:
            for a, s in self.arm_seqs(bel).items():
                if s >= 0:
                    self.arm_state[a] = self.commands[a].get(s)
                    self.commands[a].advance(s)       # later frames read this command or a newer one
        self.decide(bel)

    def decide(self, bel):
        landmarks = {b["id"]: b["particles"] for b in bel["landmarks"]}
        kinds = {b["id"]: b["kind"] for b in bel["landmarks"]}
        last_seen = {b["id"]: b["last_seen"] for b in bel["landmarks"]}
        inp = GazeInput(landmarks, kinds, dict(self.arm_state), bel["t"], last_seen)
        choice = self.strategy.choose(inp)
        target = list(fixation_point(self.robot, choice, inp))
        self.send(keys.gaze_command(self.trial), "gaze_command", seq=bel["seq"], target=target,
                  landmark=choice.landmark, strategy=self.config.strategy, decision=choice.decision(),
                  **({"search": True} if getattr(choice, "search", False) else {}))
