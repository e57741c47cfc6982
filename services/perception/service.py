"""Perception service: turns each camera frame into observations (Sec. 3.4.1).

reads:  sim/frame (seq n); with range_mode "belief" also memory/beliefs (seq n-1: the belief
        means give the range estimate). The default range, the support plane, needs no belief,
        so perception then receives no belief traffic at all.
writes: perception/observations (seq n)
"""
from __future__ import annotations

import numpy as np

from protocol import keys
from services.perception.triangulation import PerceptionParams, perceive
from services.runtime.service import SeqBuffer, Service


class PerceptionService(Service):
    name = "perception"

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.params = PerceptionParams(noise_factor=self.config.noise, range_mode=self.config.range_mode)
        self.reads_beliefs = self.params.range_mode == "belief"
        self.frames = SeqBuffer(keep=64)
        self.beliefs = SeqBuffer(keep=8)
        self.seen: set[str] = set()             # landmarks observed before: the others are `new`

    def inputs(self):
        d = {keys.sim_frame(self.trial): ("frame", self.on_frame)}
        if self.reads_beliefs:
            d[keys.beliefs(self.trial, keys.any_tag())] = ("beliefs", self.on_beliefs)
        return d

    def on_frame(self, msg):
        self.frames.put(msg)
        self.expect(msg["seq"])

    def on_beliefs(self, msg):
        self.beliefs.put(msg)
        self.catch_up()

    def prior(self, seq: int):
        if not self.reads_beliefs or seq == 0:
            return {"landmarks": []}
        return self.beliefs.get(seq - 1)

    def ready(self, seq):
        return self.frames.get(seq) is not None and self.prior(seq) is not None

    def run(self, seq):
        frame, prior = self.frames.pop(seq), self.prior(seq)
        means = {b["id"]: b["particles"].mean(axis=0) for b in prior["landmarks"]}
        dets = [(d["landmark"], d["kind"], d["u"], d["v"]) for d in frame["detections"]]
        obs = perceive(self.robot, self.params, frame["pan"], frame["tilt"], np.asarray(frame["fixation"]),
                       dets, means, self.rng, fov=tuple(frame["fov"]), known=self.seen)
        self.seen.update(o.landmark for o in obs)
        self.send(keys.observations(self.trial), "observations", seq=seq, t=frame["t"],
                  fixation=list(frame["fixation"]), observations=[
                      {"landmark": o.landmark, "kind": o.kind, "omega": [float(v) for v in o.omega],
                       "geometry": [float(v) for v in o.geometry], "new": bool(o.new)} for o in obs])
