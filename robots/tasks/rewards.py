"""The rewards task's description (the paper's Sec. 6): the kinds of object, the reward each
carries and where the spawner puts it (`rewards.toml`).

Owns loading and validating `rewards.toml` into a frozen `RewardsLayout`, and reading an object's
kind from its landmark id (`kind_of`): the arm, the gaze, the world and the report all read the
kind so, from the same description (an object's id is `<prefix>-<n>`, the spawner's). Units:
metres, robot frame (robots/gazebot.toml); a kind's `spawn_y` is |y|, each object standing on one
arm's side.
"""
from __future__ import annotations

import functools
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

from robots.errors import DescriptionError

REWARDS_FILE = Path(__file__).with_name("rewards.toml")
KINDS = ("high", "low")          # the values of the SMDP's objectReward (robots/tasks/smdp.py, REWARDS)


@dataclass(frozen=True)
class ObjectKind:
    name: str                     # "high" | "low": the SMDP's objectReward value
    label: str                    # HRLU | LRHU (Sec. 6)
    prefix: str                   # its objects' ids: <prefix>-<n>
    reward: float                 # earned by the action that puts one into a container (>= 0, finite)
    spawn_x: tuple[float, float]
    spawn_y: tuple[float, float]  # |y|


@dataclass(frozen=True)
class RewardsLayout:
    kinds: dict[str, ObjectKind]  # name -> kind
    order: tuple[str, ...]        # the spawner's alternation

    def kind_of(self, landmark_id: str) -> ObjectKind | None:
        """The kind of the object with this landmark id, None for a landmark that is no object of
        this task (a container)."""
        prefix = str(landmark_id).split("-", 1)[0]
        for k in self.kinds.values():
            if k.prefix == prefix:
                return k
        return None

    def reward_of(self, landmark_id: str) -> float:
        k = self.kind_of(landmark_id)
        return 0.0 if k is None else k.reward


def _number(v, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise DescriptionError(f"rewards task: {where} must be a finite number, got {v!r}")
    return float(v)


def _range(d: dict, key: str, where: str) -> tuple[float, float]:
    v = d.get(key)
    if not (isinstance(v, list) and len(v) == 2):
        raise DescriptionError(f"rewards task: {where}.{key} must be [low, high] in metres, got {v!r}")
    lo, hi = (_number(x, f"{where}.{key}") for x in v)
    if not lo < hi:
        raise DescriptionError(f"rewards task: {where}.{key} must have low < high, got {v!r}")
    return lo, hi


def parse_rewards(raw: dict) -> RewardsLayout:
    """The layout of a parsed rewards.toml; DescriptionError naming the field that is wrong."""
    kinds_raw = raw.get("kinds")
    if not isinstance(kinds_raw, dict) or set(kinds_raw) != set(KINDS):
        raise DescriptionError(f"rewards task: [kinds] must define exactly {KINDS}, got "
                               f"{sorted(kinds_raw) if isinstance(kinds_raw, dict) else kinds_raw!r}")
    kinds = {}
    for name in KINDS:
        d, where = kinds_raw[name], f"kinds.{name}"
        reward = _number(d.get("reward"), f"{where}.reward")
        if reward < 0:
            raise DescriptionError(f"rewards task: {where}.reward must be >= 0 (a reward for placing the "
                                   f"object), got {reward}")
        prefix = d.get("prefix")
        if not (isinstance(prefix, str) and prefix.isalnum() and prefix.islower()):
            raise DescriptionError(f"rewards task: {where}.prefix must be a lower-case word, got {prefix!r}")
        kinds[name] = ObjectKind(name, str(d.get("label", name)), prefix, reward,
                                 _range(d, "spawn_x", where), _range(d, "spawn_y", where))
    if len({k.prefix for k in kinds.values()}) != len(kinds) or "obj" in {k.prefix for k in kinds.values()}:
        raise DescriptionError("rewards task: every kind needs a prefix of its own (and not 'obj')")
    order = raw.get("order", list(KINDS))
    if not (isinstance(order, list) and order and all(o in kinds for o in order)):
        raise DescriptionError(f"rewards task: order must list kinds of {KINDS}, got {order!r}")
    return RewardsLayout(kinds, tuple(order))


@functools.lru_cache(maxsize=1)
def rewards_layout() -> RewardsLayout:
    """The shipped rewards task, loaded once per process."""
    try:
        return parse_rewards(tomllib.loads(REWARDS_FILE.read_text()))
    except tomllib.TOMLDecodeError as e:
        raise DescriptionError(f"{REWARDS_FILE} is not valid TOML: {e}") from None
