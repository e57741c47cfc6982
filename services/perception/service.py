"""Perception service: turns each camera frame into observations (Sec. 3.4.1).

reads:  sim/event of the events that end a fixation (seq n, with the camera frame: detections, or
        a picture in which services/perception/detect.py finds the landmarks); with
        range_mode "belief" also memory/beliefs (seq n-1: the belief means give the range
        estimate). The default range, the support plane, needs no belief, so perception then
        receives no belief traffic at all.
writes: perception/observations (seq n, carrying event n on to memory: memory reads a frame
        event from here, so it wakes once for it)
"""
from __future__ import annotations

import numpy as np

from protocol import keys
from protocol.messages import EVENT_FIELDS
from services.memory import particle_filter as pf
from services.perception import detect
from services.perception.triangulation import PerceptionParams, perceive
from services.runtime.service import SeqBuffer, Service


class PerceptionService(Service):
    name = "perception"

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.params = PerceptionParams.of(self.robot, self.config.noise, self.config.range_mode)
        self.reads_beliefs = self.params.range_mode == "belief"
        self.frames = SeqBuffer(keep=64)
        self.beliefs = SeqBuffer(keep=64)
        self.seen: set[str] = set()             # landmarks observed before: the others are `new`

    def inputs(self):
        d = {keys.sim_event(self.trial, keys.frame_tags()): ("event", self.on_frame)}
        if self.reads_beliefs:
            d[keys.beliefs(self.trial, keys.any_tag())] = ("beliefs", self.on_beliefs)
        return d

    def on_frame(self, msg):
        if msg["frame"] and msg.get("camera") is not None:
            why = self.frames.put(msg)
            if why:
                self.reject(f"event {why}")
                return
            self.expect(msg["seq"])
        else:
            self.reject(f"event {msg['seq']} under a frame tag carries no camera frame")

    def on_beliefs(self, msg):
        why = self.beliefs.put(msg)
        if why:
            self.reject(f"beliefs {why}")
            return
        self.catch_up()

    def prior(self, seq: int):
        if not self.reads_beliefs or seq == 0:
            return {"landmarks": []}
        return self.beliefs.get(seq - 1)

    def ready(self, seq):
        return self.frames.get(seq) is not None and self.prior(seq) is not None

    def run(self, seq):
        ev, prior = self.frames.pop(seq), self.prior(seq)
        self.frames.advance(seq + 1)
        self.beliefs.advance(seq)            # the next frame (> seq) reads beliefs >= seq
        frame = ev["camera"]
        means = {b["id"]: pf.mean(b["particles"]) for b in prior["landmarks"]}
        dets = self.detections(frame)
        obs = perceive(self.robot, self.params, frame["pan"], frame["tilt"], np.asarray(frame["fixation"]),
                       dets, means, self.rng, fov=tuple(frame["fov"]), known=self.seen)
        self.seen.update(o.landmark for o in obs)
        event = {k: ev[k] for k in EVENT_FIELDS if k in ev}      # the event without its camera frame
        self.send(keys.observations(self.trial), "observations", seq=seq, t=ev["t"], event=event,
                  fixation=list(frame["fixation"]), observations=[
                      {"landmark": o.landmark, "kind": o.kind, "omega": [float(v) for v in o.omega],
                       "geometry": [float(v) for v in o.geometry], "new": bool(o.new)} for o in obs])

    def detections(self, frame: dict) -> list[tuple[str, str, float, float]]:
        """(landmark, kind, u, v) of the landmarks in a frame: a detection frame's own, or those
        OpenCV finds in an image frame's picture (services/perception/detect.py). A picture that
        cannot be decoded is counted as rejected and sees nothing, so the trial goes on."""
        if frame.get("image") is None:
            return [(d["landmark"], d["kind"], d["u"], d["v"]) for d in frame.get("detections") or ()]
        if frame.get("legend") is None:
            self.reject("image frame without a legend: no landmark can be named")
            return []
        try:
            rgb = detect.decode(frame["image"])
        except detect.ImageError as e:
            self.reject(f"image frame: {e}")
            return []
        return [(b.landmark, b.kind, b.u, b.v) for b in detect.detect(
            self.robot, rgb, frame.get("legend") or [], frame["pan"], frame["tilt"], tuple(frame["fov"]))]
