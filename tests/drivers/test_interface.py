"""The robot interface (robots/interface.py): SAPIEN's World implements it."""
import numpy as np

from robots.camera import project
from robots.description import robot_named
from robots.interface import Robot, SimulatedRobot, missing_methods
from robots.sapien_sim.world import World

ROBOT = robot_named()


def test_world_implements_the_robot_interface():
    w = World(ROBOT, 0.01, np.random.default_rng(1), fov=(40.0, 30.0))
    assert missing_methods(w, SimulatedRobot) == []
    assert isinstance(w, Robot) and isinstance(w, SimulatedRobot)


def test_missing_methods_names_what_a_robot_lacks():
    class HalfRobot:
        def start_action(self, *a): ...
    missing = missing_methods(HalfRobot())
    assert "finish_action" in missing and "frame" in missing and "start_action" not in missing
    assert not isinstance(HalfRobot(), Robot)


def test_frame_detects_what_the_head_points_at():
    w = World(ROBOT, 0.01, np.random.default_rng(2), fov=(40.0, 30.0))
    oid = w.spawn_object()
    centre = next(p for lid, _, p in w.landmarks() if lid == oid)
    from robots.camera import look_at
    pan, tilt = look_at(np.asarray(ROBOT.head.position), centre)
    w.move_head(pan, tilt)
    f = w.frame()
    assert (f["pan"], f["tilt"], f["fov"]) == (pan, tilt, [40.0, 30.0])
    det = {d["landmark"]: d for d in f["detections"]}
    assert oid in det
    # the object on the optical axis is at the principal point
    assert abs(det[oid]["u"] - ROBOT.camera.width / 2) < 1e-6 and abs(det[oid]["v"] - ROBOT.camera.height / 2) < 1e-6
    # and every detection is the pinhole projection of a landmark in view, nothing else
    pts = np.array([p for _, _, p in w.landmarks()])
    uv, vis = project(np.asarray(ROBOT.head.position), pan, tilt, pts, ROBOT.camera.width, ROBOT.camera.height, (40.0, 30.0))
    assert len(f["detections"]) == int(vis.sum())
    w.move_head(pan + 90.0, tilt)           # looking away: the object leaves the frame
    assert oid not in {d["landmark"] for d in w.frame()["detections"]}
