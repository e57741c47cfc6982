"""The ROS 2 driver (`--driver ros2`): the driver runtime (robots/runtime.py) around a robot that
is a ROS 2 node on rmw_zenoh serving `gazelab_msgs`' services (bridges/ros2/robot.py, docs/ros2.md).

The runtime owns the clock, the protocol and the log, as for every driver; each call of the robot
interface becomes one ROS 2 service call. Where the robot's node is, the environment of the process
that plays the sim role says (a worker runs on the robot's side: `gazelab serve sim`):

* `GAZELAB_ROS2_CONNECT`: the Zenoh endpoint of the ROS 2 side's router (`ros2 run rmw_zenoh_cpp
  rmw_zenohd`), default `tcp/127.0.0.1:7447`;
* `ROS_DOMAIN_ID` (ROS 2's own), default 0; `GAZELAB_ROS2_NAMESPACE`, the robot node's name,
  default `/gazelab/robot`; `GAZELAB_ROS2_TIMEOUT_S`, how long one call may take, default 60.

A robot that serves `spawn_object` and `get_landmarks` as well is a simulator: the driver then
spawns the task's objects through it (robots/tabletop.py) and the oracle bound may run on it. A
robot without them is a real one: its world has its own objects, and it gives no ground truth.
"""
from __future__ import annotations

import math
import os

from bridges.ros2.robot import NAMESPACE, RobotClient, Ros2RobotError
from robots.tabletop import TabletopDriver

DEFAULT_CONNECT = "tcp/127.0.0.1:7447"
CONNECT_TIMEOUT_MS = 10_000
WORLDS = ("pickplace",)       # the tasks this driver has (robots/tasks/registry.py)


class Ros2Driver(TabletopDriver):
    """The `sim` role over a ROS 2 robot (registered as "ros2")."""
    blocking_io = True          # each robot call waits for a ROS 2 reply (services/runtime/service.py)

    def make_robot(self) -> RobotClient:
        import zenoh

        if self.config.task not in WORLDS:
            raise ValueError(f"the ROS 2 driver has the pick & place task only, not {self.config.task!r} (Johansson's "
                             "task needs its world's own actions, arm and end: docs/ros2.md): use --driver sapien")

        from services.runtime.bus import zenoh_config

        connect = os.environ.get("GAZELAB_ROS2_CONNECT", DEFAULT_CONNECT)
        conf = zenoh_config(connect=connect, mode="client")
        conf.insert_json5("connect/timeout_ms", str(CONNECT_TIMEOUT_MS))    # not forever: say where it failed
        try:
            self.ros_session = zenoh.open(conf)
        except Exception as e:                   # zenoh.ZError: nothing answers there
            raise Ros2RobotError(f"the ROS 2 driver reaches no Zenoh router or peer at {connect} "
                                 f"(GAZELAB_ROS2_CONNECT) within {CONNECT_TIMEOUT_MS / 1000:g} s: start the ROS 2 "
                                 f"side's router (ros2 run rmw_zenoh_cpp rmw_zenohd) or set GAZELAB_ROS2_CONNECT "
                                 f"({e})") from None
        client = RobotClient(self.ros_session, domain=int(os.environ.get("ROS_DOMAIN_ID", "0") or 0),
                             namespace=os.environ.get("GAZELAB_ROS2_NAMESPACE", NAMESPACE),
                             timeout_s=float(os.environ.get("GAZELAB_ROS2_TIMEOUT_S", "60")))
        client.configure(self.trial, self.config.to_dict())
        self.world = client
        return client

    def on_start(self):
        if self.world.simulated:
            super().on_start()
        else:
            self.next_spawn = math.inf            # a real robot's world has its own objects

    def on_world_event(self, ev: dict):
        if self.world.simulated:
            super().on_world_event(ev)

    def truth(self) -> dict:
        if self.world is None or not self.world.simulated:
            return {}                            # a real robot knows no ground truth
        return super().truth()

    def detach(self):
        super().detach()
        if self.world is not None:
            self.world.close()
        session = getattr(self, "ros_session", None)
        if session is not None:
            session.close()
            self.ros_session = None
