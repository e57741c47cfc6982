"""gazelab's messages as ROS 2 messages (bridges/ros2/messages.py): what the bridge serialises decodes,
with rosbags' own CDR reader, to the values gazelab sent; the type hashes are Jazzy's."""
import math

import numpy as np
import pytest

from bridges.ros2 import messages as rm
from protocol import image
from protocol.codec import encode, receive
from tests.samples import VALID


def wire(msg: dict) -> dict:
    """A gazelab message as a receiver holds it: through the codec and back (particles become float32)."""
    return receive(encode(msg), msg["type"])


def roundtrip(out: rm.Out):
    data = rm.serialize(out.msg, out.ros_type)
    assert data[:4] == b"\x00\x01\x00\x00"          # CDR, little-endian, the encapsulation header rmw_zenoh carries
    return rm.deserialize(data, out.ros_type)


# RIHS01 of Jazzy's interfaces as a Jazzy installation reports them (`ros2 topic info --verbose`);
# std_msgs/msg/String's is also the one rmw_zenoh's design document prints (tests/bridges/test_rmw_zenoh.py)
JAZZY_HASHES = {
    "std_msgs/msg/String": "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18",
    "geometry_msgs/msg/PointStamped": "RIHS01_4c0296af86e01e562e9e0405d138a01537247580076c58ea38d7923ac1045897",
    "sensor_msgs/msg/CompressedImage": "RIHS01_15640771531571185e2efc8a100baf923961a4d15d5569652e6cb6691e8e371a",
    "sensor_msgs/msg/Image": "RIHS01_d31d41a9a4c4bc8eae9be757b0beed306564f7526c88ea6a4588fb9582527d47",
    "visualization_msgs/msg/MarkerArray": "RIHS01_86cb8800b6fb05b5eff1abd7a56f62a5641d3ae9a1c29e78e67e704f1d067dcf",
    "visualization_msgs/msg/Marker": "RIHS01_45b13ccf791f225962bf74e746f9644518855d783a6f42ba0cc14fde2b4f3ce0",
    "geometry_msgs/msg/Point": "RIHS01_6963084842a9b04494d6b2941d11444708d892da2f4b09843b9c43f42a7f6881",
    "sensor_msgs/msg/JointState": "RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e",
}


@pytest.mark.parametrize("ros_type", sorted(JAZZY_HASHES))
def test_type_hashes_are_jazzys(ros_type):
    assert rm.type_hash(ros_type) == JAZZY_HASHES[ros_type]


def test_every_type_the_bridge_publishes_has_a_pinned_hash():
    assert set(rm.TYPES) <= set(JAZZY_HASHES)


def test_the_fixation_target_decodes_to_the_point_sent():
    cmd = wire(VALID["gaze_command"])
    [out] = rm.from_gaze_command(cmd, t=12.345678901)
    assert (out.topic, out.ros_type) == ("gaze/target", "geometry_msgs/msg/PointStamped")
    m = roundtrip(out)
    assert [m.point.x, m.point.y, m.point.z] == cmd["target"]
    assert (m.header.stamp.sec, m.header.stamp.nanosec, m.header.frame_id) == (12, 345678901, rm.FRAME_ID)


def test_an_arm_command_decodes_to_its_action_and_target():
    cmd = wire(VALID["arm_command"])
    action, target = rm.from_arm_command(cmd, t=2.5)
    assert (action.topic, target.topic) == ("arm/left/action", "arm/left/target")
    assert roundtrip(action).data == "moveToObject"
    p = roundtrip(target).point
    assert [p.x, p.y, p.z] == [*cmd["target"], 0.0]
    assert len(rm.from_arm_command({**cmd, "action": "noAction", "target": None}, t=2.5)) == 1


def test_beliefs_decode_to_their_particle_clouds():
    rng = np.random.default_rng(1)
    lms = [{"id": f"obj-{i}", "kind": k, "particles": rng.uniform(-0.5, 0.5, (50, 2)), "last_seen": 1.0}
           for i, k in enumerate(("object", "container", "object"))]
    b = wire({**VALID["beliefs"], "landmarks": lms})
    [out] = rm.from_beliefs(b)
    m = roundtrip(out)
    assert m.markers[0].action == rm.MARKER_DELETEALL            # landmarks gone since the last message leave RViz
    assert [mk.ns for mk in m.markers[1:]] == ["obj-0", "obj-1", "obj-2"]
    for mk, lm in zip(m.markers[1:], b["landmarks"]):
        assert mk.type == rm.MARKER_POINTS and mk.action == rm.MARKER_ADD and mk.id == rm.marker_id(lm["id"])
        got = np.array([[p.x, p.y] for p in mk.points])
        assert np.array_equal(got, np.asarray(lm["particles"], dtype=np.float64))    # float32 on the wire, exact in float64
        assert all(p.z == 0.0 for p in mk.points)
    assert m.markers[2].color.b > m.markers[2].color.r            # a container's colour is not an object's


def test_a_detection_frame_gives_the_heads_joint_state():
    ev = wire(VALID["event"])
    [js] = rm.from_event(ev)
    m = roundtrip(js)
    assert list(m.name) == ["head_pan", "head_tilt"]
    assert np.allclose(m.position, [math.radians(ev["camera"]["pan"]), math.radians(ev["camera"]["tilt"])], rtol=0, atol=1e-15)
    assert rm.from_event({**ev, "frame": False, "camera": None}) == []


def test_an_image_frame_decodes_to_the_picture_sent():
    pytest.importorskip("cv2")
    rgb = np.random.default_rng(2).integers(0, 256, (48, 64, 3), dtype=np.uint8)
    cam = {k: v for k, v in VALID["event"]["camera"].items() if k != "detections"}
    ev = wire({**VALID["event"], "camera": {**cam, "image": image.encode(rgb),
                                            "legend": [{"landmark": "obj-1", "kind": "object", "hue": 30.0}]}})
    js, img = rm.from_event(ev)
    assert (img.topic, img.ros_type) == ("camera/image/compressed", "sensor_msgs/msg/CompressedImage")
    m = roundtrip(img)
    assert m.format == "png" and bytes(m.data) == ev["camera"]["image"]["data"]
    assert np.array_equal(image.decode({"encoding": "png", "width": 64, "height": 48, "data": bytes(m.data)}), rgb)
