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


def doc(typ, description: str):
    return Annotated[typ, Meta(description=description)]


# A map whose content is the receiver's business (a trial config, a summary, a log record's data):
# any values, but string keys at every depth, as in JSON (codec.receive checks the nested keys).
Open = dict[str, Any]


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
    data: doc(Open, "the record's content (a fixation's: landmark, target, seen, search; an action's: "
                    "action, landmark, target, duration, state, p_success)")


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
    description: doc(Open, "the parsed TOML")
    sha256: doc(str, "the sha256 of its canonical form")


class Assign(Message, tag="assign", kw_only=True):
    """Orchestrator -> a worker: take a role in a trial."""
    trial: doc(str, "the trial id (letters, digits, _ . -)")
    role: doc(str, "sim, perception, memory, arm-left, arm-right, gaze")
    config: doc(Open, "the trial configuration (protocol/config.py TrialConfig fields)")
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
