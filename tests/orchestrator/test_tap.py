"""The wire tap (issue 20, item 2): `gazelab tap` records a Zenoh trial's whole traffic, the `@`
keys included, with a login that reads and never publishes; `gazelab tap --check` validates the
recording against the exported schemas and names the field of each bad record."""
from __future__ import annotations

import json
import math

import pytest

from orchestrator import cli
from orchestrator.conformance import harness
from orchestrator.run import tap
from orchestrator.run.security import acl
from orchestrator.run.trial import run_zenoh
from protocol import schema
from protocol.config import TrialConfig

# the message types a trial's router carries as puts; `results` is the reply to a query on
# gazelab/@results/**, point to point, which no subscriber sees (docs/security.md, 'The tap')
PUT_TYPES = set(schema.MESSAGES) - {"results"}


def test_the_tap_may_read_everything_and_publish_nothing():
    a = acl()
    pol = next(p for p in a["policies"] if p["subjects"] == ["tap"])
    rules = {r["id"]: r for r in a["rules"]}
    mine = [rules[r] for r in pol["rules"]]
    assert not [r for r in mine if "ingress" in r["flows"] and set(r["messages"]) & {"put", "liveliness_token", "query",
                                                                                       "declare_queryable", "reply"}]
    reads = rules["tap-reads"]["key_exprs"]
    for at in ("gazelab/**", "gazelab/*/@control", "gazelab/*/@errors/*", "gazelab/*/@ready/*",
               "gazelab/@workers/*/*/assign"):
        assert at in reads


def test_subscriptions_of_one_trial():
    subs = tap.subscriptions("t1")
    assert "gazelab/t1/**" in subs and "gazelab/t1/@control" in subs and "gazelab/@workers/*/*/assign" in subs


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    """A tapped Zenoh trial (kinematic) and a tapped conformance run over Zenoh (which sends errors)."""
    d = tmp_path_factory.mktemp("tap")
    res = run_zenoh(TrialConfig(strategy="rug", seed=2, duration_s=40, driver="kinematic"), tap=str(d / "trial.jsonl"))
    assert res.summary["status"] == "completed"
    checks = harness.run_zenoh(TrialConfig(seed=1, duration_s=40, driver="kinematic"), tap=str(d / "conf.jsonl"))
    assert all(c.ok for c in checks), [c for c in checks if not c.ok]
    return d / "trial.jsonl", d / "conf.jsonl"


def _records(path):
    return [json.loads(ln) for ln in path.read_text().splitlines()]


@pytest.mark.slow
def test_a_tapped_trial_records_every_message_type_and_checks_clean(recordings, capsys):
    trial, conf = recordings
    counts, problems = tap.check(trial)
    assert problems == []
    recs = _records(trial)
    keys = {r["key"] for r in recs}
    assert any(k.endswith("/@control") for k in keys) and any("/@ready/" in k for k in keys)
    assert any(k.endswith("/assign") for k in keys)
    assert {r["liveliness"] for r in recs if "liveliness" in r} == {"put", "delete"}      # tokens come and go
    assert any("/@orchestrator" in r["key"] for r in recs if "liveliness" in r)
    conf_counts, conf_problems = tap.check(conf)
    assert "error" in conf_counts and any("/@errors/" in r["key"] for r in _records(conf))
    assert PUT_TYPES <= set(counts) | set(conf_counts), PUT_TYPES - set(counts) - set(conf_counts)
    # the suite's deliberately bad messages are in its recording, and the check names each
    fields = {p.field for p in conf_problems}
    assert "action" in fields                                           # flyToTheMoon
    assert "config/threshold_cm" in fields                              # the bad assignment
    assert any("does not decode" in p.why for p in conf_problems)      # the payload that is not msgpack
    assert cli.main(["tap", "--check", str(trial)]) == 0
    assert cli.main(["tap", "--check", str(conf)]) == 1
    out = capsys.readouterr().out
    assert "FAIL  record" in out and "0 invalid" in out


def _mutate(path, tmp_path, typ, pred, change, name):
    recs = _records(path)
    i = next(i for i, r in enumerate(recs) if r.get("type") == typ and pred(r["payload"]))
    change(recs[i]["payload"])
    out = tmp_path / f"{name}.jsonl"
    out.write_text("".join(json.dumps(r) + "\n" for r in recs))
    return out, i


MUTATIONS = [
    ("event", lambda p: p["frame"], lambda p: p.__setitem__("t", math.nan), "t"),
    ("event", lambda p: p["frame"], lambda p: p.pop("camera"), "camera"),
    ("event", lambda p: p["frame"], lambda p: p["camera"].__setitem__("pan", math.inf), "camera/pan"),
    ("event", lambda p: True, lambda p: p.__setitem__("seq", -1), "seq"),
    ("assign", lambda p: p["role"] == "sim", lambda p: p["config"].__setitem__("noise", "loud"), "config/noise"),
    ("assign", lambda p: p["role"] == "sim", lambda p: p["config"].__setitem__("colour", "red"), "config/colour"),
    ("assign", lambda p: "robot" in p, lambda p: p["robot"]["description"]["camera"].pop("fov"),
     "robot/description/camera/fov"),
    ("log", lambda p: any(r["kind"] == "action" for r in p["records"]),
     lambda p: next(r for r in p["records"] if r["kind"] == "action")["data"].__setitem__("duration", "long"), "duration"),
    ("log", lambda p: any(r["kind"] == "start" for r in p["records"]),
     lambda p: next(r for r in p["records"] if r["kind"] == "start")["data"]["config"].__setitem__("strategy", "psychic"),
     "config/strategy"),
    ("arm_command", lambda p: True, lambda p: p.__setitem__("action", "flyToTheMoon"), "action"),
    ("gaze_command", lambda p: True, lambda p: p.__setitem__("target", [0.1, 0.2]), "target"),
    ("beliefs", lambda p: True, lambda p: p.__setitem__("mood", "sure"), "mood"),
    ("ready", lambda p: True, lambda p: p.pop("worker"), "worker"),
    ("summary", lambda p: True, lambda p: p.__setitem__("summary", "none"), "summary"),
    ("control", lambda p: True, lambda p: p.__setitem__("command", "dance"), "command"),
]


@pytest.mark.slow
@pytest.mark.parametrize("typ,pred,change,field", MUTATIONS, ids=[m[3] for m in MUTATIONS])
def test_check_rejects_each_mutated_record_naming_the_field(recordings, tmp_path, typ, pred, change, field):
    path, i = _mutate(recordings[0], tmp_path, typ, pred, change, field.replace("/", "-"))
    counts, problems = tap.check(path)
    assert problems, field
    assert {p.n for p in problems} == {i}                 # that record, no other
    assert any(p.field.endswith(field) for p in problems), [str(p) for p in problems]
