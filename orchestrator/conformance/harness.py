"""The conformance suite: plays the services' side of the protocol against a driver and checks
what it does (`gazelab conformance`, docs/robot-driver.md; PROTOCOL.md is the rule book).

`Player` stands in for perception, memory, both arms and the gaze: it answers every event the
way the time rules ask (an `arm_command` for each arm in `acting`, a `gaze_command` after each
frame), with a scripted pick & place that finds objects in the frames' detections. Once in the
trial it also sends six bad commands (a stale seq, a future seq, an unknown action, a payload
that is not msgpack, a repeat of a good answer, a command for an arm that is not acting), which
the driver must reject, count and report, and go on. Everything it hears is kept; `checks()`
then judges it: seq order, the time rules (sim time monotonic, each fixation costs decision +
saccade, action durations from the description's Gaussians, results at the right time), the
frames (one per fixation, aimed where commanded, containers where the camera model puts them),
the world events, the summary and the log.

`run_local` plays against a driver built in this process on a LocalBus; `run_zenoh` starts a
router and a driver process (`gazelab serve sim`, or any command that joins the router) and
plays over Zenoh. Each returns the list of `Check`s; nothing here prints.
"""
from __future__ import annotations

import math
import os
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field, replace

import numpy as np

from orchestrator.run.cluster import free_port
from orchestrator.run.security import client_auth, make_secrets
from orchestrator.run.services import build
from protocol import keys
from protocol.codec import DecodeError, decode, encode, validate
from protocol.config import TrialConfig
from protocol.messages import ARMS, InvalidMessage, make
from robots.camera import look_at, pixel_rays, project
from robots.description import Robot, robot_named
from services.runtime.bus import LocalBus, ZenohBus, zenoh_config

EPS = 1e-6              # s: sim-time equalities
ANGLE_TOL = 0.5         # degrees: the head's odometry vs. the commanded fixation
PIXEL_TOL = 2.0         # px: a container's detection vs. the camera model
SD_LIMIT = 6.0          # an action duration more than this many sd from its mean is not from its Gaussian
DECOY = "conformance-decoy"       # the landmark of every bad command: a driver that acts on one logs it
BAD_COMMANDS = ("stale seq", "future seq", "unknown action", "not msgpack", "repeated answer", "arm not acting")


@dataclass
class Check:
    name: str
    ok: bool
    reason: str = ""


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
                        self.bus.subscribe(keys.errors(t), self._on("error", self.errors.append))]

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

    # -- judging --------------------------------------------------------------------------
    def checks(self, clock: str = "sim") -> list[Check]:
        out: list[Check] = []

        def check(name, bad: list[str], none_ok: str = ""):
            out.append(Check(name, not bad, "; ".join(bad[:3]) + (f" (and {len(bad) - 3} more)" if len(bad) > 3 else "")
                             or none_ok))

        evs = [e for _, e in self.events]
        r, cost = self.robot, self.robot.fixation_cost
        check("every event and message matches its schema", self.invalid)
        if not evs:
            out.append(Check("the driver publishes events", False, "no event came after the start command"))
            return out
        first = evs[0]
        check("the first event starts the trial", [] if (first["seq"], first["kind"], first["frame"], sorted(first["acting"]),
                                                          first["t"]) == (0, "start", True, list(ARMS), 0.0)
              else [f"event 0 must be kind start, frame, acting both arms, t 0; got seq {first['seq']} kind "
                    f"{first['kind']} frame {first['frame']} acting {first['acting']} t {first['t']}"])
        check("events come once each, in seq order",
              [f"event {i} came as seq {e['seq']}" for i, e in enumerate(evs) if e["seq"] != i][:1])
        check("sim time never goes back, and stays within the trial's duration",
              [f"event {b['seq']} at t {b['t']} after event {a['seq']} at t {a['t']}" for a, b in zip(evs, evs[1:])
               if b["t"] < a["t"] - EPS] + [f"event {e['seq']} at t {e['t']} > duration {self.config.duration_s}"
                                             for e in evs if e["t"] > self.config.duration_s + EPS])
        tags = []
        for key, e in self.events:
            want = keys.sim_event(self.trial, keys.event_tag(e["frame"], e["acting"]))
            if key != want:
                tags.append(f"event {e['seq']} on {key}, its content says {want}")
            kind = "start" if e["seq"] == 0 else ("frame" if e["frame"] else "arm")
            if e["kind"] != kind:
                tags.append(f"event {e['seq']} is kind {e['kind']}, expected {kind}")
            if (e["camera"] is not None) != e["frame"]:
                tags.append(f"event {e['seq']}: frame is {e['frame']} but camera is {'present' if e['camera'] else 'absent'}")
            if e.get("truth") is not None and self.config.strategy != "oracle":
                tags.append(f"event {e['seq']} carries truth outside an oracle trial")
        check("each event's key tag, kind and camera agree with its content", tags)
        out += self._frame_checks(evs, clock)
        out += self._arm_checks(evs, clock)
        out += self._bad_checks(evs)
        out += self._world_checks(evs)
        out += self._end_checks(evs, clock)
        return out

    def _frame_checks(self, evs, clock) -> list[Check]:
        r, cost, out = self.robot, self.robot.fixation_cost, []
        frames = [e for e in evs if e["frame"]]
        bad_t = []
        # Sec. 5.3: on the sim clock a fixation costs decision + saccade exactly; on the wall clock
        # the decision takes what the gaze really takes, and the saccade at least its time
        least = cost if clock == "sim" else r.saccade
        for a, b in zip(frames, frames[1:]):
            dt = b["t"] - a["t"]
            if dt < least - EPS or (clock == "sim" and dt > cost + EPS):
                bad_t.append(f"frames {a['seq']} and {b['seq']} are {dt:.6f} s apart")
        name = (f"a fixation costs decision + saccade ({r.decision:g} + {r.saccade:g} s)" if clock == "sim" else
                f"a fixation takes the gaze's decision and at least the saccade ({r.saccade:g} s)")
        out.append(Check(name, not bad_t, "; ".join(bad_t[:3])))
        aim, head, cam = [], np.asarray(r.head.position, float), r.camera
        for (seq, target), e in zip(self.gaze_sent, frames):
            c = e["camera"]
            if c is None:
                continue
            if not np.allclose(c["fixation"], target, atol=1e-9):
                aim.append(f"frame {e['seq']} says fixation {c['fixation']}, the command (seq {seq}) said {target}")
            pan, tilt = look_at(head, np.asarray(target))
            pan, tilt = float(np.clip(pan, *r.head.pan_limits)), float(np.clip(tilt, *r.head.tilt_limits))
            if abs(c["pan"] - pan) > ANGLE_TOL or abs(c["tilt"] - tilt) > ANGLE_TOL:
                aim.append(f"frame {e['seq']}: head at pan {c['pan']:.2f} tilt {c['tilt']:.2f}, the target asks "
                           f"{pan:.2f} {tilt:.2f} (tolerance {ANGLE_TOL} degrees)")
            if list(c["fov"]) != list(self.config.fov):
                aim.append(f"frame {e['seq']}: fov {c['fov']}, the trial's is {list(self.config.fov)}")
        out.append(Check("every fixation ends with a frame, aimed where the gaze commanded",
                         not aim and len(frames) >= min(2, len(self.gaze_sent)), "; ".join(aim[:3])))
        dets, gone = [], set()
        for e in evs:
            c = e["camera"]
            if c is None:
                gone |= {w["landmark"] for w in e["world"]}
                continue
            ids = [d["landmark"] for d in c["detections"]]
            if len(set(ids)) != len(ids):
                dets.append(f"frame {e['seq']} detects a landmark twice")
            for d in c["detections"]:
                if not (0 <= d["u"] < cam.width and 0 <= d["v"] < cam.height):
                    dets.append(f"frame {e['seq']}: {d['landmark']} at ({d['u']:.1f}, {d['v']:.1f}) is outside the image")
                if d["landmark"] in gone:
                    dets.append(f"frame {e['seq']} detects {d['landmark']}, placed or fallen before")
            by_id = {d["landmark"]: d for d in c["detections"]}
            for arm in ARMS:
                cid = r.arms[arm].container
                p = np.array([[*getattr(r.containers, arm), r.landmark_height("container")]])
                uv, vis = project(head, c["pan"], c["tilt"], p, cam.width, cam.height, tuple(c["fov"]))
                u, v = uv[0]
                inside = vis[0] and PIXEL_TOL <= u < cam.width - PIXEL_TOL and PIXEL_TOL <= v < cam.height - PIXEL_TOL
                if inside and cid not in by_id:
                    dets.append(f"frame {e['seq']}: {cid} is in view at ({u:.0f}, {v:.0f}) but not detected")
                if cid in by_id and vis[0] and math.hypot(by_id[cid]["u"] - u, by_id[cid]["v"] - v) > PIXEL_TOL:
                    dets.append(f"frame {e['seq']}: {cid} detected at ({by_id[cid]['u']:.1f}, {by_id[cid]['v']:.1f}), "
                                f"the camera model puts it at ({u:.1f}, {v:.1f})")
            gone |= {w["landmark"] for w in e["world"]}
        out.append(Check(f"detections are in the image, once each, containers within {PIXEL_TOL:g} px of the camera model",
                         not dets, "; ".join(dets[:3])))
        return out

    def _arm_checks(self, evs, clock) -> list[Check]:
        r, out = self.robot, []
        acting, busy = [], {a: None for a in ARMS}
        for e in evs:
            ended = {x["arm"] for x in e["arm_results"]}
            for arm in ARMS:
                if busy[arm] is not None and arm not in ended and arm in e["acting"]:
                    acting.append(f"event {e['seq']} names {arm} in acting while its action of seq {busy[arm]} is under way")
                if arm in ended and arm not in e["acting"]:
                    acting.append(f"event {e['seq']} carries {arm}'s result but does not name it in acting")
                if arm in ended and busy[arm] is None:
                    acting.append(f"event {e['seq']} carries a result for {arm}, which had no action under way")
                if arm in ended:
                    busy[arm] = None
            for arm in e["acting"]:
                sent = next((c for c in self.arm_sent[arm] if c["seq"] == e["seq"]), None)
                busy[arm] = None if sent is None or sent["action"] == "noAction" else e["seq"]
            if e["frame"]:
                for arm in ARMS:
                    if busy[arm] is None and arm not in e["acting"]:
                        acting.append(f"frame {e['seq']} leaves the idle {arm} arm out of acting")
        out.append(Check("acting names exactly the arms whose action ended, and idle arms at each frame",
                         not acting, "; ".join(acting[:3])))
        cmds = []
        last = {a: -1 for a in ARMS}
        for e in evs:
            if e["commands"] != last:
                cmds.append(f"event {e['seq']} says commands {e['commands']}, the last answered were {last}")
            for arm in e["acting"]:
                last = {**last, arm: e["seq"]}
        out.append(Check("event.commands names the last command applied for each arm", not cmds, "; ".join(cmds[:3])))
        # durations: the driver's log says what it drew; the events must agree
        logged = {a: [rec["data"] for rec in self.records() if rec["kind"] == "action" and rec["source"] == a] for a in ARMS}
        dur, timing = [], []
        for arm in ARMS:
            started = [c for c in self.arm_sent[arm] if c["action"] != "noAction" and c["seq"] in
                       {e["seq"] for e in evs}]
            started = started[:len(logged[arm])] if self.summary is None else started
            if len(started) != len(logged[arm]):
                dur.append(f"{arm}: {len(started)} actions commanded, {len(logged[arm])} logged")
                continue
            t_of = {e["seq"]: e["t"] for e in evs}
            by_seq = {c["seq"]: (res, t) for a, c, res, t in self.results if a == arm and c is not None}
            for c, d in zip(started, logged[arm]):
                if (d.get("action"), d.get("landmark")) != (c["action"], c["landmark"]):
                    dur.append(f"{arm} seq {c['seq']}: logged {d.get('action')} {d.get('landmark')}, commanded "
                               f"{c['action']} {c['landmark']}")
                    continue
                k, (mean, sd) = float(d.get("duration", -1)), r.actions[c["action"]]
                if k < r.min_duration - EPS or (k > r.min_duration + EPS and abs(k - mean) > SD_LIMIT * sd + EPS):
                    dur.append(f"{arm} {c['action']} lasted {k:.3f} s, not from N({mean}, {sd}^2) clipped at {r.min_duration}")
                end, t0 = by_seq.get(c["seq"]), t_of[c["seq"]]
                late = r.fixation_cost if self.config.arm_decisions == "after_fixation" else 0.0
                if end is None:
                    # it must have ended too late for an event of the trial to carry its result
                    if clock == "sim" and self.summary is not None and t0 + k + late < evs[-1]["t"] - EPS:
                        timing.append(f"{arm} {c['action']} of seq {c['seq']} ended at {t0 + k:.3f} s "
                                      f"but no event carried its result")
                    continue
                res, t_end = end
                if clock == "wall":
                    late = math.inf
                if res["action"] != c["action"] or res.get("landmark") != c["landmark"]:
                    timing.append(f"{arm}: the result of seq {c['seq']} is for {res['action']} {res.get('landmark')}")
                if not (t0 + k - EPS <= t_end <= t0 + k + late + EPS):
                    timing.append(f"{arm} {c['action']} started at {t0:.3f} s for {k:.3f} s, its result came at {t_end:.3f} s")
        out.append(Check("action durations are drawn from the description's Gaussians (Sec. 3.1)", not dur, "; ".join(dur[:3])))
        when = ("at its end" if self.config.arm_decisions == "on_action_end"
                else "with the first frame after its end")
        out.append(Check(f"each action's result comes once, {when}", not timing, "; ".join(timing[:3])))
        return out

    def _bad_checks(self, evs) -> list[Check]:
        if self.bad_at is None:
            return [Check("bad commands are rejected, counted and reported, and the trial goes on", False,
                          "no event with an acting arm came after seq 3 to send them with")]
        sim_errors = [e for e in self.errors if e["service"] == "sim"]
        bad = []
        count = max((e["count"] for e in sim_errors), default=0)
        n_bad = len(self.bad_sent)
        if count != n_bad:
            bad.append(f"the driver counted {count} rejected messages, {n_bad} were bad ({', '.join(self.bad_sent)})")
        if len([e for e in sim_errors if not e["fatal"]]) != n_bad:
            bad.append(f"{len([e for e in sim_errors if not e['fatal']])} non-fatal error reports, expected one per bad command")
        if any(e["fatal"] for e in sim_errors):
            bad.append("a bad command failed the trial: " + next(e["error"] for e in sim_errors if e["fatal"]))
        acted = [r for r in self.records() if r["kind"] == "action" and r["data"].get("landmark") == DECOY]
        if acted:
            bad.append(f"the driver acted on a bad command: it started {acted[0]['data'].get('action')} for "
                       f"{acted[0]['source']} at t {acted[0]['t']}")
        nxt = next((e for e in evs if e["seq"] == self.bad_at + 1), None)
        if nxt is None:
            ended = self.summary is not None and self.summary.get("status") == "completed"
            bad.append(f"no event came after seq {self.bad_at}, where the bad commands were sent"
                       + (" (the trial ended there: give it a longer --duration)" if ended else ""))
        else:
            arm = evs[self.bad_at]["acting"][0]
            if nxt["commands"][arm] != self.bad_at:
                bad.append(f"after the bad commands the driver applied {arm}'s command of seq {nxt['commands'][arm]}, "
                           f"not the good one of seq {self.bad_at}")
        return [Check("bad commands are rejected, counted and reported, and the trial goes on", not bad, "; ".join(bad))]

    def _world_checks(self, evs) -> list[Check]:
        bad, seen = [], set()
        for a, b in zip(evs, evs[1:]):
            for w in b["world"]:
                if not a["t"] - EPS <= w["t"] <= b["t"] + EPS:
                    bad.append(f"event {b['seq']} (t {b['t']}) reports {w['kind']} {w['landmark']} at t {w['t']}, "
                               f"not since event {a['seq']} (t {a['t']})")
                if w["landmark"] in seen:
                    bad.append(f"{w['landmark']} reported {w['kind']} twice")
                seen.add(w["landmark"])
                if w["kind"] == "placed" and w.get("container") not in {x.container for x in self.robot.arms.values()}:
                    bad.append(f"{w['landmark']} placed in {w.get('container')!r}, not a container")
        out = [Check("world events are reported once, with the first event after they happen", not bad, "; ".join(bad[:3]))]
        placed = sum(w["kind"] == "placed" for e in evs for w in e["world"])
        out.append(Check("a scripted pick & place places an object in a container", placed > 0,
                         f"{placed} placed" if placed else f"nothing was placed in the trial's {evs[-1]['t']:.0f} s "
                         "(one pick & place takes about 10 to 20 s)"))
        return out

    def records(self) -> list[dict]:
        return [rec for batch in self.log_batches for rec in batch]

    def _end_checks(self, evs, clock) -> list[Check]:
        out, s = [], self.summary
        if s is None:
            fatal = [e for e in self.errors if e["fatal"]]
            why = f"a fatal error: {fatal[0]['service']}: {fatal[0]['error']}" if fatal else \
                f"no summary; the last event was seq {evs[-1]['seq']}"
            return [Check("the trial ends with a summary", False, why)]
        bad = []
        if s.get("status") != "completed":
            bad.append(f"status {s.get('status')}: {s.get('error')}")
        want = {"events": len(evs), "fixations": sum(e["frame"] for e in evs),
                "actions": {a: sum(c["action"] != "noAction" for c in self.arm_sent[a]) for a in ARMS},
                }
        for k, v in want.items():
            if k in s and s[k] != v:
                bad.append(f"summary {k} {s[k]}, the events say {v}")
        # an object may come to rest after the last event: the log has every placement
        told_placed = sum(w["kind"] == "placed" for e in evs for w in e["world"])
        logged_placed = sum(r["kind"] == "placed" for r in self.records())
        if "objects_placed" in s and not told_placed <= s["objects_placed"] == logged_placed:
            bad.append(f"summary objects_placed {s.get('objects_placed')}, the events carried {told_placed}, "
                       f"the log has {logged_placed}")
        told = {a: sum(res["outcome"] == "failure" for x, _, res, _ in self.results if x == a) for a in ARMS}
        for a in ARMS:      # an action may fail after the last event that could carry its result
            if isinstance(s.get("failures"), dict) and not told[a] <= s["failures"].get(a, -1) <= want["actions"][a]:
                bad.append(f"summary failures {s['failures']}, the events carried {told}")
        t = s.get("sim_time_s")
        if clock == "sim" and (t is None or abs(t - self.config.duration_s) > EPS):
            bad.append(f"sim_time_s {t}, the trial's duration is {self.config.duration_s}")
        out.append(Check("the trial ends with a summary that agrees with its events", not bad, "; ".join(bad[:3])))
        recs, bad = self.records(), []
        if [r["seq"] for r in recs] != list(range(len(recs))):
            bad.append("log record numbers are not 0, 1, 2, ... in order")
        if self.summary_after_logs != len(self.log_batches):
            bad.append(f"{len(self.log_batches) - self.summary_after_logs} log batch(es) came after the summary")
        if not recs or (recs[-1]["source"], recs[-1]["kind"]) != ("trial", "end"):
            bad.append("the log does not end with the trial's end record")
        fix = [r["data"] for r in recs if r["kind"] == "fixation"]
        if len(fix) != want["fixations"]:
            bad.append(f"{len(fix)} fixation records for {want['fixations']} frames")
        elif any(not np.allclose(f.get("target"), tgt) for f, (_, tgt) in zip(fix, self.gaze_sent)):
            bad.append("the logged fixation targets are not the commanded ones")
        out.append(Check("the log: every record once, in order, fixations as commanded, all before the summary",
                         not bad, "; ".join(bad[:3])))
        return out

    def timeout_checks(self) -> list[Check]:
        """The timeout phase: the player stopped answering at event `mute_from`."""
        limit = self.config.response_timeout_s
        name = f"a driver that gets no answer fails the trial after response_timeout_s ({limit:g} s)"
        if self.muted_at is None:
            return [Check(name, False, f"the trial never reached event {self.mute_from}")]
        fatal = [e for e in self.errors if e["fatal"]]
        if self.summary is None and not fatal:
            return [Check(name, False, f"no summary and no fatal error within {limit + TIMEOUT_SLACK_S:g} s of event "
                                       f"{self.mute_from}, the first left unanswered")]
        if self.summary is not None and self.summary.get("status") != "failed":
            return [Check(name, False, f"the trial ended with status {self.summary.get('status')!r}, not failed")]
        waited = (self.summary_at or time.monotonic()) - self.muted_at
        if waited < limit - 0.05:
            return [Check(name, False, f"it failed the trial after {waited:.2f} s, before the {limit:g} s allowed")]
        why = self.summary["error"] if self.summary is not None else fatal[0]["error"]
        return [Check(name, True, f"after {waited:.1f} s: {why}")]


TIMEOUT_SLACK_S = 5.0   # wall seconds past response_timeout_s a driver may take to notice


# -- running it ----------------------------------------------------------------------------

TIMEOUT_PHASE = "timeout"
MUTE_FROM = 2


def phases(config: TrialConfig) -> list[tuple[str, TrialConfig]]:
    """The trials the suite plays: the default arm timing (results with the next frame), the
    other (an arm event at each action's end), which a driver must both serve, and a trial whose
    answers stop at event MUTE_FROM, which the driver must fail within its response timeout."""
    return [(m, replace(config, arm_decisions=m)) for m in ("after_fixation", "on_action_end")] + [
        (TIMEOUT_PHASE, replace(config, response_timeout_s=min(config.response_timeout_s, 2.0)))]


def _judge(label: str, player: Player, cfg: TrialConfig) -> list[Check]:
    checks = player.timeout_checks() if label == TIMEOUT_PHASE else player.checks(_clock(cfg))
    return [replace(c, name=f"[{label}] {c.name}") for c in checks]


def _clock(config) -> str:
    return config.clock


def run_local(config: TrialConfig, make_driver=None) -> list[Check]:
    """Play against a driver built in this process: `make_driver(trial, config, bus, robot)`, by
    default the registered one that `config.driver` names (orchestrator/run/services.py)."""
    out = []
    for i, (label, cfg) in enumerate(phases(config)):
        bus, trial, robot = LocalBus(), f"conformance-{i}", robot_named(config.robot)
        player = Player(bus, trial, cfg, robot, mute_from=MUTE_FROM if label == TIMEOUT_PHASE else None)
        svc = make_driver(trial, cfg, bus, robot) if make_driver else build("sim", trial, cfg, bus, robot)
        svc.attach()
        bus.publish(keys.control(trial), encode(make("control", command="start")))
        bus.drain(stop=lambda: player.finished)
        # nothing queued and no end yet: the driver waits (for an answer, or for the wall clock);
        # wake it when it asks, as a worker's loop does (Service.tick: its timeout, its clock)
        deadline = time.monotonic() + cfg.response_timeout_s + TIMEOUT_SLACK_S + (
            cfg.duration_s if _clock(cfg) == "wall" else 0.0)
        while not player.finished and time.monotonic() < deadline:
            wake = svc.tick()
            bus.drain(stop=lambda: player.finished)
            time.sleep(0.02 if wake is None else min(0.05, max(0.0, wake - time.perf_counter())))
        bus.drain()                     # what the driver sent with its end (nothing should follow)
        svc.detach()
        out += _judge(label, player, cfg)
    return out


class _Routed:
    """One bus over several Zenoh logins: each key is published or read with the login the
    router's access rules allow for it (docs/security.md); one inbox for all."""

    def __init__(self, buses: dict):
        self.buses = buses
        first = next(iter(buses.values()))
        for b in buses.values():
            b.inbox = first.inbox
        self.pump = first.pump

    @staticmethod
    def _user(key: str, publish: bool) -> str:
        if publish:
            return "arm" if "/arm/" in key else ("gaze" if "/gaze/" in key else "orchestrator")
        return "perception" if "/sim/event/" in key else "orchestrator"

    def subscribe(self, key, cb):
        return self.buses[self._user(key, False)].subscribe(key, cb)

    def unsubscribe(self, handle):
        for b in self.buses.values():
            b.unsubscribe(handle)

    def publish(self, key, payload):
        self.buses[self._user(key, True)].publish(key, payload)


def run_zenoh(config: TrialConfig, command: str | None = None, timeout_s: float = 60.0) -> list[Check]:
    """Start a router and a driver process, then play over Zenoh. `command` is a driver that
    joins the router ({router} and {secrets} in it are filled in, and the environment holds
    GAZELAB_ROUTER and GAZELAB_SECRETS); by default `gazelab serve sim`, which builds the driver
    that config.driver names."""
    import zenoh

    secrets = str(make_secrets(tempfile.mkdtemp(prefix="gazelab-conformance-")))
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    me = [sys.executable, "-m", "orchestrator.cli"]
    env = dict(os.environ, GAZELAB_ROUTER=endpoint, GAZELAB_SECRETS=secrets, PYTHONWARNINGS="ignore")
    procs = [subprocess.Popen([*me, "router", "--listen", endpoint, "--secrets", secrets, "--parent", str(os.getpid())],
                              env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)]
    cmd = (shlex.split(command.format(router=endpoint, secrets=secrets)) if command else
           [*me, "serve", "sim", "--connect", endpoint, "--secrets", secrets, "--parent", str(os.getpid())])
    sessions = []
    try:
        procs.append(subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE))
        buses = {}
        for user in ("orchestrator", "perception", "arm", "gaze"):
            s = zenoh.open(zenoh_config(connect=endpoint, mode="client", auth=client_auth(secrets, user)))
            sessions.append(s)
            buses[user] = ZenohBus(s)
        session, bus = sessions[0], _Routed(buses)
        wid = _wait_for_sim_worker(session, procs[-1], timeout_s)
        out = [_bad_assignment(bus, buses["orchestrator"], wid, config, timeout_s)]
        for i, (label, cfg) in enumerate(phases(config)):
            trial = f"conformance-{os.getpid()}-{i}"
            token = session.liveliness().declare_token(keys.orchestrator_token(trial))
            player = Player(bus, trial, cfg, robot_named(config.robot),
                            mute_from=MUTE_FROM if label == TIMEOUT_PHASE else None)
            ready = []
            h = buses["orchestrator"].subscribe(keys.ready_all(trial), lambda k, p: ready.append(p))
            bus.publish(keys.worker_assign("sim", wid), encode(make("assign", trial=trial, role="sim", config=cfg.to_dict())))
            deadline = time.monotonic() + timeout_s
            while not ready and not player.finished and time.monotonic() < deadline:
                bus.pump(0.05)
            if ready and not player.finished:
                bus.publish(keys.control(trial), encode(make("control", command="start")))
            quiet = time.monotonic()
            limit = max(timeout_s, cfg.response_timeout_s + TIMEOUT_SLACK_S) + (
                cfg.duration_s if _clock(cfg) == "wall" else 0)
            while not player.finished and time.monotonic() - quiet < limit:
                if bus.pump(0.05):
                    quiet = time.monotonic()
            while bus.pump(0.2):            # what came with the end
                pass
            out.append(Check(f"[{label}] the driver takes the assignment and says it is ready", bool(ready),
                             "" if ready else f"no ready on {keys.ready(trial, 'sim')} within {timeout_s:.0f} s"))
            out += _judge(label, player, cfg)
            bus.publish(keys.worker_assign("sim", wid), encode(make("release", trial=trial)))
            buses["orchestrator"].unsubscribe(h)
            player.detach()
            token.undeclare()
        return out
    finally:
        for s in sessions:
            s.close()
        for p in reversed(procs):
            if p.poll() is None:
                p.terminate()
                try:
                    p.wait(timeout=5)
                except subprocess.TimeoutExpired:
                    p.kill()
            if p.stderr:
                p.stderr.close()
        shutil.rmtree(secrets, ignore_errors=True)


def _bad_assignment(bus, orch, wid: str, config: TrialConfig, timeout_s: float) -> Check:
    """An assignment whose config is out of range (PROTOCOL.md, assign): the worker must refuse
    it with the reason, as a fatal error on that trial's @errors, and stay up (the trials after
    it show that it did)."""
    name = "a bad assignment is refused with the reason on the trial's @errors"
    trial = f"conformance-{os.getpid()}-bad-assignment"
    got: list = []
    h = orch.subscribe(keys.errors(trial), lambda k, p: got.append(p))
    bus.publish(keys.worker_assign("sim", wid), encode(make(
        "assign", trial=trial, role="sim", config={**config.to_dict(), "threshold_cm": -1.0})))
    deadline = time.monotonic() + min(timeout_s, 10.0)
    while not got and time.monotonic() < deadline:
        bus.pump(0.05)
    orch.unsubscribe(h)
    if not got:
        return Check(name, False, f"no error on {keys.errors(trial)} within {min(timeout_s, 10.0):.0f} s of an "
                                  "assignment with threshold_cm = -1")
    try:
        e = validate(decode(got[0]), "error")
    except (DecodeError, InvalidMessage) as err:
        return Check(name, False, f"the refusal is not a valid error message: {err}")
    return Check(name, bool(e["fatal"]), e["error"] if e["fatal"] else "the refusal is not marked fatal")


def _wait_for_sim_worker(session, proc, timeout_s: float) -> str:
    deadline = time.monotonic() + timeout_s
    while True:
        if proc.poll() is None:
            for r in session.liveliness().get(keys.workers("sim"), timeout=1.0):
                if r.ok is not None:
                    return keys.parse_worker_token(str(r.ok.key_expr))[1]
        if proc.poll() is not None:
            err = proc.stderr.read().decode(errors="replace").strip().splitlines() if proc.stderr else []
            raise RuntimeError(f"the driver process exited (status {proc.returncode}) before it joined: "
                               f"{' | '.join(err[-3:]) or 'no output'}")
        if time.monotonic() > deadline:
            raise RuntimeError(f"no sim worker joined the router within {timeout_s:.0f} s "
                               f"(a driver declares gazelab/@workers/sim/<id>; PROTOCOL.md)")
        time.sleep(0.2)
