"""Gaze strategies: pure functions from what the robot knows to the next perceptual action.

A perceptual action p_i fixates landmark e_i at the mean of its particle cloud (Sec. 3.5.1).
This module holds the interface and the two baselines of Sec. 4 (the models of Sec. 3.5 are in
`models.py`):
  Random      fixates uniformly at random one of the landmarks in visual memory;
  Round Robin loops through the landmarks in visual memory, fixating them one by one.
Every strategy sees the same `GazeInput` and returns a `Choice`; `registry.py` finds one by name.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from services.memory import particle_filter as pf


@dataclass(frozen=True)
class GazeInput:
    landmarks: dict[str, np.ndarray]     # id -> particles (J, 2), in visual-memory order
    kinds: dict[str, str]                # id -> "object" | "container"
    arms: dict[str, dict]                # arm -> its latest arm_command (state, landmark, values)
    t: float = 0.0                       # sim time of the beliefs (s)
    last_seen: dict[str, float] = field(default_factory=dict)   # id -> when memory last saw it (s)


@dataclass(frozen=True)
class Choice:
    landmark: str | None                 # None: no landmark known, look at the home fixation
    arm: str | None = None               # the motor system gaze was allocated to, if any
    score: float | None = None
    # the models: each arm's best candidate (landmark, score), None if it had none (Eq. 3, 5, 7)
    candidates: dict[str, tuple[str, float] | None] | None = None
    target: tuple[float, float, float] | None = None   # the fixation point, if not the landmark's (search.py)
    search: bool = False                 # a visual-search perceptual action (Sec. 4.3, search.py)

    def decision(self) -> dict | None:
        """The event log's record of a model's decision (protocol DECISION), or None."""
        if self.candidates is None:
            return None
        return {"arms": {a: None if c is None else {"landmark": c[0], "score": float(c[1])}
                         for a, c in self.candidates.items()}, "allocated": self.arm, "search": self.search}


class Strategy:
    name = "strategy"
    reads_arms = False          # True: choose() reads each arm's latest applied arm_command

    def __init__(self, rng: np.random.Generator, **_):
        self.rng = rng

    def choose(self, inp: GazeInput) -> Choice:
        raise NotImplementedError


class RandomGaze(Strategy):
    """Sec. 4: fixates randomly on landmarks from those available in visual memory."""
    name = "random"

    def choose(self, inp):
        ids = list(inp.landmarks)
        if not ids:
            return Choice(None)
        return Choice(ids[int(self.rng.integers(len(ids)))])


class RoundRobinGaze(Strategy):
    """Sec. 4: loops through the list of landmarks in visual memory, fixating one by one."""
    name = "roundrobin"

    def __init__(self, rng, **kw):
        super().__init__(rng, **kw)
        self._last: str | None = None

    @property
    def last(self) -> str | None:
        """The landmark fixated last (None before the first)."""
        return self._last

    def choose(self, inp):
        ids = list(inp.landmarks)
        if not ids:
            return Choice(None)
        if self._last in ids:
            nxt = ids[(ids.index(self._last) + 1) % len(ids)]
        else:
            # the last fixated landmark left memory (placed, fallen): continue with the first
            # landmark that came into memory after it, else start over
            nxt = ids[0]
        self._last = nxt
        return Choice(nxt)


def fixation_point(robot, choice: Choice, inp: GazeInput) -> tuple[float, float, float]:
    """Where a choice looks: its own target, else the landmark's mean at its centre height
    (Sec. 3.5.1), else (no landmark) the home fixation at object height."""
    target = getattr(choice, "target", None)
    if target is not None:
        return tuple(float(v) for v in target)
    if choice.landmark is None:
        x, y = robot.head.home_fixation
        return (float(x), float(y), robot.landmark_height("object"))
    m = pf.mean(inp.landmarks[choice.landmark])
    return (float(m[0]), float(m[1]), robot.landmark_height(inp.kinds[choice.landmark]))


class OracleGaze(Strategy):
    """The oracle bound (not in the paper): memory holds the true positions, so the gaze is not
    needed; it keeps looking at the home fixation, the table centre."""
    name = "oracle"

    def choose(self, inp):
        return Choice(None)
