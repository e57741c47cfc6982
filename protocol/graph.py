"""The service graph, declared once (as dora declares a dataflow): which user of a trial's router
publishes and reads which keys (docs/architecture.md, 'Processes'; the keys themselves are spelled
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


GRAPH: dict[str, Node] = {
    "orchestrator": Node(publishes=("@control", f"{ROOT}/@workers/*/*/assign"),
                         reads=("sim/log", "sim/summary", "@errors", "@ready/*")),
    "sim": Node(publishes=("sim/**", "@ready/sim"),
                reads=("@control", "arm/*/command", "gaze/command")),
    "perception": Node(publishes=("perception/**", "@ready/perception"),
                       reads=("sim/event/**", "memory/beliefs/**")),
    "memory": Node(publishes=("memory/**", "@ready/memory"),
                   reads=("sim/event/**", "perception/observations")),
    "arm": Node(publishes=("arm/*/command", "@ready/arm-left", "@ready/arm-right"),
                reads=("memory/beliefs/**",)),
    "gaze": Node(publishes=("gaze/**", "@ready/gaze"),
                 reads=("memory/beliefs/**", "arm/*/command")),
    # the ROS 2 bridge (bridges/ros2/, docs/ros2.md): an observer that reads what it republishes
    # to ROS 2 and publishes nothing on gazelab's keys (nor @errors: it takes no part in a trial)
    "bridge": Node(publishes=(),
                   reads=("sim/event/**", "memory/beliefs/**", "arm/*/command", "gaze/command", "sim/summary")),
}
# who reads a trial without taking part: the wire tap (`gazelab tap`, orchestrator/run/tap.py) reads
# every key and publishes none; `**` matches no '@' chunk, so the @ keys are named
OBSERVERS: dict[str, Node] = {
    "tap": Node(publishes=(), reads=("gazelab/**", "@control", "@errors", "@ready/*", f"{ROOT}/@workers/*/*/assign")),
}
WORKER_KINDS = ("sim", "perception", "memory", "arm", "gaze")     # the kinds a trial assigns roles to
WORKERS_PUBLISH = ("@errors",)      # every worker kind besides its own keys: a rejected message, a failure


def extra_publishes(user: str) -> list[str]:
    """What a user publishes besides its own keys: a worker kind its rejections and failures."""
    return [absolute(k) for k in WORKERS_PUBLISH] if user in WORKER_KINDS else []


def absolute(expr: str) -> str:
    """A graph key expression as the router sees it: any trial's, unless it names the root."""
    return expr if expr.startswith(f"{ROOT}/") else f"{ANY_TRIAL}/{expr}"


def publishes(user: str) -> list[str]:
    return [absolute(k) for k in GRAPH[user].publishes]


def reads(user: str) -> list[str]:
    return [absolute(k) for k in {**GRAPH, **OBSERVERS}[user].reads]
