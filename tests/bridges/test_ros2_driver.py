"""A ROS 2 robot answering gazelab's commands (bridges/ros2/robot.py, robots/ros2/driver.py,
docs/ros2.md "A ROS 2 robot answering gazelab").

The service type hashes are checked against published values: the hash rmw_zenoh's design
document (ros2/rmw_zenoh docs/design.md at 2feea92b2e423b74ae2a4c0171c56ac851db45af, "Topic and
Service name mapping") prints for example_interfaces/srv/AddTwoInts, and the hash of
service_msgs/msg/ServiceEventInfo that rosidl's generated C code pins (`..._EXPECTED_HASH`,
41 bc bb e0 ...). The messages are decoded by rosbags. The trials run a stand-in robot node in a
process of its own (tests/bridges/ros2_robot_node.py: the kinematic world behind RobotNode)."""
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh

from bridges.ros2 import interfaces as ifc
from bridges.ros2 import rmw_zenoh as rz
from bridges.ros2 import robot as rr
from bridges.ros2.messages import typestore
from orchestrator.run.cluster import free_port
from orchestrator.run.trial import run_local
from protocol.config import TrialConfig
from services.runtime.bus import zenoh_config
from tests.helpers import comparable

ROOT = Path(__file__).resolve().parents[2]
NODE = ROOT / "tests" / "bridges" / "ros2_robot_node.py"
ADD_TWO_INTS_HASH = "RIHS01_e118de6bf5eeb66a2491b5bda11202e7b68f198d6f67922cf30364858239c81a"     # the document's
SERVICE_EVENT_INFO_HASH = "RIHS01_41bcbbe07a75c9b52bc96bfd5c24d7f0fc0a08c0cb7921b3373c5732345a6f45"  # rosidl's


def test_a_service_type_hash_is_the_one_rmw_zenoh_and_rosidl_publish():
    """A service's hash covers its request, response and event (REP 2011); a `char` field hashes as
    rosidl maps it (uint8), which rosbags alone gets wrong (it would give another hash)."""
    ifc.register_service("example_interfaces/srv/AddTwoInts", "int64 a\nint64 b", "int64 sum")
    assert ifc.hash_rihs01("service_msgs/msg/ServiceEventInfo") == SERVICE_EVENT_INFO_HASH
    assert ifc.hash_rihs01("example_interfaces/srv/AddTwoInts") == ADD_TWO_INTS_HASH
    assert typestore().hash_rihs01("service_msgs/msg/ServiceEventInfo") != SERVICE_EVENT_INFO_HASH   # rosbags' own


def test_the_robot_services_keys_and_tokens_follow_rmw_zenoh():
    key = rr.service_key(2, "/gazelab/robot", "start_action")
    h = ifc.type_hash("gazelab_msgs/srv/StartAction")
    assert key == f"2/gazelab/robot/start_action/gazelab_msgs::srv::dds_::StartAction_/{h}"
    node = rz.Node(2, "f9980ee0495eaafb3e38f0d19e2eae12", 0, "/gazelab", "robot")
    tok = node.entity_token(1, rz.SERVICE, "/gazelab/robot/start_action", "gazelab_msgs/srv/StartAction", h)
    e = rz.parse_token(tok)
    assert (e.kind, e.topic, e.ros_type, e.type_hash) == ("SS", "/gazelab/robot/start_action",
                                                        "gazelab_msgs/srv/StartAction", h)
    assert tok.endswith("/::,10:,:,:,,")


def test_gazelab_msgs_are_the_shipped_ros2_package():
    """Every service in the package's CMakeLists is a .srv file here, and each is registered."""
    cmake = (ifc.PACKAGE_DIR / "CMakeLists.txt").read_text()
    files = sorted(p.relative_to(ifc.PACKAGE_DIR).as_posix() for p in ifc.PACKAGE_DIR.glob("*/*.*"))
    assert all(f'"{f}"' in cmake for f in files) and len(files) == 12
    assert set(rr.SERVICES.values()) == {p.stem for p in (ifc.PACKAGE_DIR / "srv").glob("*.srv")}
    for name in ifc.load_gazelab_msgs():
        assert ifc.type_hash(name).startswith("RIHS01_")


RESULT = {"action": "graspObject", "outcome": "success", "arm_position": "onObject", "hand_status": "grasping",
          "offset_m": 0.0042, "landmark": "obj-3"}
DETECTIONS = {"pan": 12.5, "tilt": -30.25, "fov": [60.0, 40.0],
              "detections": [{"landmark": "obj-1", "kind": "object", "u": 101.125, "v": -3.5},
                             {"landmark": "container-left", "kind": "container", "u": 0.0, "v": 7.0}]}
IMAGE = {"pan": 1.0, "tilt": 2.0, "fov": [60.0, 40.0],
         "image": {"encoding": "png", "width": 4, "height": 2, "data": b"\x89PNG\r\n\x1a\nfake"},
         "legend": [{"landmark": "obj-1", "kind": "object", "hue": 33.0}]}
CASES = [
    ("finish_action", RESULT), ("finish_action", {**RESULT, "offset_m": None, "landmark": None}),
    ("get_frame", DETECTIONS), ("get_frame", IMAGE),
    ("advance", (12.75, [{"t": 12.5, "kind": "placed", "landmark": "obj-2", "container": "container-left"},
                         {"t": 12.7, "kind": "fallen", "landmark": "obj-4", "container": None}])),
    ("spawn_object", "obj-9"),
]


@pytest.mark.parametrize("service, value", CASES, ids=[f"{s}-{i}" for i, (s, _) in enumerate(CASES)])
def test_a_response_decoded_by_rosbags_gives_back_what_the_robot_returned(service, value):
    cdr = rr.serialize(service, "Response", rr.response(service, value))
    decoded = typestore().deserialize_cdr(cdr, f"gazelab_msgs/srv/{rr.SERVICES[service]}_Response")
    assert rr.result(service, decoded) == value


def test_a_request_decoded_by_rosbags_gives_back_the_call():
    cdr = rr.serialize("start_action", "Request",
                       rr.request("start_action", "left", "moveToObject", 1.25, np.array([0.5, -0.125]), "obj-1"))
    req = typestore().deserialize_cdr(cdr, "gazelab_msgs/srv/StartAction_Request")
    arm, action, d, target, lm = rr.call_args("start_action", req)
    assert (arm, action, d, lm) == ("left", "moveToObject", 1.25, "obj-1") and target.tolist() == [0.5, -0.125]
    none = rr.call_args("start_action", typestore().deserialize_cdr(rr.serialize(
        "start_action", "Request", rr.request("start_action", "right", "graspObject", 0.5, None, None)),
        "gazelab_msgs/srv/StartAction_Request"))
    assert none[3] is None and none[4] is None
    assert rr.result("get_landmarks", typestore().deserialize_cdr(
        rr.serialize("get_landmarks", "Response", rr.response("get_landmarks", [("obj-1", "object", np.array([.1, .2, .3]))])),
        "gazelab_msgs/srv/GetLandmarks_Response"))[0][2].tolist() == [.1, .2, .3]


class _Broken:
    """A robot whose head does not move."""
    time = 0.0

    def move_head(self, pan, tilt):
        raise RuntimeError("head motor 2 stalled")


@pytest.fixture
def sessions():
    port = free_port()
    a = zenoh.open(zenoh_config(listen=f"tcp/127.0.0.1:{port}"))
    b = zenoh.open(zenoh_config(connect=f"tcp/127.0.0.1:{port}", mode="client"))
    yield a, b
    b.close()
    a.close()


def test_a_robots_refusal_reaches_the_driver_with_its_reason(sessions):
    """A call travels as an rmw_zenoh query with its attachment; the robot's own error comes back
    named; a real robot (no simulator services) is seen as one from the graph."""
    import threading
    robot_side, driver_side = sessions
    node = rr.RobotNode(robot_side, lambda trial, cfg: _Broken(), simulator=False)
    stop = threading.Event()
    t = threading.Thread(target=node.serve, args=(stop.is_set,), daemon=True)
    t.start()
    try:
        time.sleep(0.5)
        client = rr.RobotClient(driver_side, timeout_s=5)
        assert client.serves("move_head") and not client.simulated
        client.configure("t1", {"seed": 1})
        with pytest.raises(rr.Ros2RobotError, match=r"/gazelab/robot/move_head refused: RuntimeError: head motor 2 stalled"):
            client.move_head(10.0, -20.0)
        assert node.calls == 2 and node.errors == ["move_head: head motor 2 stalled"]
        client.close()
    finally:
        stop.set()
        t.join(5)
        node.close()


def test_no_robot_node_is_named_with_the_service_it_called(sessions):
    _, driver_side = sessions
    client = rr.RobotClient(driver_side, timeout_s=1)
    with pytest.raises(rr.Ros2RobotError, match=r"no ROS 2 service /gazelab/robot/configure \(gazelab_msgs/srv/"
                                                r"Configure, RIHS01_[0-9a-f]{64}\) answered within 1 s"):
        client.configure("t1", {})
    client.close()


@pytest.fixture
def robot_node(request):
    """The stand-in ROS 2 robot in a process of its own, listening on a free port."""
    port = free_port()
    args = [sys.executable, str(NODE), "--listen", f"tcp/127.0.0.1:{port}"] + list(getattr(request, "param", []))
    p = subprocess.Popen(args, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert p.stdout.readline().strip() == "ready", p.stderr.read()
        yield f"tcp/127.0.0.1:{port}"
    finally:
        p.stdin.close()
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            p.kill()


def _without_driver(events):
    for e in events:
        if e["kind"] == "start" and "config" in e.get("data", {}):
            e["data"]["config"] = {k: v for k, v in e["data"]["config"].items() if k != "driver"}
    return events


@pytest.mark.slow
@pytest.mark.parametrize("strategy", ["rug", "oracle"])
def test_a_trial_through_a_ros2_robot_is_the_kinematic_drivers_trial(robot_node, strategy, monkeypatch):
    """The same seed through the ROS 2 driver and the stand-in node (every call a ROS 2 service
    call across processes) gives the event log of the kinematic driver in process, event for event."""
    monkeypatch.setenv("GAZELAB_ROS2_CONNECT", robot_node)
    cfg = dict(seed=5, duration_s=60, strategy=strategy)
    ros = run_local(TrialConfig(driver="ros2", **cfg))
    kin = run_local(TrialConfig(driver="kinematic", **cfg))
    assert ros.summary["status"] == "completed", ros.summary.get("error")
    s_ros, e_ros = comparable(ros.summary, ros.events)
    s_kin, e_kin = comparable(kin.summary, kin.events)
    assert s_ros == s_kin and len(e_ros) > 20
    assert _without_driver(e_ros) == _without_driver(e_kin)


@pytest.mark.slow
def test_a_zenoh_trial_with_its_sim_worker_on_a_ros2_robot_is_the_kinematic_drivers_trial(robot_node, monkeypatch):
    """Over Zenoh the sim role is a worker (`gazelab serve sim`) whose handlers wait for the ROS 2
    robot's replies; they run on its own thread (Service.blocking_io), not on Zenoh's receiving
    threads, which those replies need (on them, the calls timed out)."""
    from orchestrator.run.trial import run_zenoh
    monkeypatch.setenv("GAZELAB_ROS2_CONNECT", robot_node)
    cfg = dict(seed=5, duration_s=60, strategy="rug")
    ros = run_zenoh(TrialConfig(driver="ros2", **cfg))
    kin = run_local(TrialConfig(driver="kinematic", **cfg))
    assert ros.summary["status"] == "completed", ros.summary.get("error")
    assert _without_driver(comparable(ros.summary, ros.events)[1]) == _without_driver(comparable(kin.summary, kin.events)[1])


@pytest.mark.slow
@pytest.mark.parametrize("robot_node", [["--real"]], indirect=True)
def test_a_real_robot_on_ros2_spawns_nothing_and_gives_no_truth(robot_node, monkeypatch):
    """A robot that serves only the robot interface is a real one: the driver spawns nothing through
    it, and the oracle, which needs the ground truth, is refused with the reason."""
    monkeypatch.setenv("GAZELAB_ROS2_CONNECT", robot_node)
    res = run_local(TrialConfig(driver="ros2", seed=5, duration_s=20, strategy="rug"))
    assert res.summary["status"] == "completed" and res.summary["objects_spawned"] == 0
    oracle = run_local(TrialConfig(driver="ros2", seed=5, duration_s=20, strategy="oracle"))
    assert oracle.summary["status"] == "failed"
    assert "needs the ground truth" in oracle.summary["error"] and "'ros2' driver gives none" in oracle.summary["error"]


def test_a_driver_that_reaches_no_ros2_router_says_where_it_looked(monkeypatch):
    monkeypatch.setenv("GAZELAB_ROS2_CONNECT", f"tcp/127.0.0.1:{free_port()}")
    monkeypatch.setattr("robots.ros2.driver.CONNECT_TIMEOUT_MS", 1000)
    res = run_local(TrialConfig(driver="ros2", seed=5, duration_s=20))
    assert res.summary["status"] == "failed"
    assert "reaches no Zenoh router or peer at tcp/127.0.0.1:" in res.summary["error"]
    assert "GAZELAB_ROS2_CONNECT" in res.summary["error"]
