"""rmw_zenoh's wire format, as its design document states it (ros2/rmw_zenoh, docs/design.md,
sections "Topic and Service name mapping to Zenoh key expressions", "Graph Cache", "Publishers";
read at commit 2feea92b2e423b74ae2a4c0171c56ac851db45af). Pure functions, no Zenoh, no CDR:
tests/bridges/test_rmw_zenoh.py rebuilds the document's own examples with them.

* A topic's data key: `<domain_id>/<fully_qualified_name>/<type_name>/<type_hash>`, the name
  without its leading '/', the type as DDS spells it (`std_msgs::msg::dds_::String_`), the hash
  RIHS01 (bridges/ros2/messages.py computes it).
* A node's liveliness token:
  `@ros2_lv/<domain_id>/<session_id>/<node_id>/<node_id>/NN/<enclave>/<namespace>/<node_name>`,
  a publisher's: `.../<node_id>/<entity_id>/MP/<enclave>/<namespace>/<node_name>/<topic>/<type_name>/<type_hash>/<qos>`,
  every name mangled ('/' -> '%'; an empty one is '%').
* A sample's attachment: the sequence number (int64, little-endian), the source timestamp (ns
  since the UNIX epoch, int64, little-endian), the GID's length as one byte (16) and the GID.
* The GID itself the document does not spell; rmw_zenoh's source (src/detail/liveliness_utils.cpp,
  `Entity::Entity`) makes it the XXH3-128 of the entity's whole liveliness token, its low 64 bits
  then its high 64 bits, each as the machine (little-endian) stores them. So does `gid` here,
  so that the GID a ROS 2 node sees in a sample's info is the one it computes from the token.
"""
from __future__ import annotations

import re
import struct
from dataclasses import dataclass

import xxhash

ADMIN_SPACE = "@ros2_lv"
NODE, PUBLISHER, SUBSCRIPTION, SERVICE, CLIENT = "NN", "MP", "MS", "SS", "SC"
KINDS = (NODE, PUBLISHER, SUBSCRIPTION, SERVICE, CLIENT)
GID_SIZE = 16
_ATTACHMENT = struct.Struct("<qqB")
_TYPE = re.compile(r"^([A-Za-z][A-Za-z0-9_]*)/(msg|srv)/([A-Za-z][A-Za-z0-9_]*)$")
_HASH = re.compile(r"^RIHS01_[0-9a-f]{64}$")

# the RMW QoS policy values (rmw/types.h), as the compact QoS string writes them
RELIABLE, BEST_EFFORT = 1, 2
TRANSIENT_LOCAL, VOLATILE = 1, 2
KEEP_LAST, KEEP_ALL = 1, 2


class WireError(ValueError):
    """A name, type, token or attachment that rmw_zenoh's format cannot carry; says which and why."""


def dds_type_name(ros_type: str) -> str:
    """`std_msgs/msg/String` -> `std_msgs::msg::dds_::String_` (the type as rmw_zenoh keys it)."""
    m = _TYPE.match(ros_type)
    if not m:
        raise WireError(f"{ros_type!r} is not a ROS 2 type name (package/msg/Name)")
    pkg, kind, name = m.groups()
    return f"{pkg}::{kind}::dds_::{name}_"


def ros_type_name(dds_type: str) -> str:
    """The inverse of `dds_type_name`."""
    m = re.match(r"^([A-Za-z][A-Za-z0-9_]*)::(msg|srv)::dds_::([A-Za-z][A-Za-z0-9_]*)_$", dds_type)
    if not m:
        raise WireError(f"{dds_type!r} is not a DDS type name (package::msg::dds_::Name_)")
    return "/".join(m.groups())


def mangle(name: str) -> str:
    """A name in a liveliness token: each '/' replaced by '%' (an empty name is '%')."""
    return name.replace("/", "%") if name else "%"


def demangle(chunk: str) -> str:
    return chunk.replace("%", "/")


_TOKEN = re.compile(r"[^A-Za-z0-9_]+")


def ros_token(part: str) -> str:
    """A gazelab key part (letters, digits, `_ . -`) as one token of a ROS 2 name: other characters
    become '_', no '__', never a leading digit (ROS 2's topic name rules)."""
    t = re.sub(r"_+", "_", _TOKEN.sub("_", part)).strip("_") or "x"
    return f"t{t}" if t[0].isdigit() else t


def check_name(name: str) -> str:
    """A fully qualified ROS 2 name: '/' then tokens of letters, digits and '_', none starting with a digit."""
    tokens = name.split("/")
    if not name.startswith("/") or name == "/" or any(
            not re.match(r"^[A-Za-z_][A-Za-z0-9_]*$", t) or "__" in t for t in tokens[1:]):
        raise WireError(f"{name!r} is not a fully qualified ROS 2 name (/token/token..., tokens of letters, "
                        "digits and '_', none starting with a digit)")
    return name


def topic_key(domain_id: int, name: str, ros_type: str, type_hash: str) -> str:
    """The key a topic's samples travel on: `<domain_id>/<fully_qualified_name>/<type_name>/<type_hash>`."""
    if not _HASH.match(type_hash):
        raise WireError(f"{type_hash!r} is not a RIHS01 type hash")
    return f"{int(domain_id)}/{check_name(name)[1:]}/{dds_type_name(ros_type)}/{type_hash}"


@dataclass(frozen=True)
class QoS:
    """The QoS policies the compact string carries (rmw_zenoh's `qos_to_keyexpr`): a policy at its
    default is left empty, the depth is always written; deadline, lifespan and liveliness are at
    their defaults (rmw_zenoh implements none of them). Defaults: reliable, volatile, keep last 10."""
    reliability: int = RELIABLE
    durability: int = VOLATILE
    history: int = KEEP_LAST
    depth: int = 10

    def keyexpr(self) -> str:
        rel = "" if self.reliability == RELIABLE else str(self.reliability)
        dur = "" if self.durability == VOLATILE else str(self.durability)
        hist = "" if self.history == KEEP_LAST else str(self.history)
        return f"{rel}:{dur}:{hist},{int(self.depth)}:,:,:,,"

    @classmethod
    def parse(cls, text: str) -> "QoS":
        parts = text.split(":")
        if len(parts) != 6 or "," not in parts[2]:
            raise WireError(f"{text!r} is not a compact QoS string (rel:dur:hist,depth:dl_s,dl_ns:ls_s,ls_ns:lv,lv_s,lv_ns)")
        hist, _, depth = parts[2].partition(",")
        return cls(int(parts[0] or RELIABLE), int(parts[1] or VOLATILE), int(hist or KEEP_LAST), int(depth))


@dataclass(frozen=True)
class Node:
    """A ROS 2 node as rmw_zenoh's graph sees it: its session, id, enclave, namespace, name, domain."""
    domain_id: int
    session_id: str          # the Zenoh session id, as Zenoh prints it (hex)
    node_id: int
    namespace: str           # "/" or "/a/b"
    name: str
    enclave: str = ""

    def token(self) -> str:
        ns = "" if self.namespace == "/" else self.namespace
        return "/".join([ADMIN_SPACE, str(self.domain_id), self.session_id, str(self.node_id), str(self.node_id),
                         NODE, mangle(self.enclave), mangle(ns), self.name])

    def entity_token(self, entity_id: int, kind: str, topic: str, ros_type: str, type_hash: str,
                     qos: QoS = QoS()) -> str:
        """The liveliness token of one of this node's publishers (MP), subscriptions (MS), ..."""
        if kind not in KINDS[1:]:
            raise WireError(f"entity kind {kind!r} is not one of {', '.join(KINDS[1:])}")
        ns = "" if self.namespace == "/" else self.namespace
        return "/".join([ADMIN_SPACE, str(self.domain_id), self.session_id, str(self.node_id), str(entity_id), kind,
                         mangle(self.enclave), mangle(ns), self.name, mangle(check_name(topic)),
                         dds_type_name(ros_type), type_hash, qos.keyexpr()])


@dataclass(frozen=True)
class Entity:
    """A liveliness token read back: what `ros2 node list` / `ros2 topic list -t` would show of it."""
    domain_id: int
    session_id: str
    node_id: int
    entity_id: int
    kind: str
    enclave: str
    namespace: str
    node_name: str
    topic: str | None = None
    ros_type: str | None = None
    type_hash: str | None = None
    qos: QoS | None = None


def parse_token(key: str) -> Entity:
    """Read an rmw_zenoh liveliness token (the inverse of `Node.token` / `Node.entity_token`)."""
    parts = str(key).split("/")
    if len(parts) < 9 or parts[0] != ADMIN_SPACE or any(not p for p in parts):
        raise WireError(f"{key!r} is not an rmw_zenoh liveliness token ({ADMIN_SPACE}/<domain>/<session>/<node>/<entity>/<kind>/...)")
    kind = parts[5]
    if kind not in KINDS:
        raise WireError(f"{key!r}: entity kind {kind!r} is not one of {', '.join(KINDS)}")
    ns = demangle(parts[7])
    base = dict(domain_id=int(parts[1]), session_id=parts[2], node_id=int(parts[3]), entity_id=int(parts[4]),
                kind=kind, enclave="" if parts[6] == "%" else demangle(parts[6]),
                namespace=ns if ns != "/" else "/", node_name=parts[8])
    if kind == NODE:
        if len(parts) != 9:
            raise WireError(f"{key!r}: a node's token has 9 chunks, this one {len(parts)}")
        return Entity(**base)
    if len(parts) != 13:
        raise WireError(f"{key!r}: a {kind} token has 13 chunks, this one {len(parts)}")
    return Entity(**base, topic=demangle(parts[9]), ros_type=ros_type_name(parts[10]), type_hash=parts[11],
                  qos=QoS.parse(parts[12]))


def gid(token: str) -> bytes:
    """The entity's GID: XXH3-128 of its liveliness token, low 64 bits then high, little-endian."""
    return xxhash.xxh3_128_intdigest(token.encode()).to_bytes(GID_SIZE, "little")


def attachment(sequence_number: int, source_timestamp_ns: int, source_gid: bytes) -> bytes:
    """A sample's attachment: int64 seq, int64 timestamp (ns since the epoch), GID length, GID."""
    if len(source_gid) != GID_SIZE:
        raise WireError(f"a GID has {GID_SIZE} bytes, this one {len(source_gid)}")
    return _ATTACHMENT.pack(sequence_number, source_timestamp_ns, GID_SIZE) + bytes(source_gid)


def parse_attachment(data: bytes) -> tuple[int, int, bytes]:
    """(sequence number, source timestamp in ns, GID) from a sample's attachment."""
    data = bytes(data)
    if len(data) != _ATTACHMENT.size + GID_SIZE:
        raise WireError(f"an attachment has {_ATTACHMENT.size + GID_SIZE} bytes, this one {len(data)}")
    seq, ts, n = _ATTACHMENT.unpack_from(data)
    if n != GID_SIZE:
        raise WireError(f"attachment's GID length is {n}, not {GID_SIZE}")
    return seq, ts, data[_ATTACHMENT.size:]
