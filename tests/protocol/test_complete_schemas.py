"""Complete schemas (issue 20, item 3): the TrialConfig, the robot description and every log
record's data are typed definitions in the exported JSON Schema, and the cross-field rules of
PROTOCOL.md (a frame carries a camera, numbers are finite) are in it, so that a validator written
apart from ours (`jsonschema`) enforces them."""
from __future__ import annotations

import copy
import math

import jsonschema
import pytest

from protocol import document, schema
from protocol.codec import decode, receive
from protocol.config import TrialConfig
from robots.description import load_robot, shipped_robot, shipped_robots
from tests.helpers import published_payloads


@pytest.fixture(scope="module")
def defs_validator():
    doc = document.json_schema()
    jsonschema.Draft202012Validator.check_schema(doc)
    return doc, jsonschema.Draft202012Validator(doc)


def part(doc, name):
    """A validator of one definition of the document (its refs resolved in the document)."""
    return jsonschema.Draft202012Validator({"$ref": f"#/$defs/{name}", "$defs": doc["$defs"]})


@pytest.fixture(scope="module")
def kinematic_traffic():
    """Every payload of short kinematic trials: pick & place (a model with search, the oracle) and Johansson's task."""
    seen = published_payloads((
        TrialConfig(strategy="rug", seed=3, duration_s=40, visual_search="on", fov=(25.0, 20.0), driver="kinematic"),
        TrialConfig(strategy="oracle", seed=2, duration_s=60, driver="kinematic"),
        TrialConfig(task="johansson", strategy="rug", seed=1, duration_s=60, driver="sapien")))
    return [document.jsonable(receive(p, decode(p)["type"])) for p in seen]


@pytest.mark.slow
def test_every_log_record_kind_validates_by_its_typed_data(defs_validator, kinematic_traffic):
    doc, v = defs_validator
    kinds = set()
    for msg in kinematic_traffic:
        v.validate(msg)
        if msg["type"] == "log":
            kinds |= {r["kind"] for r in msg["records"]}
    assert {"start", "end", "action", "outcome", "decision", "fixation", "spawned", "placed", "lifted",
            "set_down", "replaced"} <= kinds, kinds
    assert set(kinds) <= set(schema.LOG_DATA)


def _first(traffic, typ, pred=lambda m: True):
    return copy.deepcopy(next(m for m in traffic if m["type"] == typ and pred(m)))


def _errors(v, msg):
    """What is wrong with a message, validated by the definition its `type` names (so that the
    errors name fields, not the top level's `oneOf`)."""
    doc = v.schema
    name = schema.MESSAGES[msg["type"]].__name__
    return [(list(e.absolute_path), e.message) for e in part(doc, name).iter_errors(msg)]


@pytest.mark.slow
def test_a_frame_needs_a_camera_and_only_a_frame_has_one(defs_validator, kinematic_traffic):
    doc, v = defs_validator
    frame = _first(kinematic_traffic, "event", lambda m: m["frame"])
    del frame["camera"]
    assert any("camera" in msg for _, msg in _errors(v, frame))
    arm = _first(kinematic_traffic, "event", lambda m: m["frame"])
    arm["frame"] = False                              # an arm's event that carries a camera
    assert _errors(v, arm)
    cam = _first(kinematic_traffic, "event", lambda m: m["frame"])
    cam["camera"]["legend"] = []                      # a detection frame with an image frame's legend
    assert _errors(v, cam)


@pytest.mark.slow
@pytest.mark.parametrize("where", [("t",), ("camera", "pan"), ("camera", "fov", 0)])
def test_numbers_are_finite_nan_and_infinity_refused(defs_validator, kinematic_traffic, where):
    doc, v = defs_validator
    for bad in (math.nan, math.inf, -math.inf):
        ev = _first(kinematic_traffic, "event", lambda m: m["frame"])
        node = ev
        for k in where[:-1]:
            node = node[k]
        node[where[-1]] = bad
        errs = _errors(v, ev)
        assert errs, (where, bad)


def test_the_config_is_typed(defs_validator):
    doc, v = defs_validator
    cfg = part(doc, "TrialConfig")
    cfg.validate(TrialConfig().to_dict())
    cfg.validate({})                                  # every field has its default
    for bad, field in [({"noise": math.nan}, "noise"), ({"strategy": "psychic"}, "strategy"),
                       ({"threshold_cm": 0}, "threshold_cm"), ({"seed": -1}, "seed"), ({"particles": 2.5}, "particles"),
                       ({"fov": [60, 200]}, "fov"), ({"colour": "red"}, "colour"),
                       ({"task": "johansson", "frames": "images"}, "frames"),
                       ({"task": "johansson", "visual_search": "on"}, "visual_search")]:
        errs = list(cfg.iter_errors({**TrialConfig().to_dict(), **bad}))
        assert errs, bad
        named = {str(p) for e in errs for p in e.absolute_path} | {m for e in errs for m in [e.message]}
        assert any(field in n for n in named), (bad, named)


@pytest.mark.slow
def test_the_config_is_typed_in_assignments_and_start_records(defs_validator, kinematic_traffic):
    doc, v = defs_validator
    start = _first(kinematic_traffic, "log", lambda m: m["records"][0]["kind"] == "start")
    start["records"][0]["data"]["config"]["noise"] = -1.0
    assert _errors(v, start)


def test_the_robot_description_is_typed(defs_validator):
    doc, v = defs_validator
    rc = part(doc, "RobotContent")
    for name in shipped_robots():
        rc.validate(load_robot(shipped_robot(name)).raw)
    raw = load_robot(shipped_robot("gazebot")).raw
    for mutate, field in [(lambda r: r.pop("camera"), "camera"),
                          (lambda r: r["containers"].__setitem__("size", [0.1, 0.1, -0.03]), "size"),
                          (lambda r: r["camera"].__setitem__("fov", [60.0, 190.0]), "fov"),
                          (lambda r: r["actions"].__setitem__("graspObject", [2.87]), "graspObject"),
                          (lambda r: r["perception"].__setitem__("acuity_sd_deg", math.nan), "acuity_sd_deg")]:
        r = copy.deepcopy(raw)
        mutate(r)
        errs = list(rc.iter_errors(r))
        assert errs, field
        assert any(field in e.message or field in map(str, e.absolute_path) for e in errs), (field, errs[0].message)


@pytest.mark.slow
def test_log_data_by_kind_refuses_the_wrong_shape(defs_validator, kinematic_traffic):
    doc, v = defs_validator
    log = _first(kinematic_traffic, "log", lambda m: any(r["kind"] == "action" for r in m["records"]))
    rec = next(r for r in log["records"] if r["kind"] == "action")
    rec["data"]["duration"] = "long"
    assert _errors(v, log)
    rec["data"]["duration"] = 1.0
    rec["kind"] = "teleported"
    assert _errors(v, log)
