"""The service graph, declared once (as dora declares a dataflow): which user of a trial's router
publishes and reads which keys: one login per worker instance, the role it serves (docs/architecture.md, 'Processes'; the keys themselves are spelled
in protocol/keys.py).

The router's access rules are generated from this table (orchestrator/run/security.py, `acl`),
and tests/architecture/test_graph.py checks every service against it: each key a service's `inputs()`
subscribes to lies within what its kind reads here, each key it publishes in a trial within what
its kind publishes, and everything one kind reads is published by another.

A key expression below is relative to a trial's prefix (gazelab/<trial>/...) unless it starts
with the root, `gazelab/`. `**` matches no chunk that starts with '@', so those keys are named.
"""
from __future__ import annotations

from dataclasses import dataclass

from protocol.keys import ROOT

ANY_TRIAL = f"{ROOT}/*"


@dataclass(frozen=True)
class Node:
    publishes: tuple[str, ...]      # the keys it puts
    reads: tuple[str, ...]          # the keys it subscribes to (and so receives)


def _worker(login: str, publishes: tuple[str, ...], reads: tuple[str, ...]) -> Node:
    """A worker's node: its own keys, and its readiness and errors under its own name (a
    receiver takes the sender from the key: protocol/keys.sender)."""
    return Node(publishes=(*publishes, f"@ready/{login}", f"@errors/{login}"), reads=reads)


# One login per instance: each arm has its own, so neither can speak for the other
# (docs/security.md, 'Logins'). A worker's login is the role it serves.
GRAPH: dict[str, Node] = {
    # the orchestrator also reads the frame events' beliefs: the clouds after each fixation, thinned
    # and stored beside the event log for `gazelab replay` (orchestrator/results/snapshots.py)
    "orchestrator": Node(publishes=("@control", f"{ROOT}/@workers/*/*/assign"),
                         reads=("sim/log", "sim/summary", "memory/beliefs/**", "@errors/*", "@ready/*")),
    "sim": _worker("sim", ("sim/**",), ("@control", "arm/*/command", "gaze/command")),
    "perception": _worker("perception", ("perception/**",), ("sim/event/**", "memory/beliefs/**")),
    "memory": _worker("memory", ("memory/**",), ("sim/event/**", "perception/observations")),
    "arm-left": _worker("arm-left", ("arm/left/command",), ("memory/beliefs/**",)),
    "arm-right": _worker("arm-right", ("arm/right/command",), ("memory/beliefs/**",)),
    "gaze": _worker("gaze", ("gaze/**",), ("memory/beliefs/**", "arm/*/command")),
    # the ROS 2 bridge (bridges/ros2/, docs/ros2.md): an observer that reads what it republishes
    # to ROS 2 and publishes nothing on gazelab's keys (nor @errors: it takes no part in a trial)
    "bridge": Node(publishes=(),
                   reads=("sim/event/**", "memory/beliefs/**", "arm/*/command", "gaze/command", "sim/summary")),
}
# who reads a trial without taking part: the wire tap (`gazelab tap`, orchestrator/run/tap.py) reads
# every key and publishes none; `**` matches no '@' chunk, so the @ keys are named
OBSERVERS: dict[str, Node] = {
    "tap": Node(publishes=(), reads=("gazelab/**", "@control", "@errors/*", "@ready/*", f"{ROOT}/@workers/*/*/assign")),
}
LOGINS = tuple(GRAPH)               # the users a trial's router knows besides the observers
WORKERS = ("sim", "perception", "memory", "arm-left", "arm-right", "gaze")   # the workers' logins: the roles of a trial


def absolute(expr: str) -> str:
    """A graph key expression as the router sees it: any trial's, unless it names the root."""
    return expr if expr.startswith(f"{ROOT}/") else f"{ANY_TRIAL}/{expr}"


def publishes(user: str) -> list[str]:
    return [absolute(k) for k in GRAPH[user].publishes]


def reads(user: str) -> list[str]:
    return [absolute(k) for k in {**GRAPH, **OBSERVERS}[user].reads]
