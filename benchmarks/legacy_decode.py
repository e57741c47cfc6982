"""The receipt path this repo had before the typed msgspec schemas (protocol/ before issue 11):
msgpack-python's unpackb with the array extension hook, then a hand-written Python validator.

Kept only so that benchmarks/decode.py can print the old path beside the new one; nothing in
gazelab imports it. Its rules are the ones protocol/schema.py now states as types.
"""
from __future__ import annotations

import math
import reprlib
from typing import Any, Callable

import msgpack
import numpy as np

SCHEMA_VERSION = 2

ARMS = ("left", "right")
ACTIONS = ("moveToObject", "moveToTable", "moveToContainer", "graspObject", "releaseObject", "noAction")
ARM_POSITIONS = ("onObject", "onTable", "onContainer", "outsideTable")
HAND_STATUS = ("grasping", "empty")
TABLE_STATUS = ("objectsOnTable", "empty")
KINDS = ("object", "container")


class InvalidMessage(ValueError):
    """A payload that does not match its schema; str() says which field and why."""


Check = Callable[[Any, Any], None]
# A check's second argument is where the value sits: the message type, or (parent, field name)
# or (parent, list index). It is spelt out ("event.camera.detections[0].u") only on failure:
# building the string for every field of every message cost more than the checks themselves.


def _path(p) -> str:
    if not isinstance(p, tuple):
        return str(p)
    parent, k = p
    return f"{_path(parent)}[{k}]" if isinstance(k, int) else f"{_path(parent)}.{k}"


_SHOW = reprlib.Repr()
_SHOW.maxstring = _SHOW.maxother = 60


def show(x) -> str:
    """A bounded repr for error messages: a 64 MB field must not make a 256 MB report."""
    if isinstance(x, (bytes, bytearray)) and len(x) > 60:     # reprlib would repr it whole first
        return f"{x[:60]!r}..."
    return _SHOW.repr(x)


def _fail(path, why: str):
    raise InvalidMessage(f"{_path(path)}: {why}")


def integer(lo: int | None = 0) -> Check:
    def check(x, p):
        if not isinstance(x, int) or isinstance(x, bool):
            _fail(p, f"expected an integer, got {type(x).__name__}")
        if lo is not None and x < lo:
            _fail(p, f"must be >= {lo}, got {x}")
    return check


def number(lo: float | None = None) -> Check:
    def check(x, p):
        if not isinstance(x, (int, float)) or isinstance(x, bool) or not math.isfinite(x):
            _fail(p, f"expected a finite number, got {show(x)}")
        if lo is not None and x < lo:
            _fail(p, f"must be >= {lo}, got {x}")
    return check


def text(choices: tuple[str, ...] | None = None) -> Check:
    def check(x, p):
        if not isinstance(x, str):
            _fail(p, f"expected a string, got {type(x).__name__}")
        if choices is not None and x not in choices:
            _fail(p, f"{show(x)} is not one of {', '.join(choices)}")
    return check


def boolean(x, p):
    if not isinstance(x, bool):
        _fail(p, f"expected true/false, got {show(x)}")


def optional(inner: Check) -> Check:
    def check(x, p):
        if x is not None:
            inner(x, p)
    check.optional = True
    return check


def vector(n: int) -> Check:
    element = number()

    def check(x, p):
        if not isinstance(x, (list, tuple)) or len(x) != n:
            _fail(p, f"expected a list of {n} numbers")
        for i, v in enumerate(x):
            element(v, (p, i))
    return check


def array(ndim: int, last: int | None = None) -> Check:
    def check(x, p):
        if not isinstance(x, np.ndarray) or x.dtype.kind != "f":
            _fail(p, "expected a float array")
        if x.ndim != ndim or (last is not None and x.shape[-1] != last):
            _fail(p, f"expected an array of {ndim} axes{'' if last is None else f' ending in {last}'}, got shape {x.shape}")
        if not np.isfinite(x).all():
            _fail(p, "array holds non-finite values")
    return check


def listof(inner: Check, max_len: int = 10_000) -> Check:
    def check(x, p):
        if not isinstance(x, list):
            _fail(p, f"expected a list, got {type(x).__name__}")
        if len(x) > max_len:
            _fail(p, f"list longer than {max_len}")
        for i, v in enumerate(x):
            inner(v, (p, i))
    return check


def mapping(fields: dict[str, Check], extra: bool = False) -> Check:
    allowed = frozenset(fields)

    def check(x, p):
        if not isinstance(x, dict):
            _fail(p, f"expected a map, got {type(x).__name__}")
        for k, c in fields.items():
            if k not in x:
                if getattr(c, "optional", False):
                    continue
                _fail((p, k), "missing")
            c(x[k], (p, k))
        if not extra and not x.keys() <= allowed:
            unknown = sorted(map(str, set(x) - allowed))
            more = f" and {len(unknown) - 5} more" if len(unknown) > 5 else ""
            _fail(p, f"unknown field(s) {', '.join(map(show, unknown[:5]))}{more}")
    return check


def anymap(x, p):
    if not isinstance(x, dict):
        _fail(p, f"expected a map, got {type(x).__name__}")


ARM_RESULT = mapping({
    "arm": text(ARMS), "action": text(ACTIONS), "outcome": text(("success", "failure")),
    "arm_position": text(ARM_POSITIONS), "hand_status": text(HAND_STATUS),
    "landmark": optional(text()), "offset_m": optional(number(0.0)),
})
WORLD_EVENT = mapping({"t": number(0.0), "kind": text(("placed", "fallen", "spawned")),
                       "landmark": text(), "container": optional(text())})
DETECTION = mapping({"landmark": text(), "kind": text(KINDS), "u": number(), "v": number()})
OBSERVATION = mapping({"landmark": text(), "kind": text(KINDS), "omega": vector(2),
                       "geometry": vector(5), "new": boolean})
BELIEF = mapping({"id": text(), "kind": text(KINDS), "particles": array(2, 2), "last_seen": number()})

# a gaze model's decision, for the event log: each arm's best candidate and its score (Eq. 3, 5 or
# 7 by strategy; null: the arm had no candidate) and the arm the gaze was allocated to
CANDIDATE = mapping({"landmark": text(), "score": number()})
DECISION = mapping({"arms": mapping({a: optional(CANDIDATE) for a in ARMS}), "allocated": optional(text(ARMS)),
                    "search": optional(boolean)})

# the camera frame of a fixation's end: the head's odometry, the commanded fixation point and
# the landmarks in view as pixel centroids
CAMERA = mapping({"pan": number(), "tilt": number(), "fixation": vector(3), "fov": vector(2),
                  "detections": listof(DETECTION)})
EVENT_FIELDS = {"seq": integer(), "t": number(0.0), "kind": text(("start", "frame", "arm", "end")),
                "acting": listof(text(ARMS), 2), "arm_results": listof(ARM_RESULT, 2),
                "world": listof(WORLD_EVENT), "frame": boolean,
                # per arm, the seq of the last arm_command the sim has applied (-1: none yet)
                "commands": mapping({a: integer(-1) for a in ARMS}),
                # oracle trials only: every landmark on the table (not held) at its true centre
                "truth": optional(listof(mapping({"landmark": text(), "kind": text(KINDS), "xy": vector(2)})))}
# what beliefs repeat of the event they answer (who acts, the arms' results, their commands)
BELIEF_ECHO = ("frame", "acting", "arm_results", "commands")

LOG_RECORD = mapping({"seq": integer(), "t": number(0.0), "source": text(), "kind": text(), "data": anymap})

_HEAD = {"v": integer(1), "type": text()}

SCHEMAS: dict[str, Check] = {
    # orchestrator -> services
    "control": mapping({**_HEAD, "command": text(("start", "stop"))}),
    "assign": mapping({**_HEAD, "trial": text(), "role": text(), "config": anymap}),
    "release": mapping({**_HEAD, "trial": text()}),
    "ready": mapping({**_HEAD, "service": text(), "worker": text()}),
    # simulator
    "event": mapping({**_HEAD, **EVENT_FIELDS, "camera": optional(CAMERA)}),
    "log": mapping({**_HEAD, "records": listof(LOG_RECORD, 1024)}),
    "summary": mapping({**_HEAD, "summary": anymap}),
    # perception, memory, arms, gaze
    "observations": mapping({**_HEAD, "seq": integer(), "t": number(0.0), "fixation": vector(3),
                             "observations": listof(OBSERVATION), "event": mapping(EVENT_FIELDS)}),
    "beliefs": mapping({**_HEAD, "seq": integer(), "t": number(0.0),
                        **{k: EVENT_FIELDS[k] for k in BELIEF_ECHO}, "landmarks": listof(BELIEF)}),
    "arm_command": mapping({**_HEAD, "seq": integer(), "arm": text(ARMS), "action": text(ACTIONS),
                            "landmark": optional(text()), "target": optional(vector(2)),
                            "state": mapping({"armPosition": text(ARM_POSITIONS), "handStatus": text(HAND_STATUS),
                                              "tableStatus": text(TABLE_STATUS)}),
                            "values": anymap, "hand_target": optional(vector(2)), "at_object": optional(text()),
                            "held": optional(text()), "p_success": optional(number(0.0))}),
    "gaze_command": mapping({**_HEAD, "seq": integer(), "target": vector(3), "landmark": optional(text()),
                             "strategy": text(), "decision": optional(DECISION), "search": optional(boolean)}),
    "error": mapping({**_HEAD, "service": text(), "error": text(), "fatal": boolean, "count": integer()}),
    # results server -> whoever asked gazelab/@results/...: the answer, or why there is none
    "results": mapping({**_HEAD, "key": text(), "ok": boolean, "result": optional(anymap), "error": optional(text())}),
}


def make(type_: str, **fields) -> dict:
    """A message of the given type with the current schema version."""
    return {"v": SCHEMA_VERSION, "type": type_, **fields}


def validate(msg: Any, expected: str | tuple[str, ...]) -> dict:
    """Check a decoded payload; returns it, or raises InvalidMessage saying what was wrong."""
    if not isinstance(msg, dict):
        raise InvalidMessage(f"payload must be a map, got {type(msg).__name__}")
    v = msg.get("v")
    # type first: an array compared with == gives an array, whose truth value raises ValueError
    if not isinstance(v, int) or isinstance(v, bool) or v != SCHEMA_VERSION:
        raise InvalidMessage(f"schema version {show(v)} not supported (this build speaks v{SCHEMA_VERSION})")
    typ = msg.get("type")
    allowed = (expected,) if isinstance(expected, str) else expected
    if not isinstance(typ, str) or typ not in allowed:
        raise InvalidMessage(f"message type {show(typ)} where {' or '.join(allowed)} was expected")
    SCHEMAS[typ](msg, typ)
    return msg


# -- the old codec (protocol/codec.py) --------------------------------------------------------
NDARRAY_EXT = 1
_ALLOWED = {s: np.dtype(s) for s in ("<f8", "<f4", "<i8", "<i4", "<u8", "<u4", "|u1", "|i1", "|b1", "<i2", "<u2")}


class DecodeError(ValueError):
    """Bytes that are not a gazelab payload."""


def _default(obj):
    if isinstance(obj, np.ndarray):
        arr = np.ascontiguousarray(obj)
        dt = arr.dtype.newbyteorder("<") if arr.dtype.byteorder == ">" else arr.dtype
        arr = arr.astype(dt, copy=False)
        return msgpack.ExtType(NDARRAY_EXT, msgpack.packb([dt.str, list(arr.shape), arr.tobytes()]))
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"cannot encode {type(obj).__name__}")


def _ext_hook(code, data):
    if code != NDARRAY_EXT:
        raise DecodeError(f"unknown msgpack extension type {code}")
    try:
        dtype, shape, raw = msgpack.unpackb(data)
    except Exception as e:  # noqa: BLE001 - any failure here is a malformed payload
        raise DecodeError(f"malformed array extension: {e}") from None
    dt = _ALLOWED.get(dtype) if isinstance(dtype, str) else None
    if dt is None:
        raise DecodeError(f"array dtype {show(dtype)} not allowed")
    if not (isinstance(shape, list) and all(isinstance(s, int) and s >= 0 for s in shape)):
        raise DecodeError(f"bad array shape {show(shape)}")
    if not isinstance(raw, bytes):
        raise DecodeError(f"array data must be bytes, got {type(raw).__name__}")
    if math.prod(shape) * dt.itemsize != len(raw):
        raise DecodeError(f"array of shape {shape} and dtype {dtype} does not fit {len(raw)} bytes")
    return np.frombuffer(raw, dtype=dt).reshape(shape).copy()


def encode(msg: dict) -> bytes:
    return msgpack.packb(msg, default=_default, use_bin_type=True)


def decode(data: bytes) -> dict:
    try:
        msg = msgpack.unpackb(bytes(data), ext_hook=_ext_hook, raw=False, strict_map_key=True)
    except DecodeError:
        raise
    except Exception as e:  # noqa: BLE001
        raise DecodeError(f"not msgpack: {e}") from None
    if not isinstance(msg, dict):
        raise DecodeError(f"payload must be a map, got {type(msg).__name__}")
    return msg


def receive(data: bytes, expected: str) -> dict:
    """The old receipt path: decode, then validate."""
    return validate(decode(data), expected)
