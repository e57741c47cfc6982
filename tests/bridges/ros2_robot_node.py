"""A stand-in for a ROS 2 robot: gazelab's kinematic world (robots/kinematic/world.py) served as
the ROS 2 node /gazelab/robot over rmw_zenoh (bridges/ros2/robot.py, RobotNode), in a process of
its own. It builds its world from the trial's configuration exactly as the kinematic driver does,
so a trial through it must equal the same seed's trial on `--driver kinematic`.

    python tests/bridges/ros2_robot_node.py --listen tcp/127.0.0.1:7460 [--connect EP] [--domain 0] [--real]

`--real`: serve the robot interface only, as a real robot does (no spawning, no ground truth).
Prints one line `ready` when its services are declared; ends on SIGTERM or stdin's end.
"""
from __future__ import annotations

import argparse
import signal
import sys
import threading
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import zenoh  # noqa: E402

from bridges.ros2.robot import NAMESPACE, RobotNode  # noqa: E402
from protocol.config import TrialConfig  # noqa: E402
from robots.description import robot_named  # noqa: E402
from robots.kinematic.world import KinematicWorld  # noqa: E402
from services.runtime.bus import zenoh_config  # noqa: E402


def make_world(trial_id: str, config: dict) -> KinematicWorld:
    cfg = TrialConfig.from_dict(config)
    return KinematicWorld(robot_named(cfg.robot), cfg.threshold_m, cfg.rng("sim.world"), cfg.container_reach,
                          fov=tuple(cfg.fov))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--listen", default=None)
    p.add_argument("--connect", default=None)
    p.add_argument("--domain", type=int, default=0)
    p.add_argument("--namespace", default=NAMESPACE)
    p.add_argument("--real", action="store_true")
    a = p.parse_args(argv)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    threading.Thread(target=lambda: (sys.stdin.read(), stop.set()), daemon=True).start()
    with zenoh.open(zenoh_config(connect=a.connect, listen=a.listen, mode="peer")) as session:
        node = RobotNode(session, make_world, domain=a.domain, namespace=a.namespace, simulator=not a.real)
        print("ready", flush=True)
        try:
            node.serve(stop.is_set)
        finally:
            node.close()
            print(f"served {node.calls} calls, {len(node.errors)} errors", file=sys.stderr, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
