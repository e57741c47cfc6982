"""The protocol as data (issue 11): the exported JSON Schema accepts what a trial really sends and
refuses what the decoder refuses; PROTOCOL.md's field tables are what the definitions give."""
from __future__ import annotations

import copy
import json

import jsonschema
import numpy as np
import pytest

from orchestrator import cli
from protocol import document, schema
from protocol.codec import DecodeError, encode, receive
from protocol.config import TrialConfig
from protocol.messages import InvalidMessage
from tests.samples import VALID, paths, set_path
from tests.helpers import published_payloads


@pytest.fixture(scope="module")
def validator():
    doc = document.json_schema()
    jsonschema.Draft202012Validator.check_schema(doc)
    return jsonschema.Draft202012Validator(doc)


@pytest.fixture(scope="module")
def traffic():
    """Every payload of a short local trial of a model strategy (decision, search) and of the oracle (truth)."""
    return published_payloads((TrialConfig(strategy="rug", seed=1, duration_s=20, visual_search="on"),
                               TrialConfig(strategy="oracle", seed=2, duration_s=10)))


def test_real_messages_validate_against_the_exported_schema(validator, traffic):
    types = {}
    for payload in traffic:
        from protocol.codec import decode
        typ = decode(payload)["type"]
        msg = receive(payload, typ)
        validator.validate(document.jsonable(msg))
        types[typ] = types.get(typ, 0) + 1
    assert {"control", "event", "observations", "beliefs", "arm_command", "gaze_command", "log", "summary"} <= set(types)
    for typ, msg in VALID.items():                       # the types a local trial does not send
        validator.validate(document.jsonable(receive(encode(msg), typ)))


def test_each_message_schema_names_its_type(validator):
    one = jsonschema.Draft202012Validator(document.json_schema(["arm_command"]))
    one.validate(document.jsonable(receive(encode(VALID["arm_command"]), "arm_command")))
    assert not one.is_valid(document.jsonable(receive(encode(VALID["gaze_command"]), "gaze_command")))
    assert not validator.is_valid({**document.jsonable(VALID["control"]), "type": "frame"})


JSON_BAD = [None, True, -1, 1.5, "", "x", [], [1.0, 2.0], {}, {"a": 1}]


def _typed_map(path) -> bool:
    """Inside a map the decoder keeps open and the export types (assign.config, a log record's data,
    the robot description: issue 20): there the schema is stricter, the receiver's own code checks."""
    return path[:1] == ("config",) or (len(path) >= 3 and path[0] == "records" and path[2] in ("data", "kind")) \
        or path[:2] == ("robot", "description")


def _ruled(path) -> bool:
    """A field a rule across fields holds (schema.RULES): an event's camera and frame, a camera's kind of frame."""
    return path[:1] in (("camera",), ("frame",)) or path[-1:] in (("detections",), ("image",), ("legend",))


def _agree(validator, msg, path, accepted) -> bool:
    ok = validator.is_valid(document.jsonable(msg))
    return ok == accepted or ((_typed_map(tuple(path)) or _ruled(tuple(path))) and not ok)


@pytest.mark.slow     # among the longest of the suite: in `make test-slow` (docs/architecture.md, 'Tests')
def test_the_schema_refuses_what_the_decoder_refuses(validator):
    """Each field of each message replaced by each JSON value: the schema and codec.receive agree
    (inside the maps the export types, the schema refuses at least what the decoder refuses)."""
    n = refused = 0
    for typ, valid in VALID.items():
        base = receive(encode(valid), typ)             # arrays as numpy arrays, to encode; JSON-able to validate
        for path in paths(base):
            leaf = base
            for p in path:
                leaf = leaf[p]
            if isinstance(leaf, np.ndarray):
                continue            # JSON has no array extension: its form of an array is nested lists
            for bad in JSON_BAD:
                msg = set_path(base, path, bad)
                try:
                    receive(encode(msg), typ)
                    accepted = True
                except (DecodeError, InvalidMessage):
                    accepted = False
                assert _agree(validator, msg, path, accepted), (typ, path, bad)
                n += 1
                refused += not accepted
            m = copy.deepcopy(base)                      # and the field missing
            node = m
            for p in path[:-1]:
                node = node[p]
            if isinstance(node, dict):
                del node[path[-1]]
                try:
                    receive(encode(m), typ)
                    accepted = True
                except (DecodeError, InvalidMessage):
                    accepted = False
                assert _agree(validator, m, path, accepted), (typ, path, "missing")
    assert n > 1000 and refused > 0.5 * n


def test_protocol_md_field_tables_match_the_definitions():
    text = document.PROTOCOL_MD.read_text()
    assert text == document.rewrite(text), "PROTOCOL.md's field tables are stale: run 'gazelab protocol tables --write'"
    for typ, struct in schema.MESSAGES.items():        # every message and every field has its row
        assert f"#### {typ}\n" in text
        for field in struct.__struct_fields__:
            assert f"| `{field}` |" in text


def test_tables_check_and_write(tmp_path, capsys):
    md = tmp_path / "P.md"
    md.write_text(f"intro\n{document.BEGIN}\nstale\n{document.END}\nafter\n")
    assert cli.main(["protocol", "tables", "--check", "--file", str(md)]) == 1
    assert cli.main(["protocol", "tables", "--write", "--file", str(md)]) == 0
    assert cli.main(["protocol", "tables", "--check", "--file", str(md)]) == 0
    text = md.read_text()
    assert text.startswith("intro\n") and text.endswith("after\n") and "| `particles` |" in text
    md.write_text("no markers\n")
    assert cli.main(["protocol", "tables", "--write", "--file", str(md)]) == 2
    assert "markers" in capsys.readouterr().err


def test_schema_command_writes_one_file_per_message(tmp_path, capsys):
    out = tmp_path / "schemas"
    assert cli.main(["protocol", "schema", "--out", f"{out}/"]) == 0
    files = sorted(p.name for p in out.iterdir())
    assert files == sorted([f"{t}.schema.json" for t in schema.MESSAGES] + ["protocol.schema.json"])
    beliefs = json.loads((out / "beliefs.schema.json").read_text())
    jsonschema.Draft202012Validator(beliefs).validate(document.jsonable(receive(encode(VALID["beliefs"]), "beliefs")))
    assert cli.main(["protocol", "schema", "event", "--out", str(tmp_path / "e.json")]) == 0
    assert json.loads((tmp_path / "e.json").read_text())["$ref"] == "#/$defs/Event"
    capsys.readouterr()
    assert cli.main(["protocol", "schema", "frame"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no message type frame" in err[0]


def test_an_image_frame_validates_with_its_png_as_base64(validator):
    from tests.samples import CAMERA, EVENT
    from protocol.messages import make
    cam = {k: v for k, v in CAMERA.items() if k != "detections"}
    cam.update(image={"encoding": "png", "width": 2, "height": 1, "data": b"\x89PNG\r\n\x1a\n" + bytes(range(256))},
               legend=[{"landmark": "obj-1", "kind": "object", "hue": 120.0}])
    msg = receive(encode(make("event", **EVENT, camera=cam)), "event")
    assert type(msg["camera"]["image"]["data"]) is bytes
    doc = document.jsonable(msg)
    assert isinstance(doc["camera"]["image"]["data"], str)             # JSON holds bin as base64 text
    validator.validate(doc)
    doc["camera"]["image"]["encoding"] = "jpeg"
    assert not validator.is_valid(doc)
