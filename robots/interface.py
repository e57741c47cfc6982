"""The robot interface: what a robot does for a trial, whatever drives it (docs/architecture.md, 'The seam').

A driver is the driver runtime (`robots/runtime.py`, which alone speaks the protocol on the
robot's side: clock, sequence numbers, who is awaited, timeouts, log batching) around an object
that implements `Robot`. The runtime calls it from one thread, one call at a time:

* `start_action(arm, action, duration, target_xy, landmark)`: begin one of the six actions of
  Sec. 3.1 now, to take `duration` seconds (drawn by the runtime from the description's
  `[actions]` mean and sd, Sec. 3.1). A move carries the belief mean of its landmark as
  `target_xy`; a grasp or release acts where the hand is.
* `finish_action(arm) -> ActionResult`: the action has ended (the runtime advanced the robot to
  its end time first): its outcome and the arm's new symbolic state (Sec. 3.1).
* `move_head(pan, tilt)`: point the camera (degrees, `robots/camera.py` conventions); the runtime
  has clipped both to the description's limits. A fixation's saccade (Sec. 5.3) starts here.
* `frame() -> Frame`: what the camera sees at the fixation's end, as landmark detections
  (pixel centroids) at the head's measured pan and tilt; or, for a camera that sends pictures
  (`--frames images`), the picture and its legend, in which perception finds the landmarks.
* `advance(t) -> list[WorldEvent]`: let the world run up to trial time t and say where it changed
  on the way (an object placed in a container, or fallen off the table), in time order.
* `time`: the robot's trial time in seconds (the time of the last `advance`).

A simulator also implements `SimulatedRobot`: it can make objects appear (the task's spawning,
Sec. 1.2) and knows the ground truth, which the oracle bound (not in the paper) and the tests use.
A real robot implements only `Robot`.

A task's world also says what the driver needs of the task (robots/sapien_sim/driver.make_world
chooses it by task): `ARMS`, the arms that act (pick & place both, Johansson's task its one,
Sec. 5.1); `spawns`, whether objects appear; `task_done`, whether a task with an end of its own
is done (the trial then ends); `duration_params(action)`, the (mean, sd) the runtime draws an
action's duration from. Johansson's world (`johansson_world.py`) has the eleven actions of Sec.
5.1, its own arm positions and landmark kinds, and world events `lifted`, `set_down`, `replaced`.

Units: metres, degrees, seconds; the robot frame of `robots/description.py`.
"""
from __future__ import annotations

from typing import Literal, NotRequired, Protocol, TypedDict, runtime_checkable

import numpy as np

Action = Literal["moveToObject", "moveToTable", "moveToContainer", "graspObject", "releaseObject", "noAction"]
ArmPosition = Literal["onObject", "onTable", "onContainer", "outsideTable"]


class ActionResult(TypedDict):
    """The end of an action (PROTOCOL.md, event.arm_results carries it to the services)."""
    action: str                     # the action that ended
    outcome: Literal["success", "failure"]
    arm_position: str               # ArmPosition after the action
    hand_status: Literal["grasping", "empty"]
    offset_m: float | None          # a reach or grasp: the hand's distance from the landmark's true centre, if it is there
    landmark: str | None            # the landmark the action was for


class WorldEvent(TypedDict):
    """A change in the world the robot saw happen (PROTOCOL.md, event.world)."""
    t: float                        # trial seconds
    kind: Literal["placed", "fallen"]
    landmark: str                   # the object's id
    container: str | None           # placed: the container it came to rest in


class Detection(TypedDict):
    """One landmark in view: its id and kind, and its centroid in pixels (u right, v down)."""
    landmark: str
    kind: Literal["object", "container"]
    u: float
    v: float


class Image(TypedDict):
    """An image frame's picture (PROTOCOL.md, event.camera.image): lossless PNG of RGB."""
    encoding: Literal["png"]
    width: int
    height: int
    data: bytes


class LegendEntry(TypedDict):
    """An image frame's legend: landmark `landmark` wears hue `hue` (degrees) in the picture."""
    landmark: str
    kind: Literal["object", "container"]
    hue: float


class Frame(TypedDict):
    """The camera's frame at a fixation's end (PROTOCOL.md, event.camera, less the commanded
    fixation point, which the runtime adds)."""
    pan: float                      # the head's measured pan and tilt, degrees
    tilt: float
    fov: list[float]                # the field of view the frame was taken with, (h, v) degrees
    detections: NotRequired[list[Detection]]   # a detection frame's; an image frame has none
    image: NotRequired[Image]                  # an image frame's picture
    legend: NotRequired[list[LegendEntry]]     # ... and which landmark wears which hue in it


@runtime_checkable
class Robot(Protocol):
    """What every robot does for a trial; see the module docstring."""

    @property
    def time(self) -> float: ...

    def start_action(self, arm: str, action: str, duration: float,
                     target_xy: np.ndarray | None, landmark: str | None) -> None: ...

    def finish_action(self, arm: str) -> ActionResult: ...

    def move_head(self, pan: float, tilt: float) -> None: ...

    def frame(self) -> Frame: ...

    def advance(self, t_end: float) -> list[WorldEvent]: ...


@runtime_checkable
class SimulatedRobot(Robot, Protocol):
    """A simulator: it spawns objects and knows where everything truly is."""

    def spawn_object(self) -> str: ...                          # a new object on the table; its id

    def landmarks(self) -> list[tuple[str, str, np.ndarray]]: ...   # (id, kind, true centre xyz), not held

    def true_xy(self, landmark_id: str) -> np.ndarray: ...

    def hand_xy(self, arm: str) -> np.ndarray: ...

    def arm_position(self, arm: str) -> str: ...

    def held(self, arm: str) -> str | None: ...


def missing_methods(obj, protocol=Robot) -> list[str]:
    """The members of `protocol` that obj lacks (empty: it conforms), for a clear error."""
    names = [n for n in dir(protocol) if not n.startswith("_")]
    return [n for n in names if not hasattr(obj, n)]
