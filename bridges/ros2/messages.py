"""gazelab's messages as standard ROS 2 (Jazzy) messages, serialised as CDR by rosbags.

Which gazelab message becomes which ROS 2 topic and type (docs/ros2.md has the table). Topic names
are under `/<namespace>/<trial>/`, the trial id made a ROS 2 name token (rmw_zenoh.ros_token):

| gazelab | ROS 2 topic (after /gazelab/<trial>) | type |
|---|---|---|
| `sim/event/*` with an image frame | `camera/image/compressed` | sensor_msgs/msg/CompressedImage (format "png") |
| `sim/event/*` with any frame | `head/joint_states` | sensor_msgs/msg/JointState (head_pan, head_tilt, rad) |
| `gaze/command` | `gaze/target` | geometry_msgs/msg/PointStamped (the fixation target, m) |
| `memory/beliefs/*` | `memory/beliefs` | visualization_msgs/msg/MarkerArray (one POINTS marker of particles per landmark) |
| `arm/<side>/command` | `arm/<side>/action` | std_msgs/msg/String (the action, Sec. 3.1) |
| `arm/<side>/command` with a target | `arm/<side>/target` | geometry_msgs/msg/PointStamped (where the hand goes, z = 0) |

Stamps are trial time (sim seconds, or wall seconds since the start on the wall clock), frame
`gazelab_robot`: gazelab's robot frame (x forward, y left, z up, z = 0 on the table top; PROTOCOL.md).

Type hashes are RIHS01 (REP 2011: the SHA-256 of the type description's canonical JSON),
computed by rosbags (`Typestore.hash_rihs01`) from its copy of Jazzy's message definitions;
tests/bridges/test_ros2_messages.py checks them against the value rmw_zenoh's design document
prints for std_msgs/msg/String and against the hashes ROS 2 Jazzy installations report.
"""
from __future__ import annotations

import math
import zlib
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np
from rosbags.typesys import Stores, get_typestore

FRAME_ID = "gazelab_robot"
HEAD_JOINTS = ("head_pan", "head_tilt")
STRING = "std_msgs/msg/String"
POINT_STAMPED = "geometry_msgs/msg/PointStamped"
COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
JOINT_STATE = "sensor_msgs/msg/JointState"
MARKER_ARRAY = "visualization_msgs/msg/MarkerArray"
TYPES = (STRING, POINT_STAMPED, COMPRESSED_IMAGE, JOINT_STATE, MARKER_ARRAY)
MARKER_POINTS, MARKER_DELETEALL, MARKER_ADD = 8, 3, 0
PARTICLE_SIZE_M = 0.005
# a colour per landmark kind (RGBA), so RViz tells the clouds apart
KIND_COLOURS = {"object": (0.95, 0.55, 0.1), "container": (0.2, 0.5, 0.95), "grasp_site": (0.9, 0.2, 0.2),
                "bar_tip": (0.9, 0.2, 0.9), "obstacle": (0.5, 0.5, 0.5), "target": (0.2, 0.8, 0.3),
                "support": (0.8, 0.8, 0.2)}


@lru_cache(maxsize=1)
def typestore():
    """rosbags' store of ROS 2 Jazzy's message definitions."""
    return get_typestore(Stores.ROS2_JAZZY)


@lru_cache(maxsize=None)
def type_hash(ros_type: str) -> str:
    """RIHS01_<sha256 hex> of a ROS 2 type (REP 2011), as `ros2 topic info -v` shows it."""
    return typestore().hash_rihs01(ros_type)


def serialize(msg: Any, ros_type: str) -> bytes:
    """CDR (little-endian, with its 4-byte encapsulation header), as rmw_zenoh carries a sample."""
    return bytes(typestore().serialize_cdr(msg, ros_type))


def deserialize(data: bytes, ros_type: str) -> Any:
    return typestore().deserialize_cdr(bytes(data), ros_type)


@dataclass(frozen=True)
class Out:
    """One ROS 2 sample to publish: its topic under the trial's namespace, its type, the message."""
    topic: str          # relative, e.g. "gaze/target"
    ros_type: str
    msg: Any


def _t(name: str):
    return typestore().types[name]


def stamp(t: float):
    sec = math.floor(t)
    return _t("builtin_interfaces/msg/Time")(sec=int(sec), nanosec=min(int(round((t - sec) * 1e9)), 999_999_999))


def header(t: float):
    return _t("std_msgs/msg/Header")(stamp=stamp(t), frame_id=FRAME_ID)


def point_stamped(t: float, xyz) -> Any:
    x, y, z = (float(v) for v in xyz)
    return _t(POINT_STAMPED)(header=header(t), point=_t("geometry_msgs/msg/Point")(x=x, y=y, z=z))


def from_event(ev: dict) -> list[Out]:
    """A frame event: the head's pan and tilt, and an image frame's picture."""
    cam = ev.get("camera")
    if not ev.get("frame") or not cam:
        return []
    out = [Out("head/joint_states", JOINT_STATE, _t(JOINT_STATE)(
        header=header(ev["t"]), name=list(HEAD_JOINTS),
        position=np.array([math.radians(cam["pan"]), math.radians(cam["tilt"])], dtype=np.float64),
        velocity=np.zeros(0, dtype=np.float64), effort=np.zeros(0, dtype=np.float64)))]
    if cam.get("image"):
        img = cam["image"]
        out.append(Out("camera/image/compressed", COMPRESSED_IMAGE, _t(COMPRESSED_IMAGE)(
            header=header(ev["t"]), format=img["encoding"], data=np.frombuffer(img["data"], dtype=np.uint8))))
    return out


def from_gaze_command(cmd: dict, t: float) -> list[Out]:
    """The fixation target the gaze chose (Sec. 3.5), at the time of the event it answers."""
    return [Out("gaze/target", POINT_STAMPED, point_stamped(t, cmd["target"]))]


def from_arm_command(cmd: dict, t: float) -> list[Out]:
    """An arm's chosen action (Sec. 3.1, 3.4.2) and, if it has one, where the hand goes."""
    side = cmd["arm"]
    out = [Out(f"arm/{side}/action", STRING, _t(STRING)(data=cmd["action"]))]
    if cmd.get("target") is not None:
        x, y = cmd["target"]
        out.append(Out(f"arm/{side}/target", POINT_STAMPED, point_stamped(t, (x, y, 0.0))))
    return out


def marker_id(landmark: str) -> int:
    """A landmark's marker id, the same in every message (int32, >= 0)."""
    return zlib.crc32(landmark.encode()) & 0x7FFFFFFF


def _marker(t: float, ns: str, mid: int, action: int, points=(), colour=(1.0, 1.0, 1.0)):
    T = typestore().types
    P, C = T["geometry_msgs/msg/Point"], T["std_msgs/msg/ColorRGBA"]
    return T["visualization_msgs/msg/Marker"](
        header=header(t), ns=ns, id=mid, type=MARKER_POINTS, action=action,
        pose=T["geometry_msgs/msg/Pose"](position=P(x=0.0, y=0.0, z=0.0),
                                         orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)),
        scale=T["geometry_msgs/msg/Vector3"](x=PARTICLE_SIZE_M, y=PARTICLE_SIZE_M, z=0.0),
        color=C(r=colour[0], g=colour[1], b=colour[2], a=1.0),
        lifetime=T["builtin_interfaces/msg/Duration"](sec=0, nanosec=0), frame_locked=False,
        points=[P(x=float(x), y=float(y), z=0.0) for x, y in points], colors=[],
        texture_resource="", texture=T[COMPRESSED_IMAGE](header=header(t), format="", data=np.zeros(0, np.uint8)),
        uv_coordinates=[], text="", mesh_resource="",
        mesh_file=T["visualization_msgs/msg/MeshFile"](filename="", data=np.zeros(0, np.uint8)),
        mesh_use_embedded_materials=False)


def from_beliefs(b: dict) -> list[Out]:
    """The visual memory (Sec. 3.2) as particle clouds: a DELETEALL (a landmark placed or fallen
    goes from the picture), then per landmark a POINTS marker, its namespace the landmark's id."""
    markers = [_marker(b["t"], "", 0, MARKER_DELETEALL)]
    for lm in b["landmarks"]:
        markers.append(_marker(b["t"], lm["id"], marker_id(lm["id"]), MARKER_ADD, np.asarray(lm["particles"]),
                               KIND_COLOURS.get(lm["kind"], (1.0, 1.0, 1.0))))
    return [Out("memory/beliefs", MARKER_ARRAY, _t(MARKER_ARRAY)(markers=markers))]
