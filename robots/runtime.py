"""The driver runtime: the only code that speaks the protocol on the robot's side (docs/architecture.md, 'The seam').

It owns the event clock (docs/architecture.md, 'Time'), the event sequence numbers, who is
awaited, the response timeout and the event log's batching, around a robot that implements
`robots.interface.Robot`. A driver is a subclass that says how to make its robot
(`make_robot`) and, for a simulator, what else happens in its world (`on_start`, `timers`,
`on_timer`, `on_world_event`, `truth`: spawning, the oracle's ground truth). A robot may also
say `ARMS` (the arms that act; default both), `duration_params(action)` (the (mean, sd) its
actions' durations are drawn from; default the description's) and `task_done` (a task with an
end of its own is done: the trial ends when the fixation under way does).

The clock (`config.clock`):

* "sim" (the default, every sweep): a discrete-event clock. The runtime pops the next event (an
  arm action ends, a fixation ends, a timer of the driver's is due), lets the robot run up to it,
  publishes it, and advances only when every answer the event calls for has come back: the
  acting arms' next commands and, after a frame, the gaze's next fixation. A fixation takes the
  description's decision + saccade time (Sec. 5.3); an action the duration drawn from its
  `[actions]` mean and sd (Sec. 3.1). The whole trial is one deterministic sequence.
* "wall": trial time is wall time since the start. Events are published when they happen, and
  answers are applied when they arrive, whatever else is awaited: an action starts when its
  command comes and lasts its drawn duration of real time; a fixation starts when the gaze's
  command comes (its decision took what the gaze really took to compute) and ends a saccade
  later. Whoever runs the services calls `tick()` at the times it asks for; the runtime then
  lets the robot run up to now (at least every `WALL_STEP_S`: the SAPIEN world is paced to real
  time) and publishes what came due.

reads:  @control (start/stop), arm/<side>/command, gaze/command
writes: sim/event (one message per event; a fixation's end carries the camera frame), sim/log,
        sim/summary (the run's status and times; the score is the orchestrator's, computed from
        the log: orchestrator/measures/scoring.py)

What the robot returns is checked before it is sent, against the part of the event it becomes
(PROTOCOL.md: event.arm_results, event.camera, event.world, event.truth): a robot that returns what
no receiver could accept fails the trial with the method and the field named, rather than sending
an event every service rejects. A robot call that does not return within the response timeout is
named too (`CallWatch`), and a trial whose strategy needs the ground truth is refused at its start
by a driver that gives none (a real robot's).

An arm that chose noAction is idle until the next frame (noAction's 0.01 s repeated would only
poll an unchanged memory); it then acts again with the frame's event. With
`arm_decisions = "after_fixation"` (the default, Fig. 2a) every arm does so after every action:
its result waits for the frame that ends the current fixation, and it selects on the memory
updated by that frame. With "on_action_end" it selects at once, on the memory as it is then.
"""
from __future__ import annotations

import threading
import time

import numpy as np

from protocol import keys
from protocol.codec import check_part
from protocol.messages import ARMS, InvalidMessage
from robots.camera import look_at
from robots.interface import Robot, missing_methods
from services.runtime.service import Service

LOG_BATCH = 64
WALL_STEP_S = 0.05          # wall clock: the robot runs at most this far behind real time


class RobotFault(RuntimeError):
    """The robot broke its side of robots/interface.py: which call, and what was wrong."""


def _call_name(method: str, args) -> str:
    shown = [repr(a) if isinstance(a, str) else f"{a:g}" if isinstance(a, float) else "..." for a in args[:2]]
    return f"{method}({', '.join(shown)})"


FIRST_CALL_S = 180.0         # a method's first call may do once-per-process work: SAPIEN's renderer
                             # compiles its shaders on the first picture (over 20 s on lavapipe)


class CallWatch:
    """Names a robot call that does not return within `limit` seconds (its method's first call:
    FIRST_CALL_S): a thread of its own looks at the call under way (at most every second) and
    fails the trial, naming the call, from outside it; the service's own thread is still inside
    the robot."""

    def __init__(self, runtime: "DriverRuntime", limit: float):
        self.runtime, self.limit = runtime, limit
        self.current: tuple[str, float, float] | None = None   # (call, since when: time.perf_counter(), its limit)
        self.seen: set[str] = set()                              # the methods called before
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True, name="robot-call-watch")
        self._thread.start()

    def _run(self):
        poll = min(1.0, self.limit / 4)
        while not self._stop.wait(poll):
            cur = self.current
            if cur is not None and time.perf_counter() - cur[1] > cur[2] and self.current is cur:
                rt = self.runtime
                if not (rt.done or rt.failed):
                    rt.fail(f"RobotFault: the robot's {cur[0]} did not return within {cur[2]:g} s "
                            f"(the response timeout{'' if cur[2] == self.limit else ', its first call'}): "
                            f"the driver is stuck in that call")
                return

    def stop(self):
        self._stop.set()


class DriverRuntime(Service):
    """The robot's side of a trial; subclass it with `make_robot` (see the module docstring)."""
    name = "sim"

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.robot_io: Robot | None = None
        self.wall = self.config.clock == "wall"
        self.arm_rngs = {a: self.config.rng(f"sim.{a}") for a in ARMS}
        self.seq = -1
        self.t = 0.0
        self.awaiting: set[str] = set()
        self.awaited_seq: dict[str, int] = {}           # who -> the seq it answers (the wall clock's rule)
        self.awaited_since: dict[str, float] = {}       # who -> since when (time.perf_counter())
        self.answers: dict[str, dict] = {}
        self.arm_due: dict[str, float] = {}            # arm -> completion time of its action
        self.idle: set[str] = set()                    # arms that wait for the next frame to select
        self.pending_results: list[dict] = []           # their results, sent with that frame
        self.applied = {a: -1 for a in ARMS}            # arm -> seq of its last command applied
        self.fixation_due: float | None = None
        self.fixation: dict | None = None               # the fixation under way: landmark, target, pan, tilt
        self.world_events: list[dict] = []
        self.prestepped: list[dict] = []                # world events of the robot run ahead
        self.log_seq = 0
        self.log_buffer: list[dict] = []
        self.done = False
        self.end_at: float | None = None                # the robot's task is done: the trial ends then
        self.started_wall = None
        self.clock_zero = None                          # wall clock: trial time 0 (time.perf_counter())
        self.waiting_since = None
        self.calls: CallWatch | None = None             # the robot call under way, watched

    # -- the robot's calls ---------------------------------------------------------------------
    def call(self, method: str, *args):
        """robot_io.method(*args), watched: a call that outlasts the response timeout is named."""
        name = _call_name(method, args)
        if self.calls is not None:
            first = method not in self.calls.seen
            self.calls.seen.add(method)
            self.calls.current = (name, time.perf_counter(),
                                  max(self.calls.limit, FIRST_CALL_S) if first else self.calls.limit)
        try:
            return getattr(self.robot_io, method)(*args)
        finally:
            if self.calls is not None:
                self.calls.current = None

    def checked(self, part: str, value, method: str, *args):
        """`value`, what robot_io.method(*args) returned (as it will be sent), if a receiver would
        accept it as the event's `part`; else RobotFault naming the method and the field."""
        try:
            check_part(value, part)
        except InvalidMessage as e:
            raise RobotFault(f"the robot's {_call_name(method, args)} returned what no receiver accepts: {e}") from None
        return value

    def detach(self):
        if self.calls is not None:
            self.calls.stop()
        super().detach()

    # -- what a driver provides --------------------------------------------------------------
    def make_robot(self) -> Robot:
        """The robot of this trial (called once, at start)."""
        raise NotImplementedError(f"{type(self).__name__} must say how to make its robot (make_robot)")

    def on_start(self):
        """After the robot is made, before the first event (a simulator spawns its objects)."""

    def timers(self) -> list[tuple[float, str]]:
        """(trial time, name) of the driver's own events still to come (a simulator's spawns)."""
        return []

    def on_timer(self, name: str):
        """A timer of `timers()` is due (the robot has run up to it)."""

    def on_world_event(self, ev: dict):
        """The robot reported a change in the world (logged already)."""

    def truth(self) -> dict:
        """Fields the event carries beyond the protocol's own; a simulator's ground truth for the
        oracle bound. A real robot has none."""
        return {}

    # -- inputs --------------------------------------------------------------------------
    def inputs(self):
        d = {keys.control(self.trial): ("control", self.on_control),
             keys.gaze_command(self.trial): ("gaze_command", self.on_gaze)}
        for arm in ARMS:
            key = keys.arm_command(self.trial, arm)
            d[key] = ("arm_command", self.speaks_for(key, "arm", arm, self.on_arm))
        return d

    def on_control(self, msg):
        if msg["command"] == "start" and self.robot_io is None:
            self.start()
        elif msg["command"] == "stop" and not self.done:
            self.finish(status="stopped", error="stopped by the orchestrator")

    def start(self):
        self.started_wall = time.perf_counter()
        robot = self.make_robot()
        missing = missing_methods(robot)
        if missing:
            raise TypeError(f"{type(robot).__name__} does not implement the robot interface "
                            f"(robots/interface.py): it lacks {', '.join(missing)}")
        self.robot_io = robot
        self.calls = CallWatch(self, self.config.response_timeout_s)
        self.on_start()
        if self.config.needs_truth and "truth" not in self.truth():
            raise RobotFault(f"strategy {self.config.strategy!r} needs the ground truth (event.truth), and the "
                             f"{self.config.driver!r} driver gives none (a real robot has none): choose another "
                             "strategy, or a simulator's driver")
        x, y = self.robot.head.home_fixation
        self.fixation = self.aim(None, [x, y, self.robot.landmark_height("object")])
        self.log("trial", "start", {"config": self.config.to_dict(), "robot_sha256": self.robot.sha256})
        self.emit("start", acting=list(self.arms), frame=True)
        # the wall clock's zero: the first event is out (making the robot and its first frame, e.g.
        # a renderer's first picture, are not the trial's time)
        self.clock_zero = time.perf_counter()

    @property
    def arms(self) -> tuple[str, ...]:
        """The arms that act: the robot's `ARMS` if it says (a one-arm task), else both."""
        return tuple(getattr(self.robot_io, "ARMS", ARMS))

    def duration_params(self, action: str) -> tuple[float, float]:
        """(mean, sd) s of an action's duration: the robot's own if it says (a task with actions
        of its own), else the description's `[actions]` (Sec. 3.1)."""
        own = getattr(self.robot_io, "duration_params", None)
        return own(action) if own is not None else self.robot.actions[action]

    # -- answers -------------------------------------------------------------------------
    def on_arm(self, msg):
        self._answer(msg["arm"], msg)

    def on_gaze(self, msg):
        self._answer("gaze", msg)

    def _answer(self, who: str, msg: dict):
        if self.wall:
            self._answer_now(who, msg)
            return
        if msg["seq"] != self.seq or who not in self.awaiting or who in self.answers:
            self.reject(f"{msg['type']} from {who} for seq {msg['seq']} not expected (at seq {self.seq})")
            return
        self.answers[who] = msg
        if set(self.answers) == self.awaiting:
            # apply in a fixed order, whatever order they came in: the robot's calls stay the same
            for who in (*self.arms, "gaze"):
                if who in self.answers:
                    (self.apply_gaze if who == "gaze" else self.apply_arm)(self.answers[who])
            self.answers = {}
            self.awaiting = set()
            self._maybe_advance()

    def _answer_now(self, who: str, msg: dict):
        """Wall clock: an answer is applied as it arrives, at the time it arrives."""
        if self.awaited_seq.get(who) != msg["seq"]:
            if not self.done:
                self.reject(f"{msg['type']} from {who} for seq {msg['seq']} not expected "
                            f"(it answers {self.awaited_seq.get(who, 'nothing')})")
            return          # after the end, answers still under way are dropped
        if self.done or self.failed:
            return
        del self.awaited_seq[who]
        del self.awaited_since[who]
        self.awaiting.discard(who)
        self.run_until(self.now())
        if self.done:
            return
        (self.apply_gaze if who == "gaze" else self.apply_arm)(msg)
        self.tick()

    def apply_arm(self, msg):
        arm = msg["arm"]
        action = msg["action"]
        self.applied[arm] = msg["seq"]
        if action == "noAction":
            self.idle.add(arm)
            return
        self.idle.discard(arm)
        mean, sd = self.duration_params(action)
        # Sec. 3.1. On the wall clock the arms' commands come in any order: each arm draws from
        # its own generator, so its durations do not depend on the other's timing
        rng = self.arm_rngs[arm] if self.wall else self.rng
        k = max(self.robot.min_duration, float(rng.normal(mean, sd)))
        target = None if msg["target"] is None else np.asarray(msg["target"], dtype=float)
        self.call("start_action", arm, action, k, target, msg["landmark"])
        self.arm_due[arm] = self.t + k
        self.log(arm, "action", {"action": action, "landmark": msg["landmark"], "target": msg["target"],
                                 "duration": k, "state": msg["state"], "p_success": msg.get("p_success")})

    def apply_gaze(self, msg):
        if msg.get("decision") is not None:
            self.log("gaze", "decision", {**msg["decision"], "landmark": msg["landmark"]})
        self.fixation = self.aim(msg["landmark"], msg["target"])
        if msg.get("search"):
            self.fixation["search"] = True          # a visual search (Sec. 4.3): logged, aimed as any other
        # Sec. 5.3: deciding, then the saccade; on the wall clock the decision took its real time
        self.fixation_due = self.t + (self.robot.saccade if self.wall else self.robot.fixation_cost)

    def aim(self, landmark, target) -> dict:
        """Point the head at a target, within its pan and tilt limits."""
        pan, tilt = look_at(np.asarray(self.robot.head.position), np.asarray(target, dtype=float))
        pan = float(np.clip(pan, *self.robot.head.pan_limits))
        tilt = float(np.clip(tilt, *self.robot.head.tilt_limits))
        self.call("move_head", pan, tilt)
        return {"landmark": landmark, "target": [float(v) for v in target], "pan": pan, "tilt": tilt}

    # -- the clock ------------------------------------------------------------------------
    def _maybe_advance(self):
        if not self.awaiting and not self.done and not self.failed:
            self.advance()

    def _next_due(self) -> tuple[float, int, str]:
        due = [(t, 0, a) for a, t in self.arm_due.items()]
        if self.fixation_due is not None:
            due.append((self.fixation_due, 1, "gaze"))
        due += [(t, 2 + i, name) for i, (t, name) in enumerate(self.timers())]
        return min(due) if due else (float("inf"), 9, "")

    def advance(self):
        """Sim clock: pop events until one needs answers (then publish it) or the trial ends."""
        end = self.config.duration_s
        while True:
            t_next, _, what = self._next_due()
            if self.end_at is not None and t_next >= self.end_at:
                self.step_world(self.end_at)     # the task is done: the trial ends with the fixation under way
                self.finish()
                return
            if t_next > end:
                self.step_world(end)
                self.finish()
                return
            self.step_world(t_next)
            if self.pop_event(what):
                return

    def pop_event(self, what: str) -> bool:
        """Handle the event `what`, due now; True if it was published (it awaits answers)."""
        if what == "gaze":
            self.fixation_due = None
            results, self.pending_results = self.pending_results, []
            self.emit("frame", acting=sorted(self.idle - self.awaiting), frame=True, arm_results=results)
            return True
        if what not in self.arm_due:            # a driver's timer
            self.on_timer(what)
            return False
        del self.arm_due[what]
        res = self.call("finish_action", what)
        if not isinstance(res, dict):
            raise RobotFault(f"the robot's finish_action({what!r}) returned {type(res).__name__}, not an ActionResult map")
        if getattr(self.robot_io, "task_done", False) and self.end_at is None:
            # a task with an end of its own is done: the trial ends when the fixation under way does
            self.end_at = min(self.config.duration_s, self.t if self.fixation_due is None else self.fixation_due)
        try:
            result = {"arm": what, "action": res["action"], "outcome": res["outcome"],
                      "arm_position": res["arm_position"], "hand_status": res["hand_status"],
                      "landmark": res.get("landmark"),
                      "offset_m": None if res.get("offset_m") is None else float(res["offset_m"])}
        except (KeyError, TypeError, ValueError) as e:
            raise RobotFault(f"the robot's finish_action({what!r}) returned an ActionResult without a valid "
                             f"{e}") from None
        self.checked("ArmResult", result, "finish_action", what)
        self.log(what, "outcome", res)
        if self.config.arm_decisions == "after_fixation":
            # Fig. 2a: fixation, memory update, then the arms select. The arm waits for the
            # frame that ends the current fixation; its result travels with that frame.
            self.pending_results.append(result)
            self.idle.add(what)
            return False
        self.emit("arm", acting=[what], frame=False, arm_results=[result])
        return True

    def step_world(self, t: float):
        """Let the robot run up to t; log what changed and pass it on to the driver."""
        events, self.prestepped = self.prestepped + self._advance(t), []
        for ev in events:
            self.log("world", ev["kind"], ev)
            self.world_events.append({"t": float(ev["t"]), "kind": ev["kind"], "landmark": ev["landmark"],
                                      "container": ev.get("container")})
            self.on_world_event(ev)
        self.t = t

    # -- the wall clock --------------------------------------------------------------------
    def now(self) -> float:
        """Trial time on the wall clock: seconds since the start."""
        return time.perf_counter() - self.clock_zero

    def run_until(self, now: float):
        """Wall clock: handle every event due by `now`, in time order, then let the robot run to now."""
        while not self.done and not self.failed:
            end = self.config.duration_s if self.end_at is None else self.end_at
            t_next, _, what = self._next_due()
            if min(t_next, end) > now:
                break
            if t_next >= end and (t_next > end or self.end_at is not None):
                self.step_world(end)
                self.finish()
                return
            self.step_world(t_next)
            self.pop_event(what)
        if not self.done and now > self.t:
            self.step_world(min(now, self.config.duration_s if self.end_at is None else self.end_at))

    def tick(self) -> float | None:
        """Time-driven work: the response timeout and, on the wall clock, the events that came
        due. Returns when (time.perf_counter()) it wants to be called again, or None."""
        if self.done or self.failed or self.robot_io is None:
            return None
        if self.check_timeout():
            return None
        if not self.wall:
            return None if not self.awaiting else self.waiting_since + self.config.response_timeout_s
        self.run_until(self.now())
        if self.done or self.failed:
            return None
        t_next = min(self._next_due()[0], self.config.duration_s if self.end_at is None else self.end_at)
        return self.clock_zero + min(t_next, self.t + WALL_STEP_S)

    # -- publishing ----------------------------------------------------------------------
    def emit(self, kind: str, acting: list[str], frame: bool, arm_results=()):
        self.seq += 1
        new = set(acting) | ({"gaze"} if frame else set())
        self.awaiting |= new
        camera = self.camera_frame() if frame else None
        self.send(keys.sim_event(self.trial, keys.event_tag(frame, acting)), "event", seq=self.seq, t=self.t, kind=kind,
                  acting=list(acting), arm_results=list(arm_results), world=self.world_events, frame=frame,
                  commands=dict(self.applied),
                  camera=camera, **self.checked_truth())
        self.world_events = []
        self.waiting_since = time.perf_counter()        # the answers are awaited from when the event is out
        for who in new:
            self.awaited_seq[who] = self.seq
            self.awaited_since[who] = self.waiting_since
        if frame and not acting and not self.wall:
            self.prestep()

    def prestep(self):
        """Sim clock: while the gaze's answer travels, let the robot run to the next event: after
        a frame that no arm must answer, nothing the answer says changes the world, and the next
        fixation ends at t + decision + saccade whatever it is. The robot gets the same calls in
        the same order as without this (the later `step_world` to the same time finds nothing
        left to run), so the trial is unchanged; across processes the physics overlaps the
        message latency."""
        due = [*self.arm_due.values(), self.t + self.robot.fixation_cost, *(t for t, _ in self.timers()),
               self.config.duration_s]
        self.prestepped += self._advance(min(due))

    def _advance(self, t: float) -> list:
        """robot_io.advance(t), its world events checked as the event's `world` will carry them."""
        events = self.call("advance", t)
        if events:
            self.checked("WorldEvent", [{k: ev.get(k) for k in ("t", "kind", "landmark", "container")}
                                        if isinstance(ev, dict) else ev for ev in events], "advance", t)
        return events

    def checked_truth(self) -> dict:
        """self.truth(), its landmarks checked as event.truth will carry them."""
        truth = self.truth()
        if truth:
            try:
                check_part(truth.get("truth"), "Truth")
            except InvalidMessage as e:
                raise RobotFault(f"the driver's truth() returned what no receiver accepts: {e}") from None
        return truth

    def camera_frame(self) -> dict:
        """The frame the camera takes as the fixation ends, with the fixation point commanded."""
        fx = self.fixation
        frame = self.call("frame")
        camera = self.checked("Camera", {**frame, "fixation": fx["target"]} if isinstance(frame, dict) else frame,
                              "frame")
        self.log("gaze", "fixation", {"landmark": fx["landmark"], "target": fx["target"], "seen": self.seen(frame),
                                      **({"search": True} if fx.get("search") else {})})
        return camera

    def seen(self, frame: dict) -> list[str]:
        """The landmarks a frame shows, for the event log's fixation record: its detections' (a
        driver whose frames are images says what it knows of them, or nothing)."""
        return [d["landmark"] for d in frame.get("detections", ())]

    # -- end ------------------------------------------------------------------------------
    def check_timeout(self) -> bool:
        """Fail the trial if an answer is overdue (every wait has a bound)."""
        if self.done or self.failed or not self.awaiting or self.waiting_since is None:
            return False
        if self.wall:       # answers are awaited side by side: the oldest one counts
            who = min(self.awaiting, key=lambda w: self.awaited_since[w])
            since, seq, whom = self.awaited_since[who], self.awaited_seq[who], [who]
        else:
            since, seq, whom = self.waiting_since, self.seq, sorted(self.awaiting)
        if time.perf_counter() - since > self.config.response_timeout_s:
            self.finish(status="failed", error=(
                f"no answer from {', '.join(whom)} for event {seq} "
                f"within {self.config.response_timeout_s:.0f} s"))
            return True
        return False

    def summary(self, status="completed", error=None) -> dict:
        """What the robot's side knows of the run; the orchestrator adds the score (orchestrator/measures/scoring.py)."""
        return {
            "trial_id": self.trial, **self.config.summary_fields(),
            "sim_time_s": round(self.t, 6), "events": self.seq + 1,
            "wall_s": round(time.perf_counter() - (self.started_wall or time.perf_counter()), 4),
            "status": status, "error": error,
            # a task with an end of its own (a robot that says `task_done`): whether it was done
            **({"task_done": bool(self.robot_io.task_done)}
               if self.robot_io is not None and not getattr(self.robot_io, "spawns", True) else {}),
        }

    def finish(self, status="completed", error=None):
        self.done = True
        if self.calls is not None:
            self.calls.stop()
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
