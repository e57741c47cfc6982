"""The robot description: geometry, head and camera, reach regions, timings (docs/architecture.md, 'Robots').

Loaded from TOML into frozen dataclasses and validated here, at the edge, so the rest of the
code can trust it. Units: metres, degrees, seconds; robot frame (x forward, y left, z up,
z = 0 on the table top).
"""
from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import os
import tomllib
from dataclasses import dataclass, field
from importlib.metadata import entry_points
from pathlib import Path

from robots.errors import DescriptionError, ModelMismatch  # noqa: F401 - spelled robots.description.* by their users
from robots.tasks import landmark_height as task_landmark_height

DEFAULT_ROBOT = Path(__file__).with_name("gazebot.toml")
ROBOTS_DIR = DEFAULT_ROBOT.parent

ACTIONS = ("moveToObject", "moveToTable", "moveToContainer", "graspObject", "releaseObject", "noAction")


@dataclass(frozen=True)
class Table:
    x: tuple[float, float]
    y: tuple[float, float]
    thickness: float


@dataclass(frozen=True)
class Objects:
    diameter: float
    length: float
    mass: float
    spawn_x: tuple[float, float]
    spawn_y: tuple[float, float]
    min_separation: float


@dataclass(frozen=True)
class Containers:
    size: tuple[float, float, float]
    wall: float
    left: tuple[float, float]
    right: tuple[float, float]


@dataclass(frozen=True)
class Head:
    position: tuple[float, float, float]
    pan_limits: tuple[float, float]
    tilt_limits: tuple[float, float]
    home_fixation: tuple[float, float]


@dataclass(frozen=True)
class Camera:
    width: int
    height: int
    fov: tuple[float, float]           # the widest field of view (the lens zoomed out), degrees
    max_zoom: float = 10.0             # the narrowest is fov / max_zoom

    def fov_range(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """(narrowest, widest) field of view the camera can take, (h, v) degrees each."""
        return (self.fov[0] / self.max_zoom, self.fov[1] / self.max_zoom), self.fov


@dataclass(frozen=True)
class Perception:
    """The triangulation's noise (Sec. 3.4.1), degrees: odometry per frame, acuity per detection at
    the centre of view, and the eccentricity where acuity starts to fall off (Sec. 2.1)."""
    odometry_sd_deg: float
    acuity_sd_deg: float
    acuity_knee_deg: float


@dataclass(frozen=True)
class Arm:
    name: str
    home: tuple[float, float, float]
    reach_y: tuple[float, float]
    container: str

    def reaches(self, xy) -> bool:
        """Whether a landmark at table position xy is within this arm's reach region."""
        return self.reach_y[0] <= float(xy[1]) <= self.reach_y[1]


@dataclass(frozen=True)
class Hand:
    radius: float
    hover_height: float
    grasp_clearance: float
    controller_sd: float
    threshold_floor: float


@dataclass(frozen=True)
class Robot:
    name: str
    version: int
    table: Table
    objects: Objects
    containers: Containers
    head: Head
    camera: Camera
    perception: Perception
    arms: dict[str, Arm]
    hand: Hand
    actions: dict[str, tuple[float, float]]   # Sec. 3.1: action -> (mean, sd) seconds
    min_duration: float
    saccade: float                             # Sec. 5.3
    decision: float                            # Sec. 5.3
    physics_rate_hz: int
    fall_z: float
    # the description as content: the parsed TOML (what an assignment carries) and its hash
    raw: dict = field(default_factory=dict, compare=False, repr=False)
    sha256: str = ""

    @property
    def fixation_cost(self) -> float:
        """Sim seconds one fixation takes: deciding where to look, then the saccade (Sec. 5.3)."""
        return self.decision + self.saccade

    @property
    def container_catch_radius(self) -> float:
        """How far (m) from a container's centre an object's centre can be let go and be counted in:
        the inner half-width (10 cm box, 5 mm walls: 4.5 cm), the footprint `placed` is judged on.
        Measured in the simulator (tests/drivers/test_world.py): released 4.5 cm off centre it tips in,
        5 cm off it rests on the wall."""
        return min(self.containers.size[:2]) / 2 - self.containers.wall

    def reach_radius(self, kind: str, threshold_m: float, container_reach: str) -> float:
        """The offset (m) within which a reach of that landmark kind succeeds in Q-MDP (Eq. 2):
        the threshold, or for a container under container_reach = "physics" its catch radius."""
        return self.container_catch_radius if kind == "container" and container_reach == "physics" else threshold_m

    def landmark_height(self, kind: str) -> float:
        """Height of a landmark's centre above the table top (objects stand, containers rest); a
        task's own landmark kinds (Johansson's g, b, o, t, s) from its task description (robots/tasks)."""
        if kind == "object":
            return self.objects.length / 2
        if kind == "container":
            return self.containers.size[2] / 2
        h = task_landmark_height(kind)
        if h is None:
            raise KeyError(f"no landmark kind {kind!r}: object, container or a task's landmark")
        return h


def _pair(d: dict, key: str, where: str) -> tuple[float, float]:
    v = d.get(key)
    if not (isinstance(v, list) and len(v) == 2 and all(isinstance(x, (int, float)) for x in v)):
        raise DescriptionError(f"{where}.{key} must be a list of two numbers, got {v!r}")
    return (float(v[0]), float(v[1]))


def _num(d: dict, key: str, where: str, positive: bool = True) -> float:
    v = d.get(key)
    if not isinstance(v, (int, float)) or isinstance(v, bool):
        raise DescriptionError(f"{where}.{key} must be a number, got {v!r}")
    if positive and v <= 0:
        raise DescriptionError(f"{where}.{key} must be > 0, got {v!r}")
    return float(v)


def _sd(d: dict, key: str, where: str) -> float:
    v = _num(d, key, where, positive=False)
    if v < 0:
        raise DescriptionError(f"{where}.{key} must be >= 0, got {v!r}")
    return v


def shipped_robots() -> tuple[str, ...]:
    """The names of the robot descriptions shipped in robots/."""
    return tuple(sorted(p.stem for p in ROBOTS_DIR.glob("*.toml")))


ROBOTS_GROUP = "gazelab.robots"
"""The entry point group through which a package makes its robot description known by name:
`myrobot = "myrobot:DESCRIPTION"`, the object a path (str or Path) to its TOML file, or a
function that returns one (docs/robot-driver.md)."""


@functools.lru_cache(maxsize=1)
def _registered() -> dict:
    return {ep.name: ep for ep in entry_points(group=ROBOTS_GROUP)}


def registered_robots() -> tuple[str, ...]:
    """The names of the robot descriptions installed packages register (entry point group gazelab.robots)."""
    return tuple(sorted(set(_registered()) - set(shipped_robots())))


def is_path(name: str) -> bool:
    """Whether a trial's `robot` is a path to a description file rather than a name."""
    return name.endswith(".toml") or "/" in name or os.sep in name


def robot_file(name: str = "") -> Path:
    """The file of a robot description: a shipped one by name ("" = gazebot), one a package
    registers by name, or a path to a TOML file."""
    name = name or DEFAULT_ROBOT.stem
    if name in shipped_robots():
        return ROBOTS_DIR / f"{name}.toml"
    ep = _registered().get(name)
    if ep is not None:
        try:
            got = ep.load()
            got = got() if callable(got) else got
        except Exception as e:  # noqa: BLE001 - a broken package: say which and why
            raise DescriptionError(f"robot {name!r} (entry point {ep.value} in {ROBOTS_GROUP}) does not load: {e}") from None
        if not isinstance(got, (str, Path)):
            raise DescriptionError(f"robot {name!r}: entry point {ep.value} must give the path of its TOML file, "
                                   f"got {type(got).__name__}")
        return Path(got)
    if is_path(name):
        path = Path(name).expanduser()
        if not path.is_file():
            raise DescriptionError(f"robot description {path} does not exist")
        return path
    have = ", ".join(shipped_robots() + registered_robots())
    raise DescriptionError(f"unknown robot {name!r}; robot descriptions: {have} (shipped or registered by a package "
                           f"in {ROBOTS_GROUP}), or give the path of a .toml file")


def shipped_robot(name: str = "") -> Path:
    """The file of a robot description by name or path ("" = the default, gazebot): `robot_file`."""
    return robot_file(name)


_RECEIVED: dict[str, Robot] = {}      # descriptions this process was sent by content, by name


def known_robots() -> tuple[str, ...]:
    """The robot names a trial may use here: the shipped ones, those packages register and those
    received by content (a path to a description file is accepted besides)."""
    return tuple(sorted(set(shipped_robots()) | set(registered_robots()) | set(_RECEIVED)))


def robot_named(name: str = "") -> Robot:
    """A robot description by name or path: one received by content (`receive_description`), else
    its file (shipped, registered, or the path), loaded once per process."""
    got = _RECEIVED.get(name or DEFAULT_ROBOT.stem)
    return got if got is not None else _file_named(name or DEFAULT_ROBOT.stem)


@functools.lru_cache(maxsize=16)
def _file_named(name: str) -> Robot:
    return load_robot(robot_file(name))


def canonical(raw: dict) -> bytes:
    """The canonical form of a description's content, which its hash is of: compact JSON, keys
    sorted, UTF-8 (TOML's integers stay integers and its floats floats)."""
    try:
        return json.dumps(raw, sort_keys=True, separators=(",", ":"), ensure_ascii=False,
                          allow_nan=False).encode()
    except (TypeError, ValueError) as e:
        raise DescriptionError(f"robot description holds a value JSON cannot carry: {e}") from None


def description_sha256(raw: dict) -> str:
    """sha256 (hex) of a description's canonical form."""
    return hashlib.sha256(canonical(raw)).hexdigest()


def description_message(robot: Robot, name: str = "") -> dict:
    """What an assignment carries of the trial's robot (PROTOCOL.md, assign.robot)."""
    return {"name": name or DEFAULT_ROBOT.stem, "description": robot.raw, "sha256": robot.sha256}


def receive_description(msg: dict) -> Robot:
    """The robot of an assignment's `robot` field: parsed, its hash checked, and known by its
    name in this process from now on (a worker needs no file of it)."""
    if not isinstance(msg, dict) or not isinstance(msg.get("description"), dict):
        raise DescriptionError("assign.robot must be a map with the description's content")
    name, sha = msg.get("name"), msg.get("sha256")
    if not isinstance(name, str) or not name:
        raise DescriptionError("assign.robot.name must be the robot's name")
    got = description_sha256(msg["description"])
    if sha != got:
        raise DescriptionError(f"robot description {name!r} arrived with sha256 {str(sha)[:16]}..., but its "
                               f"content hashes to {got[:16]}...: it was changed on the way")
    robot = parse_robot(msg["description"], f"robot description {name!r} (by content)")
    _RECEIVED[name] = robot
    return robot


def check_made_for(meta: dict, robot: Robot, path, relearn: str, label: str = "") -> None:
    """Raise ModelMismatch unless a learnt model's meta records this robot description's hash;
    `label` is the robot as the trial names it (its name or path; default the description's name)."""
    made = meta.get("robot_sha256")
    if made != robot.sha256:
        was = f"robot description {made[:12]}..." if isinstance(made, str) else "an unrecorded robot description"
        raise ModelMismatch(f"{path} was made for {was}, not for this trial's robot {(label or robot.name)!r} "
                            f"({robot.sha256[:12]}...): relearn it with `{relearn}`")


def load_robot(path: str | Path = DEFAULT_ROBOT) -> Robot:
    """Load and validate a robot description TOML file. A file with `extends = "NAME"` is the
    shipped description NAME with the file's own values laid over it, table by table (a variant
    names only what it changes); its content, and so its hash, is the merged description."""
    return parse_robot(_read_raw(Path(path)), str(path))


def _read_raw(path: Path, chain: tuple[str, ...] = ()) -> dict:
    try:
        raw = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise DescriptionError(f"robot description {path} does not exist") from None
    except tomllib.TOMLDecodeError as e:
        raise DescriptionError(f"robot description {path} is not valid TOML: {e}") from None
    base = raw.pop("extends", None)
    if base is None:
        return raw
    if not isinstance(base, str) or base in chain + (path.stem,):
        raise DescriptionError(f"{path}: extends must name another robot description (shipped or registered), "
                               f"got {base!r}")
    return _overlay(_read_raw(shipped_robot(base), chain + (path.stem,)), raw)


def _overlay(base: dict, over: dict) -> dict:
    """base with over's values laid over it; tables merge key by key, any other value replaces."""
    out = dict(base)
    for k, v in over.items():
        out[k] = _overlay(base[k], v) if isinstance(v, dict) and isinstance(base.get(k), dict) else v
    return out


def parse_robot(raw: dict, where: str = "robot") -> Robot:
    """A validated Robot from a description's content; it keeps the content and its hash."""
    return dataclasses.replace(_parse_robot(raw, where), raw=raw, sha256=description_sha256(raw))


def _parse_robot(raw: dict, where: str) -> Robot:
    try:
        t, o, c, h, cam, per, hand, act, gz, ph = (raw[k] for k in (
            "table", "objects", "containers", "head", "camera", "perception", "hand", "actions", "gaze", "physics"))
        arms_raw = raw["arms"]
    except KeyError as e:
        raise DescriptionError(f"{where}: missing section [{e.args[0]}]") from None
    actions = {}
    for a in ACTIONS:
        mean, sd = _pair(act, a, "actions")
        if mean <= 0 or sd < 0:
            raise DescriptionError(f"actions.{a} needs mean > 0 and sd >= 0, got {[mean, sd]}")
        actions[a] = (mean, sd)
    arms = {}
    for side in ("left", "right"):
        if side not in arms_raw:
            raise DescriptionError(f"{where}: missing section [arms.{side}]")
        a = arms_raw[side]
        home = a.get("home")
        if not (isinstance(home, list) and len(home) == 3):
            raise DescriptionError(f"arms.{side}.home must be [x, y, z]")
        arms[side] = Arm(side, tuple(float(v) for v in home), _pair(a, "reach_y", f"arms.{side}"),
                         str(a.get("container", f"container-{side}")))
    fov = _pair(cam, "fov", "camera")
    if not (0 < fov[0] < 180 and 0 < fov[1] < 180):
        raise DescriptionError(f"camera.fov must be two angles in (0, 180), got {fov}")
    pos = h.get("position")
    if not (isinstance(pos, list) and len(pos) == 3):
        raise DescriptionError("head.position must be [x, y, z]")
    size = c.get("size")
    if not (isinstance(size, list) and len(size) == 3 and all(s > 0 for s in size)):
        raise DescriptionError("containers.size must be three positive numbers")
    return Robot(
        name=str(raw.get("name", "robot")), version=int(raw.get("version", 1)),
        table=Table(_pair(t, "x", "table"), _pair(t, "y", "table"), _num(t, "thickness", "table")),
        objects=Objects(_num(o, "diameter", "objects"), _num(o, "length", "objects"), _num(o, "mass", "objects"),
                        _pair(o, "spawn_x", "objects"), _pair(o, "spawn_y", "objects"),
                        _num(o, "min_separation", "objects")),
        containers=Containers(tuple(float(s) for s in size), _num(c, "wall", "containers"),
                              _pair(c, "left", "containers"), _pair(c, "right", "containers")),
        head=Head(tuple(float(v) for v in pos), _pair(h, "pan_limits", "head"), _pair(h, "tilt_limits", "head"),
                  _pair(h, "home_fixation", "head")),
        camera=Camera(int(_num(cam, "width", "camera")), int(_num(cam, "height", "camera")), fov,
                      _num(cam, "max_zoom", "camera") if "max_zoom" in cam else 10.0),
        perception=Perception(_sd(per, "odometry_sd_deg", "perception"), _sd(per, "acuity_sd_deg", "perception"),
                              _num(per, "acuity_knee_deg", "perception")),
        arms=arms,
        hand=Hand(_num(hand, "radius", "hand"), _num(hand, "hover_height", "hand"),
                  _num(hand, "grasp_clearance", "hand", positive=False), _num(hand, "controller_sd", "hand", positive=False),
                  _num(hand, "threshold_floor", "hand")),
        actions=actions, min_duration=_num(act, "min_duration", "actions"),
        saccade=_num(gz, "saccade", "gaze"), decision=_num(gz, "decision", "gaze"),
        physics_rate_hz=int(_num(ph, "rate_hz", "physics")), fall_z=_num(ph, "fall_z", "physics", positive=False),
    )
