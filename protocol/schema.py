"""The message schemas of the gazelab protocol, defined once, as typed msgspec Structs.

Everything else is derived from these definitions (docs/architecture.md, 'Protocol'):

* decoding: `protocol.codec.receive` decodes a payload straight into the message's Struct, so
  msgpack parsing, types, ranges, enums, list lengths, required and unknown fields are checked in
  one pass by msgspec (then handed to the services as the plain maps they read);
* the JSON Schema that `gazelab protocol schema` exports for drivers in other languages;
* the field tables of protocol/PROTOCOL.md (`gazelab protocol tables --write`).

A field's description (`Meta(description=...)`) is what the schema and the tables say about
it. Optional fields default to `UNSET`: absent on the wire stays absent in the decoded map, and
an explicit nil stays nil. Numbers are `int | float` so that an integer sent stays an integer
(the services re-publish and log what they receive); a float must be finite.
"""
from __future__ import annotations

import sys
from typing import Annotated, Any, Literal, get_args

import numpy as np
from msgspec import UNSET, Meta, Struct, UnsetType, defstruct

SCHEMA_VERSION = 2
_MAX = sys.float_info.max          # a float bound that only inf (and NaN) fail: "finite"

# -- field types ----------------------------------------------------------------------------------


def integer(lo: int = 0, description: str | None = None):
    """An integer >= lo (never a bool)."""
    return Annotated[int, Meta(ge=lo, description=description)]


def number(lo: float | None = None, description: str | None = None):
    """A finite number >= lo; an integer stays an integer."""
    low = -_MAX if lo is None else float(lo)
    ints = int if lo is None else Annotated[int, Meta(ge=int(lo))]
    return Annotated[ints | Annotated[float, Meta(ge=low, le=_MAX)], Meta(description=description)]


def vector(n: int, description: str | None = None):
    """A list of exactly n finite numbers."""
    return Annotated[list[number()], Meta(min_length=n, max_length=n, description=description)]


def listof(item, max_len: int = 10_000, description: str | None = None):
    return Annotated[list[item], Meta(max_length=max_len, description=description)]


def optional(typ, description: str | None = None):
    """May be absent or nil (give it the default UNSET)."""
    return Annotated[typ | None | UnsetType, Meta(description=description)]


def positive(description: str | None = None):
    """A finite number > 0; an integer stays an integer."""
    return Annotated[Annotated[int, Meta(gt=0)] | Annotated[float, Meta(gt=0.0, le=_MAX)],
                     Meta(description=description)]


def doc(typ, description: str):
    return Annotated[typ, Meta(description=description)]


# A map whose content is the receiver's business (a trial config, a summary, a log record's data):
# any values, but string keys at every depth, as in JSON (codec.receive checks the nested keys).
Open = dict[str, Any]


def typed(name: str, description: str):
    """An open map for the decoder whose exported JSON Schema is the definition `name` (a TrialConfig,
    a robot description, a log record's data): the receiver checks it with its own code (TrialConfig,
    robots/description.py), the export lets a validator in another language check the same."""
    return Annotated[Open, Meta(description=description, extra_json_schema={"$ref": f"#/$defs/{name}"})]


class FloatArray(np.ndarray):
    """A numpy float array (float32 or float64, finite) of `ndim` axes, the last of length `last`.

    On the wire: msgpack extension type 1 holding msgpack([dtype, shape, raw bytes]), dtype a
    little-endian numpy type string (codec.NDARRAY_EXT). In the JSON-able form (and the JSON
    Schema): nested lists of numbers. Subclasses fix the shape; codec's decode hook checks it
    and hands the services a plain ndarray."""
    ndim_: int = 1
    last: int | None = None


def float_array(name: str, ndim: int, last: int | None = None) -> type[FloatArray]:
    return type(name, (FloatArray,), {"ndim_": ndim, "last": last, "__doc__": FloatArray.__doc__})


Particles = float_array("Particles", 2, 2)

# -- enumerations -----------------------------------------------------------------------------------

Arm = Literal["left", "right"]
Action = Literal["moveToObject", "moveToTable", "moveToContainer", "graspObject", "releaseObject", "noAction",
                 # Johansson's task (Sec. 5.1)
                 "moveToBar", "moveToTarget", "moveToPos1", "moveToPos2", "moveToPos3", "moveToPos4", "moveToPos5",
                 "moveToPos6", "graspBar", "releaseBar"]
ArmPosition = Literal["onObject", "onTable", "onContainer", "outsideTable",
                      "onBar", "onTarget", "onPos1", "onPos2", "onPos3", "onPos4", "onPos5", "onPos6", "onSupport"]
HandStatus = Literal["grasping", "empty", "graspingBar", "handEmpty"]
TableStatus = Literal["objectsOnTable", "empty"]
TargetStatus = Literal["targetTouched", "targetUntouched"]
# landmark kinds: pick & place's, and the five landmarks of Johansson's task (Sec. 5), each its own kind
Kind = Literal["object", "container", "grasp_site", "bar_tip", "obstacle", "target", "support"]
# world events: pick & place's objects placed, fallen, spawned; Johansson's bar lifted off its
# rest, set down again, and replaced (the task done)
WorldKind = Literal["placed", "fallen", "spawned", "lifted", "set_down", "replaced"]

ARMS: tuple[str, ...] = get_args(Arm)
ACTIONS: tuple[str, ...] = get_args(Action)
ARM_POSITIONS: tuple[str, ...] = get_args(ArmPosition)
HAND_STATUS: tuple[str, ...] = get_args(HandStatus)
TABLE_STATUS: tuple[str, ...] = get_args(TableStatus)
TARGET_STATUS: tuple[str, ...] = get_args(TargetStatus)
WORLD_KINDS: tuple[str, ...] = get_args(WorldKind)
KINDS: tuple[str, ...] = get_args(Kind)

Seq = integer(0, "the event's number n (0, 1, 2, ...); an answer carries the n of the event it answers")
SimTime = number(0.0, "sim time, s")

# -- parts ------------------------------------------------------------------------------------------


class Part(Struct, kw_only=True, forbid_unknown_fields=True, gc=False):
    """A map inside a message (no `v` or `type` of its own)."""


class ArmResult(Part, kw_only=True):
    """An arm's proprioception at the end of its action."""
    arm: Arm
    action: Action
    outcome: Literal["success", "failure"]
    arm_position: ArmPosition
    hand_status: HandStatus
    landmark: optional(str, "the action's landmark") = UNSET
    offset_m: optional(number(0.0), "hand-landmark horizontal offset, m") = UNSET


class WorldEvent(Part, kw_only=True):
    """A change of the world since the previous event."""
    t: SimTime
    kind: WorldKind
    landmark: str
    container: optional(str, "where it was placed") = UNSET


class Detection(Part, kw_only=True):
    """A landmark in view, as its pixel centroid (u right, v down, principal point at the image centre)."""
    landmark: str
    kind: Kind
    u: doc(number(), "pixels")
    v: doc(number(), "pixels")


class Image(Part, kw_only=True):
    """An image frame's picture: a lossless PNG of the RGB picture, height × width × 3 uint8."""
    encoding: Literal["png"]
    width: integer(1, "pixels")
    height: integer(1, "pixels")
    data: Annotated[bytes, Meta(max_length=16 << 20, description="the PNG file (msgpack bin), at most 16 MiB")]


class LegendEntry(Part, kw_only=True):
    """Which landmark wears which hue in an image frame (one per landmark in the world)."""
    landmark: str
    kind: Kind
    hue: number(0.0, "degrees (HSV, 0-360)")


class Camera(Part, kw_only=True):
    """The camera frame of a fixation's end: the head's odometry, the commanded fixation point, and
    either the landmarks in view as pixel centroids (detection frames, the default) or the picture
    and its legend (image frames, `--frames images`)."""
    pan: doc(number(), "the head's odometry, degrees about +z, positive left")
    tilt: doc(number(), "degrees, positive up")
    fixation: vector(3, "[x, y, z] the commanded fixation point, m")
    fov: vector(2, "[h, v] degrees")
    detections: optional(listof(Detection), "detection frames: the landmarks in view") = UNSET
    image: optional(Image, "image frames: the picture") = UNSET
    legend: optional(listof(LegendEntry), "image frames: the hue each landmark wears") = UNSET


class Truth(Part, kw_only=True):
    """A landmark on the table (not held) at its true centre (oracle trials only)."""
    landmark: str
    kind: Kind
    xy: vector(2, "[x, y] m")


class Commands(Part, kw_only=True):
    """Per arm, the seq of the last `arm_command` of that arm the driver has applied (-1: none yet)."""
    left: integer(-1)
    right: integer(-1)


class Observation(Part, kw_only=True):
    """One landmark seen in a frame."""
    landmark: str
    kind: Kind
    omega: vector(2, "estimated table position [x, y], m")
    geometry: vector(5, "[θg, φg, θo, φo, radius_o]: degrees ×4, m (the observation-model coordinates of Sec. 3.4.1)")
    new: doc(bool, "perception has not observed this landmark before")


class Belief(Part, kw_only=True):
    """A landmark's belief, in visual-memory order."""
    id: str
    kind: Kind
    particles: doc(Particles, "J×2 particle positions, m (float32 on the wire: memory filters in float64)")
    last_seen: doc(number(), "s")


class Candidate(Part, kw_only=True):
    """An arm's best candidate landmark and its score (Eq. 3, 5 or 7 by strategy)."""
    landmark: str
    score: number()


class DecisionArms(Part, kw_only=True):
    """Each arm's best candidate (nil: the arm had none)."""
    left: optional(Candidate) = UNSET
    right: optional(Candidate) = UNSET


class Decision(Part, kw_only=True):
    """A gaze model's decision, for the event log."""
    arms: DecisionArms
    allocated: optional(Arm, "the arm the gaze was allocated to") = UNSET
    search: optional(bool, "the fixation is a visual search") = UNSET


class ArmState(Part, kw_only=True):
    """The arm's SMDP state: pick & place's tableStatus or Johansson's targetStatus."""
    armPosition: ArmPosition
    handStatus: HandStatus
    tableStatus: optional(TableStatus, "pick & place") = UNSET
    targetStatus: optional(TargetStatus, "Johansson's task") = UNSET


class LogRecord(Part, kw_only=True):
    """One record of the trial's event log."""
    seq: integer(0, "log record number, from 0")
    t: SimTime
    source: doc(str, "left, right, gaze, world, trial")
    kind: doc(str, "start, end, fixation, decision, action, outcome, spawned, placed, fallen")
    data: doc(Open, "the record's content, by `kind` (LOG_DATA: log_start, log_action, log_outcome, "
                    "log_decision, log_fixation, log_spawned, log_world, log_end)")


# -- the event and what repeats it ------------------------------------------------------------------

EVENT_SPEC = [
    ("seq", Seq),
    ("t", SimTime),
    ("kind", doc(Literal["start", "frame", "arm", "end"],
                 "what happened: the trial's start, a fixation ended, an arm's action ended, the trial's end")),
    ("acting", listof(Arm, 2, "the arms that must answer")),
    ("arm_results", listof(ArmResult, 2, "the results of the actions that ended")),
    ("world", listof(WorldEvent, description="changes of the world since the previous event")),
    ("frame", doc(bool, "a fixation ended: the gaze must answer")),
    ("commands", Commands),
    ("truth", optional(listof(Truth), "present exactly in trials of strategy oracle (the upper bound, not in the "
                                      "paper): every landmark on the table (not held) at its true centre"), UNSET),
]
EVENT_FIELDS = tuple(f[0] for f in EVENT_SPEC)
# what beliefs repeat of the event they answer (who acts, the arms' results, their commands)
BELIEF_ECHO = ("frame", "acting", "arm_results", "commands")

EventRecord = defstruct("EventRecord", EVENT_SPEC, bases=(Part,), kw_only=True, module=__name__)
EventRecord.__doc__ = "An event's fields without its camera frame (as observations carry it on)."

# -- messages ---------------------------------------------------------------------------------------


class Message(Struct, kw_only=True, forbid_unknown_fields=True, tag_field="type", gc=False):
    """A payload: a map with `v` (the schema version) and `type` (the Struct's tag)."""
    v: Annotated[Literal[SCHEMA_VERSION], Meta(description="schema version")]


class Control(Message, tag="control", kw_only=True):
    """Orchestrator -> sim: start or stop the trial."""
    command: Literal["start", "stop"]


class RobotDescription(Part, kw_only=True):
    """The trial's robot description by content (robots/description.py)."""
    name: str
    description: typed("RobotContent", "the parsed TOML (robot_content)")
    sha256: doc(str, "the sha256 of its canonical form")


class Assign(Message, tag="assign", kw_only=True):
    """Orchestrator -> a worker: take a role in a trial."""
    trial: doc(str, "the trial id (letters, digits, _ . -)")
    role: doc(str, "sim, perception, memory, arm-left, arm-right, gaze")
    config: typed("TrialConfig", "the trial configuration (protocol/config.py TrialConfig: trial_config)")
    robot: optional(RobotDescription, "the robot description by content, so that no worker needs its file") = UNSET


class Release(Message, tag="release", kw_only=True):
    """Orchestrator -> a worker: the trial is over."""
    trial: str


class Ready(Message, tag="ready", kw_only=True):
    """A service -> orchestrator: subscribed and ready."""
    service: doc(str, "the role")
    worker: doc(str, "the worker id")


Event = defstruct("Event", [*EVENT_SPEC, ("camera", optional(Camera, "present exactly when `frame`"), UNSET)],
                  bases=(Message,), tag="event", kw_only=True, module=__name__)
Event.__doc__ = "Sim -> perception (a fixation ended) or memory (an arm's action ended): event n."


class Log(Message, tag="log", kw_only=True):
    """Sim -> orchestrator: a batch of the event log (64 records, the rest with the end record)."""
    records: listof(LogRecord, 1024)


class Summary(Message, tag="summary", kw_only=True):
    """Sim -> orchestrator: the trial's summary."""
    summary: doc(Open, "trial_id, task, strategy, seed, threshold_cm, noise, fov, objects_placed, fixations, "
                       "actions and failures per arm, sim_time_s, wall_s, status, error")


class Observations(Message, tag="observations", kw_only=True):
    """Perception -> memory: what frame event n showed, carrying event n on."""
    seq: Seq
    t: SimTime
    fixation: vector(3, "[x, y, z] m")
    observations: listof(Observation)
    event: doc(EventRecord, "the event n they answer, without its camera")


Beliefs = defstruct("Beliefs", [("seq", Seq), ("t", SimTime), *[f for k in BELIEF_ECHO for f in EVENT_SPEC if f[0] == k],
                                ("landmarks", listof(Belief, description="in visual-memory order"))],
                    bases=(Message,), tag="beliefs", kw_only=True, module=__name__)
Beliefs.__doc__ = "Memory -> arms, gaze: the beliefs after event n, repeating what the event says about who acts."


class ArmCommand(Message, tag="arm_command", kw_only=True):
    """An arm -> sim (and the model gazes): its answer to beliefs n."""
    seq: Seq
    arm: Arm
    action: Action
    landmark: optional(str) = UNSET
    target: optional(vector(2), "[x, y] where the hand should go: the belief mean of the landmark") = UNSET
    state: ArmState
    values: doc(Open, "action -> Q-MDP value (Eq. 2), nil if unavailable")
    hand_target: optional(vector(2), "[x, y] where the hand was last sent (after this command)") = UNSET
    at_object: optional(str, "the object the hand is over or going to") = UNSET
    held: optional(str, "the object in the hand") = UNSET
    p_success: optional(number(0.0), "the chosen action's success probability in Eq. (2)") = UNSET


class GazeCommand(Message, tag="gaze_command", kw_only=True):
    """The gaze -> sim: its answer to a frame's beliefs n."""
    seq: Seq
    target: vector(3, "[x, y, z] the fixation point, m")
    landmark: optional(str, "the perceptual action's landmark; nil: the home fixation or a visual search") = UNSET
    strategy: str
    decision: optional(Decision, "the models: each arm's best candidate and the arm the gaze went to") = UNSET
    search: optional(bool, "a visual search (Sec. 4.3); default false") = UNSET


class Error(Message, tag="error", kw_only=True):
    """Any service -> orchestrator: a message it rejected, or why it failed."""
    service: str
    error: doc(str, "what was wrong")
    fatal: doc(bool, "true fails the trial")
    count: integer(0, "messages that service has rejected so far")


class Results(Message, tag="results", kw_only=True):
    """Results server -> whoever asked gazelab/@results/...: the answer, or why there is none."""
    key: doc(str, "the key asked")
    ok: bool
    result: optional(Open) = UNSET
    error: optional(str, "why there is no result") = UNSET


MESSAGES: dict[str, type[Message]] = {
    c.__struct_config__.tag: c
    for c in (Control, Assign, Release, Ready, Event, Log, Summary, Observations, Beliefs, ArmCommand, GazeCommand,
              Error, Results)
}


# -- the robot description's content (robots/description.py parses it; assign.robot carries it) ------
# Unknown keys are allowed, as the parser ignores them; extends is resolved before it travels.


class Section(Struct, kw_only=True, gc=False):
    """A table of the robot description TOML."""


Pair = vector(2)
Triple = vector(3)


class RobotTable(Section, kw_only=True):
    """[table]: the table top's extent, m."""
    x: doc(Pair, "[near, far] m")
    y: doc(Pair, "[right, left] m")
    thickness: positive("m")


class RobotObjects(Section, kw_only=True):
    """[objects]: the objects and where they appear (Sec. 1.2, 3.2)."""
    diameter: positive("m")
    length: positive("m")
    mass: positive("kg")
    spawn_x: doc(Pair, "m")
    spawn_y: doc(Pair, "|y| range, m")
    min_separation: positive("m")


class RobotContainers(Section, kw_only=True):
    """[containers]: the two containers (Sec. 3.2)."""
    size: Annotated[list[positive()], Meta(min_length=3, max_length=3, description="[w, l, h] m, each > 0")]
    wall: positive("m")
    left: doc(Pair, "centre [x, y], m")
    right: doc(Pair, "centre [x, y], m")


class RobotHead(Section, kw_only=True):
    """[head]: the pan-tilt head and the camera's optical centre."""
    position: doc(Triple, "m")
    pan_limits: doc(Pair, "degrees")
    tilt_limits: doc(Pair, "degrees")
    home_fixation: doc(Pair, "the first fixation [x, y], m")


FovAngle = Annotated[Annotated[int, Meta(gt=0, lt=180)] | Annotated[float, Meta(gt=0.0, lt=180.0)],
                     Meta(description="degrees, in (0, 180)")]


class RobotCamera(Section, kw_only=True):
    """[camera]: the pinhole camera (robots/camera.py)."""
    width: positive("pixels")
    height: positive("pixels")
    fov: Annotated[list[FovAngle], Meta(min_length=2, max_length=2, description="[h, v] the widest, degrees")]
    max_zoom: optional(positive("the narrowest fov is fov / max_zoom (default 10)")) = UNSET


class RobotPerception(Section, kw_only=True):
    """[perception]: the triangulation's noise (Sec. 3.4.1)."""
    odometry_sd_deg: number(0.0, "degrees")
    acuity_sd_deg: number(0.0, "degrees")
    acuity_knee_deg: positive("degrees")


class RobotArm(Section, kw_only=True):
    """[arms.left], [arms.right]."""
    home: doc(Triple, "the hand's rest [x, y, z], m")
    reach_y: doc(Pair, "the y range of landmarks it reaches, m")
    container: optional(str, "its container's id (default container-<side>)") = UNSET


class RobotArms(Section, kw_only=True):
    left: RobotArm
    right: RobotArm


class RobotHand(Section, kw_only=True):
    """[hand]."""
    radius: positive("m")
    hover_height: positive("m")
    grasp_clearance: doc(number(), "m")
    controller_sd: doc(number(), "m")
    threshold_floor: positive("m (Sec. 3.1)")


MeanSd = Annotated[list[number(0.0)], Meta(min_length=2, max_length=2,
                                           description="[mean > 0, sd >= 0] seconds (Sec. 3.1)")]
RobotActions = defstruct("RobotActions", [*[(a, MeanSd) for a in get_args(Action)[:6]],
                                          ("min_duration", positive("s, the shortest drawn duration"))],
                         bases=(Section,), kw_only=True, module=__name__)
RobotActions.__doc__ = "[actions]: each action's duration (mean, sd), s (Sec. 3.1)."


class RobotGaze(Section, kw_only=True):
    """[gaze]: a fixation's cost (Sec. 5.3)."""
    saccade: positive("s")
    decision: positive("s")


class RobotPhysics(Section, kw_only=True):
    """[physics]."""
    rate_hz: positive("steps per simulated second")
    fall_z: doc(number(), "m: an object below this has fallen")


class RobotContent(Section, kw_only=True):
    """A robot description's content (robots/gazebot.toml; `extends` already resolved)."""
    name: optional(str, "default robot") = UNSET
    version: optional(integer(0)) = UNSET
    table: RobotTable
    objects: RobotObjects
    containers: RobotContainers
    head: RobotHead
    camera: RobotCamera
    perception: RobotPerception
    arms: RobotArms
    hand: RobotHand
    actions: RobotActions
    gaze: RobotGaze
    physics: RobotPhysics


# -- a log record's data, by kind (the score is computed from these: orchestrator/measures) -----------

Nullable = lambda typ, d=None: Annotated[typ | None, Meta(description=d)]   # noqa: E731 - required, may be nil


class LogStart(Part, kw_only=True):
    """kind start (source trial): the trial's configuration and robot."""
    config: typed("TrialConfig", "the TrialConfig (trial_config)")
    robot_sha256: doc(str, "the hash of the robot description the trial ran with")


class LogAction(Part, kw_only=True):
    """kind action (source left | right): an action started as commanded."""
    action: Action
    landmark: Nullable(str)
    target: Nullable(vector(2), "[x, y] m")
    duration: number(0.0, "s, drawn from the description's Gaussian")
    state: ArmState
    p_success: Nullable(number(0.0))


class LogOutcome(Part, kw_only=True):
    """kind outcome (source left | right): an action's end."""
    action: Action
    outcome: Literal["success", "failure"]
    arm_position: ArmPosition
    hand_status: HandStatus
    landmark: optional(str) = UNSET
    offset_m: optional(number(0.0), "m") = UNSET
    target_status: optional(TargetStatus, "Johansson's task") = UNSET
    event: optional(str, "Johansson's task: grasped, lifted, touched, replaced, released, dropped") = UNSET


class LogDecision(Part, kw_only=True):
    """kind decision (source gaze): a gaze model's decision (gaze_command.decision) and its landmark."""
    arms: DecisionArms
    allocated: optional(Arm) = UNSET
    search: optional(bool) = UNSET
    landmark: Nullable(str)


class LogFixation(Part, kw_only=True):
    """kind fixation (source gaze): a fixation ended (one per camera frame)."""
    landmark: Nullable(str, "the commanded landmark; nil: home or a search")
    target: vector(3, "[x, y, z] m")
    seen: listof(str, description="the landmarks the frame showed")
    search: optional(bool) = UNSET


class LogSpawned(Part, kw_only=True):
    """kind spawned (source world): an object appeared."""
    landmark: str
    xy: vector(2, "[x, y] m")


class LogWorld(Part, kw_only=True):
    """kind placed | fallen | lifted | set_down | replaced (source world): a change of the world."""
    t: SimTime
    kind: WorldKind
    landmark: str
    container: optional(str) = UNSET


class PerArm(Part, kw_only=True):
    left: integer(0)
    right: integer(0)


class LogEnd(Part, kw_only=True):
    """kind end (source trial): the driver's summary but wall_s; the orchestrator adds the score
    (objects_placed ... failures, orchestrator/measures/scoring.py) to the stored record."""
    trial_id: str
    task: str
    strategy: str
    seed: integer(0)
    threshold_cm: number(0.0)
    noise: number(0.0)
    fov: doc(str, "HxV")
    visual_search: Literal["on", "off"]
    sim_time_s: SimTime
    events: integer(0)
    status: doc(str, "completed, failed, stopped")
    error: Nullable(str)
    task_done: optional(bool, "a task with an end of its own (Johansson's)") = UNSET
    objects_placed: optional(integer(0)) = UNSET
    objects_fallen: optional(integer(0)) = UNSET
    objects_spawned: optional(integer(0)) = UNSET
    fixations: optional(integer(0)) = UNSET
    actions: optional(PerArm) = UNSET
    failures: optional(PerArm) = UNSET


LOG_DATA: dict[str, type[Part]] = {
    "start": LogStart, "end": LogEnd, "action": LogAction, "outcome": LogOutcome, "decision": LogDecision,
    "fixation": LogFixation, "spawned": LogSpawned,
    **{k: LogWorld for k in WORLD_KINDS if k != "spawned"},
}

# -- rules across fields that the types cannot say (PROTOCOL.md's notes), as JSON Schema ---------------
# protocol/document.py adds them to the exported definitions; the services check them in code

_PRESENT = {"required": ["camera"]}
RULES: dict[str, list[dict]] = {
    "Event": [{"if": {"properties": {"frame": {"const": True}}, "required": ["frame"]},
               "then": {"required": ["camera"], "properties": {"camera": {"type": "object"}}},
               "else": {"not": {"required": ["camera"]}, "$comment": "camera is present exactly when frame"}}],
    "Camera": [{"oneOf": [
        {"required": ["detections"], "properties": {"detections": {"type": "array"}},
         "not": {"anyOf": [{"required": ["image"]}, {"required": ["legend"]}]}},
        {"required": ["image", "legend"], "properties": {"image": {"type": "object"}, "legend": {"type": "array"}},
         "not": {"required": ["detections"]}}],
        "$comment": "a detection frame has detections and no image; an image frame image and legend, no detections"}],
    "LogRecord": [{"if": {"properties": {"kind": {"const": kind}}, "required": ["kind"]},
                   "then": {"properties": {"data": {"$ref": f"#/$defs/{cls.__name__}"}}}}
                  for kind, cls in LOG_DATA.items()],
}
RULE_ENUMS = {"LogRecord": {"kind": list(LOG_DATA)}}      # what a field may hold, in the export only
EXPORTED_PARTS = (RobotContent, *dict.fromkeys(LOG_DATA.values()))
