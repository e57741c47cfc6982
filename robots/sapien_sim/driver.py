"""The simulated robot's driver: the discrete-event clock (docs/architecture.md, 'Time') around the SAPIEN world.

It pops the next event (an arm action ends, a fixation ends, an object is due to appear),
steps physics up to it, publishes it, and advances only when every answer the event calls for
has come back: the acting arms' next commands and, after a frame, the gaze's next fixation.
Those services answer only once memory has applied the event (they wait for beliefs of the
same seq), so the whole trial is one deterministic sequence.

reads:  @control (start/stop), arm/<side>/command, gaze/command
writes: sim/event (one message per event; a fixation's end carries the camera frame), sim/log,
        sim/summary
An arm that chose noAction is idle until the next frame (noAction's 0.01 s repeated would only
poll an unchanged memory); it then acts again with the frame's event. With
`arm_decisions = "after_fixation"` (the default, Fig. 2a) every arm does so after every action:
its result waits for the frame that ends the current fixation, and it selects on the memory
updated by that frame. With "on_action_end" it selects at once, on the memory as it is then.
"""
from __future__ import annotations

import math
import time

import numpy as np

from protocol import keys
from protocol.messages import ARMS
from robots.camera import look_at
from robots.sapien_sim.world import World
from services.runtime.service import Service


LOG_BATCH = 64


def make_world(config, robot):
    """The world of the trial's task: the one place the task chooses it. Pick & place: the table
    with its spawning objects and two arms (world.World); Johansson's task (Sec. 5): one arm, the
    bar, the obstacle, the target switch and the support (johansson_world.JohanssonTaskWorld), which
    spawns nothing and whose task ends (`task_done`) when the bar is replaced."""
    if config.task == "johansson":
        from robots.sapien_sim.johansson_world import JohanssonTaskWorld
        return JohanssonTaskWorld(robot, config.threshold_m, config.rng("sim.world"), fov=tuple(config.fov))
    return World(robot, config.threshold_m, config.rng("sim.world"), config.container_reach, fov=tuple(config.fov),
                 frames=config.frames)


class SimService(Service):
    name = "sim"

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.world: World | None = None
        self.seq = -1
        self.t = 0.0
        self.awaiting: set[str] = set()
        self.answers: dict[str, dict] = {}
        self.arm_due: dict[str, float] = {}            # arm -> completion time of its action
        self.idle: set[str] = set()                    # arms that wait for the next frame to select
        self.pending_results: list[dict] = []           # their results, sent with that frame
        self.applied = {a: -1 for a in ARMS}            # arm -> seq of its last command applied
        self.fixation_due: float | None = None
        self.fixation: dict | None = None               # the fixation under way: landmark, target, pan, tilt
        self.next_spawn = self.config.spawn_interval_s
        self.world_events: list[dict] = []
        self.prestepped: list[dict] = []                # world events of physics stepped ahead
        self.log_seq = 0
        self.log_buffer: list[dict] = []
        self.done = False
        self.end_at: float | None = None                # the task is done: the trial ends then
        self.started_wall = None
        self.waiting_since = None
        self.stats = {a: {"actions": 0, "failures": 0} for a in ARMS}
        self.placed = 0
        self.fallen = 0
        self.fixations = 0
        self.spawned = 0

    def inputs(self):
        d = {keys.control(self.trial): ("control", self.on_control),
             keys.gaze_command(self.trial): ("gaze_command", self.on_gaze)}
        for arm in ARMS:
            d[keys.arm_command(self.trial, arm)] = ("arm_command", self.on_arm)
        return d

    # -- control -------------------------------------------------------------------------
    def on_control(self, msg):
        if msg["command"] == "start" and self.world is None:
            self.start()
        elif msg["command"] == "stop" and not self.done:
            self.finish(status="stopped", error="stopped by the orchestrator")

    def start(self):
        self.started_wall = time.perf_counter()
        self.world = make_world(self.config, self.robot)
        if self.world.spawns:
            for _ in range(self.config.initial_objects):
                self.spawn()
        else:
            self.next_spawn = math.inf
        x, y = self.robot.head.home_fixation
        self.fixation = self.aim(None, [x, y, self.robot.landmark_height("object")])
        self.log("trial", "start", {"config": self.config.to_dict()})
        self.emit("start", acting=list(self.world.ARMS), frame=True)

    # -- answers -------------------------------------------------------------------------
    def on_arm(self, msg):
        self._answer(msg["arm"], msg)

    def on_gaze(self, msg):
        self._answer("gaze", msg)

    def _answer(self, who: str, msg: dict):
        if msg["seq"] != self.seq or who not in self.awaiting or who in self.answers:
            self.reject(f"{msg['type']} from {who} for seq {msg['seq']} not expected (at seq {self.seq})")
            return
        self.answers[who] = msg
        if set(self.answers) == self.awaiting:
            # apply in a fixed order, whatever order they came in: the sim's draws stay the same
            for who in (*ARMS, "gaze"):
                if who in self.answers:
                    (self.apply_gaze if who == "gaze" else self.apply_arm)(self.answers[who])
            self.answers = {}
            self.awaiting = set()
            self._maybe_advance()

    def apply_arm(self, msg):
        arm = msg["arm"]
        action = msg["action"]
        self.applied[arm] = msg["seq"]
        if action == "noAction":
            self.idle.add(arm)
            return
        self.idle.discard(arm)
        mean, sd = self.world.duration_params(action)
        k = max(self.robot.min_duration, float(self.rng.normal(mean, sd)))
        target = None if msg["target"] is None else np.asarray(msg["target"], dtype=float)
        self.world.start_action(arm, action, k, target, msg["landmark"])
        self.arm_due[arm] = self.t + k
        self.stats[arm]["actions"] += 1
        self.log(arm, "action", {"action": action, "landmark": msg["landmark"], "target": msg["target"],
                                 "duration": k, "state": msg["state"], "p_success": msg.get("p_success")})

    def apply_gaze(self, msg):
        if msg.get("decision") is not None:
            self.log("gaze", "decision", {**msg["decision"], "landmark": msg["landmark"]})
        self.fixation = self.aim(msg["landmark"], msg["target"])
        if msg.get("search"):
            self.fixation["search"] = True          # a visual search (Sec. 4.3): logged, aimed as any other
        self.fixation_due = self.t + self.robot.fixation_cost

    def aim(self, landmark, target) -> dict:
        pan, tilt = look_at(np.asarray(self.robot.head.position), np.asarray(target, dtype=float))
        pan = float(np.clip(pan, *self.robot.head.pan_limits))
        tilt = float(np.clip(tilt, *self.robot.head.tilt_limits))
        self.world.move_head(pan, tilt)
        return {"landmark": landmark, "target": [float(v) for v in target], "pan": pan, "tilt": tilt}

    # -- the clock ------------------------------------------------------------------------
    def _maybe_advance(self):
        if not self.awaiting and not self.done and not self.failed:
            self.advance()

    def advance(self):
        """Pop events until one needs answers (then publish it) or the trial ends."""
        end = self.config.duration_s
        while True:
            due = [(t, 0, a) for a, t in self.arm_due.items()]
            if self.fixation_due is not None:
                due.append((self.fixation_due, 1, "gaze"))
            due.append((self.next_spawn, 2, "spawn"))
            t_next, _, what = min(due)
            if self.end_at is not None and t_next >= self.end_at:
                self.step_world(self.end_at)     # the task is done: the trial ends with the fixation under way
                self.finish()
                return
            if t_next > end:
                self.step_world(end)
                self.finish()
                return
            self.step_world(t_next)
            if what == "spawn":
                self.spawn()
                self.next_spawn += self.config.spawn_interval_s
                continue
            if what == "gaze":
                self.fixation_due = None
                results, self.pending_results = self.pending_results, []
                self.emit("frame", acting=sorted(self.idle), frame=True, arm_results=results)
                return
            del self.arm_due[what]
            res = self.world.finish_action(what)
            if res["outcome"] == "failure":
                self.stats[what]["failures"] += 1
            self.log(what, "outcome", res)
            if self.world.task_done and self.end_at is None:
                self.end_at = min(end, self.t if self.fixation_due is None else self.fixation_due)
            result = {"arm": what, "action": res["action"], "outcome": res["outcome"],
                      "arm_position": res["arm_position"], "hand_status": res["hand_status"],
                      "landmark": res.get("landmark"),
                      "offset_m": None if res.get("offset_m") is None else float(res["offset_m"])}
            if self.config.arm_decisions == "after_fixation":
                # Fig. 2a: fixation, memory update, then the arms select. The arm waits for the
                # frame that ends the current fixation; its result travels with that frame.
                self.pending_results.append(result)
                self.idle.add(what)
                continue
            self.emit("arm", acting=[what], frame=False, arm_results=[result])
            return

    def step_world(self, t: float):
        events, self.prestepped = self.prestepped + self.world.advance(t), []
        for ev in events:
            self.log("world", ev["kind"], ev)
            if ev["kind"] == "placed":
                self.placed += 1
            elif ev["kind"] == "fallen":
                self.fallen += 1
            self.world_events.append({"t": float(ev["t"]), "kind": ev["kind"], "landmark": ev["landmark"],
                                      "container": ev.get("container")})
            if self.world.spawns and ev["kind"] in ("placed", "fallen"):
                self.spawn()        # Sec. 1.2: a new object whenever one is placed or falls
        self.t = t

    def spawn(self):
        lid = self.world.spawn_object()
        self.spawned += 1
        self.log("world", "spawned", {"landmark": lid, "xy": [float(v) for v in self.world.true_xy(lid)]})

    def emit(self, kind: str, acting: list[str], frame: bool, arm_results=()):
        self.seq += 1
        self.awaiting = set(acting) | ({"gaze"} if frame else set())
        self.waiting_since = time.perf_counter()
        camera = None
        if frame:
            self.fixations += 1
            camera = self.camera_frame()
        self.send(keys.sim_event(self.trial, keys.event_tag(frame, acting)), "event", seq=self.seq, t=self.t, kind=kind,
                  acting=list(acting), arm_results=list(arm_results), world=self.world_events, frame=frame,
                  commands=dict(self.applied),
                  camera=camera, **self.truth())
        self.world_events = []
        if frame and not acting:
            self.prestep()

    def truth(self) -> dict:
        """The oracle bound only (not in the paper): the true centre of every landmark on the table,
        for memory to hold as Dirac beliefs. No other strategy's events carry it."""
        if self.config.strategy != "oracle":
            return {}
        return {"truth": [{"landmark": lid, "kind": kind, "xy": [float(p[0]), float(p[1])]}
                          for lid, kind, p in self.world.landmarks()]}

    def prestep(self):
        """While the gaze's answer travels, step physics to the next event: after a frame that no
        arm must answer, nothing the answer says changes the world, and the next fixation ends at
        t + decision + saccade whatever it is. The world gets the same calls in the same order as
        without this (the later `step_world` to the same time finds nothing left to step), so
        the trial is unchanged; across processes the physics overlaps the message latency."""
        due = [*self.arm_due.values(), self.t + self.robot.fixation_cost, self.next_spawn, self.config.duration_s]
        self.prestepped += self.world.advance(min(due))

    def camera_frame(self) -> dict:
        """The frame the camera takes as the fixation ends: the landmarks in view."""
        fx = self.fixation
        frame = self.world.frame()
        # "seen": the landmarks in view; an image frame's are the simulator's ground truth, whatever
        # perception will make of the picture
        seen = ([d["landmark"] for d in frame["detections"]] if "detections" in frame
                else [lid for lid, *_ in self.world.in_view()])
        self.log("gaze", "fixation", {"landmark": fx["landmark"], "target": fx["target"], "seen": seen,
                                      **({"search": True} if fx.get("search") else {})})
        return {**frame, "fixation": fx["target"]}

    # -- end ------------------------------------------------------------------------------
    def check_timeout(self) -> bool:
        """Zenoh mode: fail the trial if an answer is overdue (every wait has a bound)."""
        if self.done or self.failed or not self.awaiting or self.waiting_since is None:
            return False
        if time.perf_counter() - self.waiting_since > self.config.response_timeout_s:
            self.finish(status="failed", error=(
                f"no answer from {', '.join(sorted(self.awaiting))} for event {self.seq} "
                f"within {self.config.response_timeout_s:.0f} s"))
            return True
        return False

    def summary(self, status="completed", error=None) -> dict:
        return {
            "trial_id": self.trial, **self.config.summary_fields(),
            "objects_placed": self.placed, "objects_fallen": self.fallen, "objects_spawned": self.spawned,
            "fixations": self.fixations,
            "actions": {a: self.stats[a]["actions"] for a in ARMS},
            "failures": {a: self.stats[a]["failures"] for a in ARMS},
            "sim_time_s": round(self.t, 6), "events": self.seq + 1,
            "wall_s": round(time.perf_counter() - (self.started_wall or time.perf_counter()), 4),
            "status": status, "error": error,
            # a task with an end of its own (Johansson's): whether it was done within the trial
            **({} if self.world is None or self.world.spawns else {"task_done": bool(self.world.task_done)}),
        }

    def finish(self, status="completed", error=None):
        self.done = True
        self.awaiting = set()
        s = self.summary(status, error)
        self.log("trial", "end", {k: v for k, v in s.items() if k != "wall_s"})
        self.send(keys.sim_summary(self.trial), "summary", summary=s)

    def log(self, source: str, kind: str, data: dict):
        self.log_buffer.append({"seq": self.log_seq, "t": float(self.t), "source": source, "kind": kind,
                                "data": _plain(data)})
        self.log_seq += 1
        if len(self.log_buffer) >= LOG_BATCH or kind == "end":
            self.flush_log()

    def flush_log(self):
        """Event-log records travel in batches: one message per 64 records, the rest at the end."""
        if self.log_buffer:
            self.send(keys.sim_log(self.trial), "log", records=self.log_buffer)
            self.log_buffer = []


def _plain(x):
    """msgpack-ready copy: numpy scalars/arrays to Python numbers/lists."""
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    return x
