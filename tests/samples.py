"""Sample messages for the protocol's tests: one valid message of every type in the schemas
(`VALID`, built from `EVENT`, `CAMERA`, `BELIEF`), every field path in a message (`paths`) and a
copy with one field changed (`set_path`). Read by tests/protocol/test_fuzz.py and tests/protocol/test_protocol_schema.py."""
import copy

import numpy as np

from protocol.messages import make

EVENT = dict(seq=3, t=1.5, kind="frame", acting=["left"], frame=True, commands={"left": 2, "right": -1},
             arm_results=[{"arm": "left", "action": "graspObject", "outcome": "success", "arm_position": "onObject",
                           "hand_status": "grasping", "landmark": "obj-1", "offset_m": 0.01}],
             world=[{"t": 1.0, "kind": "placed", "landmark": "obj-2", "container": "box-1"}],
             truth=[{"landmark": "obj-1", "kind": "object", "xy": [0.1, 0.2]}])
CAMERA = {"pan": 0.1, "tilt": -0.2, "fixation": [0.1, 0.2, 0.3], "fov": [60.0, 40.0],
          "detections": [{"landmark": "obj-1", "kind": "object", "u": 10.0, "v": 20.0}]}
BELIEF = {"id": "obj-1", "kind": "object", "particles": np.arange(20.0).reshape(10, 2), "last_seen": 1.0}

# one valid message of every type in SCHEMAS
VALID = {
    "control": make("control", command="start"),
    "assign": make("assign", trial="t1", role="sim", config={"seed": 1}),
    "release": make("release", trial="t1"),
    "ready": make("ready", service="sim", worker="w1"),
    "event": make("event", **EVENT, camera=CAMERA),
    "log": make("log", records=[{"seq": 1, "t": 0.5, "source": "sim", "kind": "fixation",
                                         "data": {"landmark": None, "target": [0.45, 0.0, 0.02], "seen": []}}]),
    "summary": make("summary", summary={"placed": 3}),
    "observations": make("observations", seq=3, t=1.5, fixation=[0.1, 0.2, 0.3], event={k: v for k, v in EVENT.items()},
                         observations=[{"landmark": "obj-1", "kind": "object", "omega": [0.1, 0.2],
                                        "geometry": [1.0, 2.0, 3.0, 4.0, 5.0], "new": True}]),
    "beliefs": make("beliefs", seq=3, t=1.5, frame=True, acting=["left"], arm_results=[],
                    commands={"left": 2, "right": -1}, landmarks=[BELIEF]),
    "arm_command": make("arm_command", seq=2, arm="left", action="moveToObject", landmark="obj-1", target=[0.1, 0.2],
                        state={"armPosition": "onTable", "handStatus": "empty", "tableStatus": "objectsOnTable"},
                        values={"moveToObject": 1.0}, hand_target=[0.1, 0.2], at_object=None, held=None, p_success=0.5),
    "gaze_command": make("gaze_command", seq=2, target=[0.1, 0.2, 0.3], landmark="obj-1", strategy="rug",
                         decision={"arms": {"left": {"landmark": "obj-1", "score": 0.5}, "right": None},
                                   "allocated": "left", "search": False}, search=False),
    "error": make("error", service="sim", error="x", fatal=False, count=1),
    "results": make("results", key="gazelab/@results/trial/t1", ok=True, result={"trial_id": "t1"}, error=None),
}
TYPES = sorted(VALID)


def paths(x, path=()):
    """Every field path in a message (maps and lists, down to the leaves)."""
    if isinstance(x, dict):
        for k, v in x.items():
            yield path + (k,)
            yield from paths(v, path + (k,))
    elif isinstance(x, list):
        for i, v in enumerate(x):
            yield path + (i,)
            yield from paths(v, path + (i,))


def set_path(msg, path, value):
    """A deep copy of `msg` with the field at `path` set to `value`."""
    m = copy.deepcopy(msg)
    node = m
    for p in path[:-1]:
        node = node[p]
    node[path[-1]] = value
    return m
