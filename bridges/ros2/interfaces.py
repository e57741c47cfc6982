"""ROS 2 interfaces beyond the standard messages: gazelab's own package `gazelab_msgs` (the
services a robot serves for the ROS 2 driver, docs/ros2.md) and the type hash of any service.

`gazelab_msgs/` beside this module is a ROS 2 interface package as it is: a ROS 2 user builds it
with colcon on the robot's side, and gazelab reads the same `.msg` and `.srv` files into rosbags'
type store here, so both sides serialise the same CDR and compute the same type hashes.

A service's type hash (REP 2011, RIHS01) is the hash of the service's type description, whose
fields are `request_message`, `response_message` and `event_message` (`<Name>_Event`: a
`service_msgs/ServiceEventInfo info` and bounded sequences `request[<=1]`, `response[<=1]`), as
rosidl generates it. rosbags has no services, so `register_service` builds those four types as
messages. It also computes a `char` field as `char` (type id 13), where rosidl, which maps a
`.msg` file's `char` to IDL `uint8`, computes type id 3: `hash_rihs01` here corrects that while it
hashes. tests/bridges/test_ros2_driver.py checks both against published values: the hash rmw_zenoh's
design document prints for `example_interfaces/srv/AddTwoInts`, and `service_msgs/msg/ServiceEventInfo`'s
hash as rosidl's generated code pins it.
"""
from __future__ import annotations

import threading
from functools import lru_cache
from pathlib import Path

from rosbags.typesys import get_types_from_msg
import rosbags.typesys.store as _store

from bridges.ros2.messages import typestore

PACKAGE = "gazelab_msgs"
PACKAGE_DIR = Path(__file__).with_name(PACKAGE)
_lock = threading.Lock()


def _unmsg(obj):
    """rosbags names every parsed type `pkg/msg/Name`; a service's parts are `pkg/srv/Name_...`."""
    if isinstance(obj, str):
        return obj.replace("/srv/msg/", "/srv/")
    if isinstance(obj, tuple):
        return tuple(_unmsg(x) for x in obj)
    if isinstance(obj, list):
        return [_unmsg(x) for x in obj]
    return obj


def split_srv(text: str) -> tuple[str, str]:
    """A `.srv` file's request and response definitions (the two sides of its `---`)."""
    lines = text.splitlines()
    cut = [i for i, line in enumerate(lines) if line.strip() == "---"]
    if len(cut) != 1:
        raise ValueError(f"a .srv definition has one '---' line between request and response, this one {len(cut)}")
    return "\n".join(lines[:cut[0]]), "\n".join(lines[cut[0] + 1:])


def register_service(srv_type: str, request: str, response: str, store=None) -> None:
    """Register `pkg/srv/Name` as rosidl describes a service: `Name_Request`, `Name_Response`,
    `Name_Event` and the service type itself (the three as its fields)."""
    store = store or typestore()
    if srv_type in store.fielddefs:
        return
    types = {}
    types.update(get_types_from_msg(request, f"{srv_type}_Request"))
    types.update(get_types_from_msg(response, f"{srv_type}_Response"))
    types.update(get_types_from_msg("service_msgs/msg/ServiceEventInfo info\n"
                                    f"{srv_type}_Request[<=1] request\n{srv_type}_Response[<=1] response",
                                    f"{srv_type}_Event"))
    types.update(get_types_from_msg(f"{srv_type}_Request request_message\n{srv_type}_Response response_message\n"
                                    f"{srv_type}_Event event_message", srv_type))
    store.register({_unmsg(k): _unmsg(v) for k, v in types.items()})


def hash_rihs01(ros_type: str, store=None) -> str:
    """RIHS01_<sha256> of a message or service type, as rosidl computes it (`char` as uint8)."""
    store = store or typestore()
    with _lock:
        saved = _store.TIDMAP["char"]
        _store.TIDMAP["char"] = _store.TIDMAP["uint8"]
        try:
            return store.hash_rihs01(ros_type)
        finally:
            _store.TIDMAP["char"] = saved


@lru_cache(maxsize=1)
def load_gazelab_msgs() -> tuple[str, ...]:
    """Register gazelab_msgs' messages and services in the bridge's type store; their type names."""
    store = typestore()
    names = []
    msgs = {}
    for path in sorted((PACKAGE_DIR / "msg").glob("*.msg")):
        msgs.update(get_types_from_msg(path.read_text(), f"{PACKAGE}/msg/{path.stem}"))
    store.register(msgs)
    names += list(msgs)
    for path in sorted((PACKAGE_DIR / "srv").glob("*.srv")):
        name = f"{PACKAGE}/srv/{path.stem}"
        request, response = split_srv(path.read_text())
        register_service(name, request, response, store)
        names.append(name)
    return tuple(names)


@lru_cache(maxsize=None)
def type_hash(ros_type: str) -> str:
    """The RIHS01 hash of a gazelab_msgs (or standard) message or service type."""
    load_gazelab_msgs()
    return hash_rihs01(ros_type)


def new(ros_type: str, **fields):
    """A message of a registered type (gazelab_msgs loaded first)."""
    load_gazelab_msgs()
    return typestore().types[ros_type](**fields)
