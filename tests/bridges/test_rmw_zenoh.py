"""rmw_zenoh's wire format (bridges/ros2/rmw_zenoh.py) against the examples of its design document
(ros2/rmw_zenoh, docs/design.md at 2feea92b2e423b74ae2a4c0171c56ac851db45af: "Topic and Service name
mapping to Zenoh key expressions", "Graph Cache", "Publishers"). Each expected string below is the
document's own, copied from it; the code rebuilds it from the parts the document names."""
import struct

import pytest

from bridges.ros2 import rmw_zenoh as rz
from bridges.ros2.messages import type_hash

STRING = "std_msgs/msg/String"
STRING_HASH = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"   # the document's
ADD_TWO_INTS = "example_interfaces/srv/AddTwoInts"
ADD_TWO_INTS_HASH = "RIHS01_e118de6bf5eeb66a2491b5bda11202e7b68f198d6f67922cf30364858239c81a"   # the document's

# "Examples using the demo_nodes_cpp package" (topic and service keys)
KEYS = [
    ((0, "/chatter", STRING, STRING_HASH),
     "0/chatter/std_msgs::msg::dds_::String_/RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"),
    ((0, "/robot1/chatter", STRING, STRING_HASH),
     "0/robot1/chatter/std_msgs::msg::dds_::String_/RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"),
    ((2, "/add_two_ints", ADD_TWO_INTS, ADD_TWO_INTS_HASH),
     "2/add_two_ints/example_interfaces::srv::dds_::AddTwoInts_/RIHS01_e118de6bf5eeb66a2491b5bda11202e7b68f198d6f67922cf30364858239c81a"),
]


@pytest.mark.parametrize("parts, key", KEYS)
def test_topic_and_service_keys_are_the_documents(parts, key):
    assert rz.topic_key(*parts) == key


def test_the_string_type_hash_we_compute_is_the_documents():
    """RIHS01 of std_msgs/msg/String from rosbags' Jazzy definitions equals the hash the document prints."""
    assert type_hash(STRING) == STRING_HASH


# "Graph Cache": the liveliness tokens of the demo nodes, domain 2
LISTENER = rz.Node(2, "aac3178e146ba6f1fc6e6a4085e77f21", 0, "/", "listener")
TALKER = rz.Node(2, "8b20917502ee955ac4476e0266340d5c", 0, "/", "talker")
SERVER = rz.Node(2, "f9980ee0495eaafb3e38f0d19e2eae12", 0, "/", "add_two_ints_server")
CLIENT = rz.Node(2, "e1dc8d1b45ae8717fce78689cc655685", 0, "/", "add_two_ints_client")
TOKENS = [
    (LISTENER.token(), "@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/0/NN/%/%/listener"),
    (LISTENER.entity_token(10, rz.SUBSCRIPTION, "/chatter", STRING, STRING_HASH, rz.QoS(depth=10)),
     "@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/10/MS/%/%/listener/%chatter/std_msgs::msg::dds_::String_/"
     "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18/::,10:,:,:,,"),
    (TALKER.entity_token(10, rz.PUBLISHER, "/chatter", STRING, STRING_HASH, rz.QoS(depth=7)),
     "@ros2_lv/2/8b20917502ee955ac4476e0266340d5c/0/10/MP/%/%/talker/%chatter/std_msgs::msg::dds_::String_/"
     "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18/::,7:,:,:,,"),
    (SERVER.entity_token(10, rz.SERVICE, "/add_two_ints", ADD_TWO_INTS, ADD_TWO_INTS_HASH),
     "@ros2_lv/2/f9980ee0495eaafb3e38f0d19e2eae12/0/10/SS/%/%/add_two_ints_server/%add_two_ints/"
     "example_interfaces::srv::dds_::AddTwoInts_/"
     "RIHS01_e118de6bf5eeb66a2491b5bda11202e7b68f198d6f67922cf30364858239c81a/::,10:,:,:,,"),
    (CLIENT.entity_token(10, rz.CLIENT, "/add_two_ints", ADD_TWO_INTS, ADD_TWO_INTS_HASH),
     "@ros2_lv/2/e1dc8d1b45ae8717fce78689cc655685/0/10/SC/%/%/add_two_ints_client/%add_two_ints/"
     "example_interfaces::srv::dds_::AddTwoInts_/"
     "RIHS01_e118de6bf5eeb66a2491b5bda11202e7b68f198d6f67922cf30364858239c81a/::,10:,:,:,,"),
]


@pytest.mark.parametrize("made, documented", TOKENS)
def test_liveliness_tokens_are_the_documents(made, documented):
    assert made == documented


@pytest.mark.parametrize("made, documented", TOKENS)
def test_a_documented_token_reads_back_into_its_parts(made, documented):
    e = rz.parse_token(documented)
    assert e.domain_id == 2 and e.node_id == 0 and e.enclave == "" and e.namespace == "/"
    if e.kind == rz.NODE:
        assert (e.entity_id, e.node_name, e.topic) == (0, "listener", None)
    else:
        assert e.entity_id == 10 and e.topic in ("/chatter", "/add_two_ints")
        assert e.ros_type in (STRING, ADD_TWO_INTS) and e.type_hash in (STRING_HASH, ADD_TWO_INTS_HASH)
        assert e.qos.keyexpr() == documented.rsplit("/", 1)[1]


def test_a_namespaced_node_mangles_its_namespace_and_topic():
    node = rz.Node(0, "ab12", 3, "/gazelab", "bridge")
    assert node.token() == "@ros2_lv/0/ab12/3/3/NN/%/%gazelab/bridge"
    tok = node.entity_token(4, rz.PUBLISHER, "/gazelab/t1/gaze/target", "geometry_msgs/msg/PointStamped",
                            STRING_HASH, rz.QoS(durability=rz.TRANSIENT_LOCAL, depth=1))
    assert tok.split("/")[6:10] == ["%", "%gazelab", "bridge", "%gazelab%t1%gaze%target"]
    e = rz.parse_token(tok)
    assert (e.namespace, e.topic, e.qos) == ("/gazelab", "/gazelab/t1/gaze/target",
                                             rz.QoS(durability=rz.TRANSIENT_LOCAL, depth=1))
    assert tok.endswith("/:1:,1:,:,:,,")


@pytest.mark.parametrize("bad", ["@ros2_lv/0/ab/0/0/XX/%/%/n", "ros2_lv/0/ab/0/0/NN/%/%/n", "@ros2_lv/0/ab/0/0/NN/%/%",
                                 "@ros2_lv/0/ab/0/1/MP/%/%/n/%t/std_msgs::msg::dds_::String_/" + STRING_HASH])
def test_a_malformed_token_is_refused_saying_why(bad):
    with pytest.raises(rz.WireError, match="token|kind"):
        rz.parse_token(bad)


@pytest.mark.parametrize("name", ["chatter", "/9lives", "/a//b", "/a/", "/a-b", "/a__b"])
def test_a_name_ros_2_would_refuse_is_refused(name):
    with pytest.raises(rz.WireError, match="fully qualified ROS 2 name"):
        rz.topic_key(0, name, STRING, STRING_HASH)


@pytest.mark.parametrize("part, token", [("t3f9a0c", "t3f9a0c"), ("quick-rug.0001", "quick_rug_0001"),
                                         ("0abc", "t0abc"), ("a--b", "a_b")])
def test_a_trial_id_becomes_a_ros_name_token(part, token):
    assert rz.ros_token(part) == token
    rz.check_name(f"/gazelab/{rz.ros_token(part)}")


def test_the_attachment_is_the_documents_layout():
    """"8 bytes for the sequence number (int64_t), little-endian; 8 bytes for the timestamp (ns since
    the UNIX epoch, int64_t), little-endian; 1 byte for the length of the publisher GID (16); 16 bytes
    for the publisher GID"."""
    gid = rz.gid(TALKER.token())
    a = rz.attachment(7, 1_734_567_890_123_456_789, gid)
    assert len(a) == 8 + 8 + 1 + 16
    assert a[:8] == (7).to_bytes(8, "little") and a[8:16] == (1_734_567_890_123_456_789).to_bytes(8, "little")
    assert a[16] == 16 and a[17:] == gid
    assert rz.parse_attachment(a) == (7, 1_734_567_890_123_456_789, gid)
    with pytest.raises(rz.WireError, match="GID length"):
        rz.parse_attachment(a[:16] + b"\x0f" + a[17:])
    with pytest.raises(rz.WireError, match="33 bytes"):
        rz.parse_attachment(a[:-1])


def test_the_gid_is_the_xxh3_128_of_the_token_low_half_first():
    """rmw_zenoh (src/detail/liveliness_utils.cpp) copies XXH3-128's low64 then high64 into the GID."""
    import xxhash
    tok = TALKER.entity_token(10, rz.PUBLISHER, "/chatter", STRING, STRING_HASH, rz.QoS(depth=7))
    h = xxhash.xxh3_128(tok.encode())
    low, high = struct.unpack("<QQ", rz.gid(tok))
    assert (high << 64) | low == h.intdigest()
    assert rz.gid(tok) != rz.gid(TALKER.token())
