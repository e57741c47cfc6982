"""Minimum-jerk hand paths through waypoints (the simulated arms' motion, docs/architecture.md, 'Robots').

Between consecutive waypoints the hand follows the minimum-jerk profile of Flash & Hogan,
s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5 (tau = normalised time in the segment), so it starts
and stops each segment at rest. `position` is one time in plain Python floats; `positions` is
many times at once in numpy with the same operations in the same order, so each of its values is
`position`'s to the bit (a world asks it for all the physics steps of an action at once).
"""
from __future__ import annotations

from bisect import bisect_right
from dataclasses import dataclass

import numpy as np


def min_jerk(tau: float) -> float:
    """Normalised position along a segment at normalised time tau (clipped to [0, 1])."""
    if tau <= 0.0:
        return 0.0
    if tau >= 1.0:
        return 1.0
    return tau * tau * tau * (10.0 + tau * (-15.0 + 6.0 * tau))


@dataclass(frozen=True)
class MinJerkPath:
    """A piecewise minimum-jerk path: waypoints[i] is reached at times[i] (times increasing).

    Before times[0] the hand is at waypoints[0]; after times[-1] it is at waypoints[-1].
    """
    waypoints: tuple[tuple[float, float, float], ...]
    times: tuple[float, ...]

    def __post_init__(self):
        if len(self.waypoints) != len(self.times) or not self.waypoints:
            raise ValueError("MinJerkPath needs as many times as waypoints (at least one)")
        if any(b < a for a, b in zip(self.times, self.times[1:])):
            raise ValueError(f"MinJerkPath times must not decrease, got {self.times}")

    @classmethod
    def through(cls, waypoints, times) -> "MinJerkPath":
        """Build from any sequences of xyz points and times."""
        return cls(tuple(tuple(float(v) for v in p) for p in waypoints), tuple(float(t) for t in times))

    @classmethod
    def still(cls, position, t: float) -> "MinJerkPath":
        """A hand that stays at position."""
        return cls.through([position], [t])

    @property
    def end(self) -> tuple[float, float, float]:
        return self.waypoints[-1]

    @property
    def t_end(self) -> float:
        return self.times[-1]

    def moving(self, t: float) -> bool:
        """Whether the hand moves at time t (strictly inside a segment of nonzero length)."""
        return self.times[0] < t < self.times[-1] and len(self.waypoints) > 1

    def position(self, t: float) -> tuple[float, float, float]:
        """Hand position at time t."""
        i = bisect_right(self.times, t) - 1
        if i < 0:
            return self.waypoints[0]
        if i >= len(self.times) - 1:
            return self.waypoints[-1]
        t0, t1 = self.times[i], self.times[i + 1]
        s = min_jerk((t - t0) / (t1 - t0)) if t1 > t0 else 1.0
        a, b = self.waypoints[i], self.waypoints[i + 1]
        return (a[0] + s * (b[0] - a[0]), a[1] + s * (b[1] - a[1]), a[2] + s * (b[2] - a[2]))

    def positions(self, t: np.ndarray) -> np.ndarray:
        """Hand positions (n, 3) at the times t (n,), each equal to `position(t[k])` bit for bit:
        the same IEEE operations in the same order (numpy does not fuse a multiply and an add)."""
        t = np.asarray(t, dtype=float)
        w = np.asarray(self.waypoints, dtype=float)                  # (m, 3)
        times = np.asarray(self.times, dtype=float)
        i = np.searchsorted(times, t, side="right") - 1                 # bisect_right - 1
        inside = (i >= 0) & (i < len(times) - 1)
        out = np.where((i < 0)[:, None], w[0], w[-1])                   # before the first, after the last
        if not inside.any():
            return out
        k = i[inside]
        t0, t1 = times[k], times[k + 1]
        span = t1 - t0
        with np.errstate(divide="ignore", invalid="ignore"):
            tau = (t[inside] - t0) / span
        s = tau * tau * tau * (10.0 + tau * (-15.0 + 6.0 * tau))
        s = np.where(tau <= 0.0, 0.0, np.where(tau >= 1.0, 1.0, s))
        s = np.where(span > 0, s, 1.0)
        a, b = w[k], w[k + 1]
        out[inside] = a + s[:, None] * (b - a)
        return out
