"""Task descriptions beside the robot's: each task's rules as an SMDP (`smdp.py`: states,
actions, durations, what an action does; Sec. 3.1, 5.1), which the arm's science learns and plans
on and the simulated worlds enact, and the geometry of a task's workspace (Johansson's, Sec. 5,
Fig. 7b). Each task is one object, found by name (`registry.py`: `task_named`).

This module owns loading and validating `johansson.toml` into a frozen `JohanssonLayout`, and the heights of
its landmark kinds (`landmark_height`), which perception's range, the gaze's fixation point and the
world read. Units: metres, robot frame (robots/gazebot.toml).
"""
from __future__ import annotations

import functools
import tomllib
from dataclasses import dataclass
from pathlib import Path

from robots.errors import DescriptionError

JOHANSSON_FILE = Path(__file__).with_name("johansson.toml")
LANDMARK_IDS = ("grasp_site", "bar_tip", "obstacle", "target", "support")   # robots/tasks/smdp.LANDMARKS
MOVING = ("grasp_site", "bar_tip")          # they move with the bar
POSITIONS = ("onBar", "onPos1", "onPos2", "onPos3", "onTarget", "onPos4", "onPos5", "onPos6", "onSupport")


@dataclass(frozen=True)
class Box:
    centre: tuple[float, float]
    size: tuple[float, float, float]


@dataclass(frozen=True)
class JohanssonLayout:
    arm: str
    support: Box
    obstacle: Box
    target: Box
    bar: Box
    bar_mass: float
    landmarks: dict[str, tuple[float, float, float]]          # id -> (x, y, z) at rest
    moves: dict[str, tuple[str, tuple[float, float, float]]]  # armPosition -> (landmark, hand offset)
    tip_offset: tuple[float, float, float]
    grasp_offset: tuple[float, float, float]


def _vec(d: dict, key: str, n: int, where: str) -> tuple[float, ...]:
    v = d.get(key)
    if not (isinstance(v, list) and len(v) == n and all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                                         for x in v)):
        raise DescriptionError(f"{where}.{key} must be a list of {n} numbers, got {v!r}")
    return tuple(float(x) for x in v)


def _box(raw: dict, name: str) -> Box:
    if name not in raw:
        raise DescriptionError(f"johansson task: missing section [{name}]")
    b = Box(_vec(raw[name], "centre", 2, name), _vec(raw[name], "size", 3, name))
    if min(b.size) <= 0:
        raise DescriptionError(f"{name}.size must be positive, got {list(b.size)}")
    return b


def parse_johansson(raw: dict) -> JohanssonLayout:
    lms = raw.get("landmarks", {})
    landmarks = {k: _vec(lms, k, 3, "landmarks") for k in LANDMARK_IDS}
    moves = {}
    for p in POSITIONS:
        m = raw.get("moves", {}).get(p)
        if not (isinstance(m, list) and len(m) == 4 and m[0] in LANDMARK_IDS):
            raise DescriptionError(f"moves.{p} must be [landmark, dx, dy, dz] with a landmark of {LANDMARK_IDS}, got {m!r}")
        moves[p] = (m[0], _vec({"o": m[1:]}, "o", 3, f"moves.{p}"))
    hand = raw.get("hand", {})
    bar = raw.get("bar", {})
    return JohanssonLayout(arm=str(raw.get("arm", "right")), support=_box(raw, "support"), obstacle=_box(raw, "obstacle"),
                           target=_box(raw, "target"), bar=_box(raw, "bar"),
                           bar_mass=float(bar.get("mass", 0.1)), landmarks=landmarks, moves=moves,
                           tip_offset=_vec(hand, "tip_offset", 3, "hand"),
                           grasp_offset=_vec(hand, "grasp_offset", 3, "hand"))


@functools.lru_cache(maxsize=1)
def johansson_layout() -> JohanssonLayout:
    """The shipped Johansson workspace, loaded once per process."""
    try:
        return parse_johansson(tomllib.loads(JOHANSSON_FILE.read_text()))
    except tomllib.TOMLDecodeError as e:
        raise DescriptionError(f"{JOHANSSON_FILE} is not valid TOML: {e}") from None


def landmark_height(kind: str) -> float | None:
    """The resting height of a task landmark kind (its plane), or None if it is not a task's."""
    if kind in LANDMARK_IDS:
        return johansson_layout().landmarks[kind][2]
    return None
