"""Minimum-jerk hand paths through waypoints (the simulated arms' motion, docs/architecture.md, 'Robots').

Between consecutive waypoints the hand follows the minimum-jerk profile of Flash & Hogan,
s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5 (tau = normalised time in the segment), so it starts
and stops each segment at rest. Plain Python floats: it is evaluated once a physics step.
"""
from __future__ import annotations

from bisect import bisect_right
from dataclasses import dataclass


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
