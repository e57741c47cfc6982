"""Gaze strategies: pure functions from what the robot knows to the next perceptual action.

A perceptual action p_i fixates landmark e_i at the mean of its particle cloud (Sec. 3.5.1).
This module holds the interface and the two baselines of Sec. 4 (the models of Sec. 3.5 are in
`models.py`):
  Random      fixates uniformly at random one of the landmarks in visual memory;
  Round Robin loops through the landmarks in visual memory, fixating them one by one.
Every strategy sees the same `GazeInput` and returns a `Choice`.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class GazeInput:
    landmarks: dict[str, np.ndarray]     # id -> particles (J, 2), in visual-memory order
    kinds: dict[str, str]                # id -> "object" | "container"
    arms: dict[str, dict]                # arm -> its latest arm_command (state, landmark, values)


@dataclass(frozen=True)
class Choice:
    landmark: str | None                 # None: no landmark known, look at the home fixation
    arm: str | None = None               # the motor system gaze was allocated to, if any
    score: float | None = None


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


class OracleGaze(Strategy):
    """The oracle bound (not in the paper): memory holds the true positions, so the gaze is not
    needed; it keeps looking at the home fixation, the table centre."""
    name = "oracle"

    def choose(self, inp):
        return Choice(None)


def strategies() -> dict[str, type[Strategy]]:
    from services.gaze.models import RU, RUG, Unc
    return {c.name: c for c in (Unc, RU, RUG, RandomGaze, RoundRobinGaze, OracleGaze)}


def make_strategy(name: str, rng: np.random.Generator, **kw) -> Strategy:
    table = strategies()
    if name not in table:
        raise ValueError(f"unknown strategy {name!r}; choose one of: {', '.join(table)}")
    return table[name](rng, **kw)
