"""The robot description by content, its hash, and the learnt models that record it."""
import copy

import pytest

from orchestrator.run.trial import run_local
from orchestrator.run.worker import AssignmentError, check_assignment
from protocol.config import TrialConfig
from protocol.messages import make
from robots import description as d


def _variant(monkeypatch, name="gazebot-heavy"):
    """A description that differs from gazebot in one number, received by content under `name`."""
    raw = copy.deepcopy(d.robot_named().raw)
    raw["objects"]["mass"] = raw["objects"]["mass"] * 2
    monkeypatch.setattr(d, "_RECEIVED", dict(d._RECEIVED))     # forget it after the test
    return d.receive_description({"name": name, "description": raw, "sha256": d.description_sha256(raw)})


def test_the_hash_is_of_the_content_not_of_its_spelling():
    raw = d.robot_named().raw
    shuffled = {k: raw[k] for k in reversed(list(raw))}
    assert d.description_sha256(shuffled) == d.description_sha256(raw) == d.robot_named().sha256
    changed = copy.deepcopy(raw)
    changed["gaze"]["saccade"] = 2.5
    assert d.description_sha256(changed) != d.robot_named().sha256
    assert len(d.robot_named().sha256) == 64


def test_the_shipped_models_record_the_shipped_robots_hash():
    from services.models import check_models
    for cfg in (TrialConfig(strategy="rug", visual_search="on"), TrialConfig(range_mode="belief", strategy="unc"),
                TrialConfig(learning_rule="uniform-start"), TrialConfig(strategy="rug", discount_unit="decision")):
        check_models(cfg, d.robot_named())            # raises on a mismatch


def test_a_description_travels_by_content_and_is_checked(monkeypatch):
    robot = _variant(monkeypatch)
    assert d.robot_named("gazebot-heavy") is robot and "gazebot-heavy" in d.known_robots()
    assert robot.objects.mass == 2 * d.robot_named().objects.mass
    msg = make("assign", trial="t1", role="sim", config=TrialConfig().to_dict(),
               robot=d.description_message(d.robot_named(), ""))
    assert check_assignment(msg, "sim")[0] == "t1"
    bad = copy.deepcopy(msg)
    bad["robot"]["description"]["gaze"]["saccade"] = 0.1       # changed on the way: the hash says so
    with pytest.raises(AssignmentError, match="changed on the way"):
        check_assignment(bad, "sim")


def test_a_trial_with_a_model_made_for_another_robot_fails_at_start_naming_the_file(monkeypatch):
    _variant(monkeypatch)
    res = run_local(TrialConfig(robot="gazebot-heavy", duration_s=5))
    s = res.summary
    assert s["status"] == "failed" and res.events == []
    assert "services/arm/data/qtable-pickplace-v1.json" in s["error"]
    assert "gazelab learn qtable --task pickplace --robot gazebot-heavy" in s["error"]
    # a model strategy reads the observation model too; on the worker side the service refuses
    from orchestrator.run.services import build
    from robots.description import ModelMismatch
    from services.runtime.bus import LocalBus
    with pytest.raises(ModelMismatch, match="qtable-pickplace-v1.json"):
        build("arm-left", "t2", TrialConfig(robot="gazebot-heavy"), LocalBus())


def test_cli_trial_with_a_mismatched_model_exits_2_with_the_command(monkeypatch, tmp_path, capsys):
    from orchestrator.cli import main
    _variant(monkeypatch)
    rc = main(["trial", "--strategy", "rug", "--duration", "5", "--set", "robot=gazebot-heavy",
               "--db", str(tmp_path / "r.db")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1
    assert "relearn it with `gazelab learn" in err[0] and "--robot gazebot-heavy" in err[0]
    assert not (tmp_path / "r.db").exists()
