"""The scripted player of the conformance suite: it plays the services' side of the protocol
against a driver (docs/robot-driver.md; PROTOCOL.md is the rule book) and keeps everything it
hears, which is the recording orchestrator/conformance/checks.py judges.

`Player` stands in for perception, memory, both arms and the gaze: it answers every event the
way the time rules ask (an `arm_command` for each arm in `acting`, a `gaze_command` after each
frame), with a scripted pick & place that finds objects in the frames' detections. Once in the
trial it also sends six bad commands (a stale seq, a future seq, an unknown action, a payload
that is not msgpack, a repeat of a good answer, a command for an arm that is not acting), which
the driver must reject, count and report, and go on.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from protocol import keys
from protocol.codec import DecodeError, decode, encode, validate
from protocol.config import TrialConfig
from protocol.messages import ARMS, InvalidMessage, make
from robots.camera import pixel_rays
from robots.description import Robot

DECOY = "conformance-decoy"       # the landmark of every bad command: a driver that acts on one logs it
BAD_COMMANDS = ("stale seq", "future seq", "unknown action", "not msgpack", "repeated answer", "arm not acting")


@dataclass
class _Arm:
    position: str = "outsideTable"
    held: str | None = None
    at: str | None = None                  # the object the hand is over
    last: dict | None = None               # the last result
    pending: dict | None = None            # the action under way: seq, action, landmark, t


@dataclass
class Player:
    """The services' side of one trial; see the module docstring."""
    bus: object
    trial: str
    config: TrialConfig
    robot: Robot
    events: list = field(default_factory=list)          # (key, event) in arrival order
    invalid: list = field(default_factory=list)         # why an event failed its schema
    log_batches: list = field(default_factory=list)     # records lists, in arrival order
    summary: dict | None = None
    summary_after_logs: int = -1                        # how many log batches had come with the summary
    errors: list = field(default_factory=list)
    gaze_sent: list = field(default_factory=list)       # (seq, target) of each gaze command
    arm_sent: dict = field(default_factory=lambda: {a: [] for a in ARMS})   # arm -> commands sent
    results: list = field(default_factory=list)         # (arm, command, result, event t)
    bad_at: int | None = None                           # the event the bad commands went with
    bad_sent: list = field(default_factory=list)        # which of BAD_COMMANDS went
    known: dict = field(default_factory=dict)           # object id -> estimated xy
    gone: set = field(default_factory=set)              # placed or fallen
    handles: list = field(default_factory=list)
    mute_from: int | None = None                        # answer nothing from this event on (the timeout phase)
    muted_at: float | None = None                       # wall time (monotonic) the first unanswered event came
    summary_at: float | None = None

    def __post_init__(self):
        self.arms = {a: _Arm() for a in ARMS}
        hx, hy = self.robot.head.home_fixation
        self.gaze_sent.append((-1, [hx, hy, self.robot.landmark_height("object")]))   # the home fixation
        t = self.trial
        self.handles = [self.bus.subscribe(keys.sim_event(t, keys.any_tag()), self.on_event),
                        self.bus.subscribe(keys.sim_log(t), self._on("log", self.on_log)),
                        self.bus.subscribe(keys.sim_summary(t), self._on("summary", self.on_summary)),
                        self.bus.subscribe(keys.errors(t, "sim"), self._on("error", self.errors.append))]

    def _on(self, typ, fn):
        def cb(key, payload):
            try:
                fn(validate(decode(payload), typ))
            except (DecodeError, InvalidMessage) as e:
                self.invalid.append(f"{key}: {e}")
        return cb

    @property
    def finished(self) -> bool:
        return self.summary is not None or any(e["fatal"] for e in self.errors)

    def detach(self):
        for h in self.handles:
            self.bus.unsubscribe(h)

    # -- hearing --------------------------------------------------------------------------
    def on_log(self, m):
        self.log_batches.append(m["records"])

    def on_summary(self, m):
        self.summary = m["summary"]
        self.summary_at = time.monotonic()
        self.summary_after_logs = len(self.log_batches)

    def on_event(self, key, payload):
        try:
            ev = validate(decode(payload), "event")
        except (DecodeError, InvalidMessage) as e:
            self.invalid.append(f"{key}: {e}")
            return
        self.events.append((key, ev))
        if self.mute_from is not None and ev["seq"] >= self.mute_from:
            self.muted_at = self.muted_at or time.monotonic()
            return
        for w in ev["world"]:
            self.gone.add(w["landmark"])
            self.known.pop(w["landmark"], None)
        for r in ev["arm_results"]:
            self._result(r, ev)
        if ev["camera"] is not None:
            self._see(ev["camera"])
        bad = self.bad_at is None and ev["seq"] >= 3 and len(ev["acting"]) >= 1
        if bad:
            self.bad_at = ev["seq"]
            self._bad_before(ev)
        for i, arm in enumerate(ev["acting"]):
            msg = self._arm_command(arm, ev)
            self.bus.publish(keys.arm_command(self.trial, arm), encode(msg))
            if bad and i == 0:
                self.bus.publish(keys.arm_command(self.trial, arm), encode(msg))       # repeated answer
                self.bad_sent.append("repeated answer")
        if ev["frame"]:
            self.bus.publish(keys.gaze_command(self.trial), encode(self._gaze_command(ev)))

    def _result(self, r, ev):
        a = self.arms[r["arm"]]
        self.results.append((r["arm"], a.pending, r, ev["t"]))
        a.pending = None
        a.position, a.last = r["arm_position"], r
        if r["action"] == "graspObject" and r["outcome"] == "success":
            a.held = r["landmark"]
            self.known.pop(r["landmark"], None)
        if r["action"] == "releaseObject" and r["outcome"] == "success":
            a.held = None
        if r["action"] == "moveToObject":
            a.at = r["landmark"] if r["outcome"] == "success" else None

    def _see(self, cam):
        """Where each detected object is: its pixel's ray met with the objects' centre height."""
        objs = [d for d in cam["detections"] if d["kind"] == "object" and d["landmark"] not in self.gone]
        if not objs:
            return
        head = np.asarray(self.robot.head.position, float)
        uv = np.array([[d["u"], d["v"]] for d in objs])
        rays = pixel_rays(head, cam["pan"], cam["tilt"], uv, self.robot.camera.width, self.robot.camera.height,
                          tuple(cam["fov"]))
        z = self.robot.landmark_height("object")
        for d, ray in zip(objs, rays):
            if ray[2] < -1e-9 and d["landmark"] not in {a.held for a in self.arms.values()}:
                s = (z - head[2]) / ray[2]
                self.known[d["landmark"]] = [float(head[0] + s * ray[0]), float(head[1] + s * ray[1])]

    # -- answering ------------------------------------------------------------------------
    def _arm_command(self, arm: str, ev: dict) -> dict:
        """The scripted pick & place: reach the nearest object seen in reach, grasp it, take it
        to the arm's container, let go; move to the table or wait when there is nothing to do."""
        a, side = self.arms[arm], self.robot.arms[arm]
        action, landmark, target = "noAction", None, None
        last = a.last or {}
        if a.held is not None:
            if a.position == "onContainer":
                action = "releaseObject"
            else:
                action, landmark = "moveToContainer", side.container
                target = [float(v) for v in getattr(self.robot.containers, arm)]
        elif a.position == "onObject" and a.at in self.known and not (
                last.get("action") == "graspObject" and last.get("outcome") == "failure"):
            action, landmark = "graspObject", a.at
        else:
            others = {o.at for o in self.arms.values() if o is not a} | {o.held for o in self.arms.values()}
            mine = [(math.dist(xy, side.home[:2]), oid, xy) for oid, xy in self.known.items()
                    if side.reaches(xy) and oid not in others]
            if mine:
                _, landmark, xy = min(mine)
                action, target = "moveToObject", list(xy)
                a.at = landmark
            elif a.position != "onTable":
                action = "moveToTable"
        cmd = make("arm_command", seq=ev["seq"], arm=arm, action=action, landmark=landmark, target=target,
                   state={"armPosition": a.position, "handStatus": "grasping" if a.held else "empty",
                          "tableStatus": "objectsOnTable" if self.known else "empty"},
                   values={})
        self.arm_sent[arm].append(cmd)
        a.pending = None if action == "noAction" else {"seq": ev["seq"], "action": action, "landmark": landmark,
                                                       "t": ev["t"]}
        return cmd

    def _gaze_command(self, ev: dict) -> dict:
        """Round robin over what there is to look at: each known object, each container, home."""
        z = {"object": self.robot.landmark_height("object"), "container": self.robot.landmark_height("container")}
        cands = [(oid, [*xy, z["object"]]) for oid, xy in sorted(self.known.items())]
        for arm in ARMS:
            cands.append((self.robot.arms[arm].container, [*getattr(self.robot.containers, arm), z["container"]]))
        hx, hy = self.robot.head.home_fixation
        cands.append((None, [hx, hy, z["object"]]))
        landmark, target = cands[len(self.gaze_sent) % len(cands)]
        target = [float(v) for v in target]
        self.gaze_sent.append((ev["seq"], target))
        return make("gaze_command", seq=ev["seq"], target=target, landmark=landmark, strategy="conformance")

    def _bad_before(self, ev: dict):
        """The bad commands of BAD_COMMANDS (the repeat goes after the good answer, in on_event)."""
        n, arm = ev["seq"], ev["acting"][0]
        other = next(x for x in ARMS if x != arm)
        good = make("arm_command", seq=n, arm=arm, action="moveToObject", landmark=DECOY, target=[0.4, 0.0],
                    state={"armPosition": "onTable", "handStatus": "empty", "tableStatus": "empty"}, values={})
        key = keys.arm_command(self.trial, arm)
        self.bus.publish(key, encode({**good, "seq": n - 1}))                     # stale seq
        self.bus.publish(key, encode({**good, "seq": n + 1000}))                  # future seq
        self.bus.publish(key, encode({**good, "action": "flyToTheMoon"}))         # unknown action
        self.bus.publish(key, b"\xc1 this is not msgpack")                        # malformed payload
        self.bad_sent += ["stale seq", "future seq", "unknown action", "not msgpack"]
        if other not in ev["acting"]:       # both acting: there is no arm to send it for
            self.bus.publish(keys.arm_command(self.trial, other), encode({**good, "arm": other}))   # not acting
            self.bad_sent.append("arm not acting")
