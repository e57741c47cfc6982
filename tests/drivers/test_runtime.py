"""The driver runtime, the drivers' registry, the orchestrator's scoring and the wall clock."""
import pytest

from orchestrator.run.installed import check_installed
from orchestrator.measures.scoring import score, with_score
from orchestrator.run.trial import run_local, run_trial
from protocol.config import ConfigError, TrialConfig
from robots import registry
from robots.sapien_sim.driver import SapienDriver


def test_the_score_counts_the_event_log():
    log = [{"source": "world", "kind": "spawned", "data": {}}] * 4 + [
        {"source": "world", "kind": "placed", "data": {}},
        {"source": "world", "kind": "fallen", "data": {}},
        {"source": "gaze", "kind": "fixation", "data": {}},
        {"source": "gaze", "kind": "decision", "data": {}},
        {"source": "left", "kind": "action", "data": {}},
        {"source": "left", "kind": "outcome", "data": {"outcome": "failure"}},
        {"source": "right", "kind": "action", "data": {}},
        {"source": "right", "kind": "outcome", "data": {"outcome": "success"}},
    ]
    assert score(log) == {"objects_placed": 1, "objects_fallen": 1, "objects_spawned": 4, "fixations": 1,
                          "actions": {"left": 1, "right": 1}, "failures": {"left": 1, "right": 0}}
    s = with_score({"trial_id": "t", "seed": 1, "sim_time_s": 5.0, "status": "completed"}, score(log))
    assert list(s) == ["trial_id", "seed", "objects_placed", "objects_fallen", "objects_spawned", "fixations",
                       "actions", "failures", "sim_time_s", "status"]


def test_a_trials_summary_is_its_logs_score():
    res = run_local(TrialConfig(strategy="random", seed=2, duration_s=60))
    s = res.summary
    assert s["status"] == "completed" and s["objects_spawned"] >= 3
    assert {k: s[k] for k in score([])} == score(res.events)
    end = res.events[-1]
    assert (end["source"], end["kind"]) == ("trial", "end")
    assert {k: end["data"][k] for k in score([])} == score(res.events)     # the end record carries it too
    from robots.description import robot_named
    start = next(e for e in res.events if e["kind"] == "start")
    assert start["data"]["robot_sha256"] == robot_named().sha256          # which description it ran with


class _Entry:
    def __init__(self, cls):
        self.cls = cls

    def load(self):
        return self.cls


def test_the_sim_role_is_built_through_the_registry(monkeypatch):
    built = []

    class Traced(SapienDriver):
        def make_robot(self):
            built.append(self.trial)
            return super().make_robot()

    monkeypatch.setattr(registry, "_entries", lambda: {"sapien": _Entry(SapienDriver), "traced": _Entry(Traced)})
    assert registry.driver_names() == ("sapien", "traced")
    res = run_local(TrialConfig(driver="traced", seed=2, duration_s=20), trial_id="ttraced")
    assert built == ["ttraced"] and res.summary["status"] == "completed"
    with pytest.raises(ConfigError, match="unknown driver 'nope'; installed drivers: sapien, traced"):
        check_installed(TrialConfig(driver="nope"))


def test_sapien_is_registered_by_entry_point():
    assert "sapien" in registry.driver_names()
    assert registry.driver_class("sapien") is SapienDriver
    with pytest.raises(registry.UnknownDriver, match="installed drivers: .*sapien"):
        registry.driver_class("nope")


def test_a_driver_whose_robot_lacks_the_interface_fails_the_trial_saying_what_it_lacks(monkeypatch):
    class Half:
        def start_action(self, *a): ...

    class Broken(SapienDriver):
        def make_robot(self):
            return Half()

    monkeypatch.setattr(registry, "_entries", lambda: {"sapien": _Entry(SapienDriver), "broken": _Entry(Broken)})
    res = run_local(TrialConfig(driver="broken", duration_s=5))
    assert res.summary["status"] == "failed"
    assert "does not implement the robot interface" in res.summary["error"]
    assert "finish_action" in res.summary["error"] and "move_head" in res.summary["error"]


def test_cli_refuses_an_unknown_driver_or_clock_with_exit_2(tmp_path, capsys):
    from orchestrator.cli import main
    assert main(["trial", "--driver", "nope", "--db", str(tmp_path / "r.db")]) == 2
    err = capsys.readouterr().err
    assert "unknown driver 'nope'; installed drivers: " in err and "sapien" in err.split("installed drivers: ")[1]
    assert main(["trial", "--clock", "moon", "--db", str(tmp_path / "r.db")]) == 2
    assert "--clock: invalid choice: 'moon'" in capsys.readouterr().err


def _check_wall_trial(res, cfg):
    from robots.description import robot_named
    robot = robot_named()
    s = res.summary
    assert s["status"] == "completed", s["error"]
    assert s["sim_time_s"] == cfg.duration_s and s["wall_s"] >= cfg.duration_s
    assert s["fixations"] >= 3 and sum(s["actions"].values()) >= 2
    assert not s["rejected"]
    ev = res.events
    fixations = [e for e in ev if e["kind"] == "fixation"]
    decisions = [e for e in ev if e["kind"] == "decision"]
    # a fixation ends a saccade after the gaze's command came; its decision took what it took
    for d, f in zip(decisions, fixations[1:]):
        assert f["t"] == pytest.approx(d["t"] + robot.saccade, abs=1e-9)
    assert all(d["t"] > f["t"] for f, d in zip(fixations, decisions))      # computing took real time
    # an action ends its drawn duration after its command came
    for arm in ("left", "right"):
        acts = [e for e in ev if e["source"] == arm and e["kind"] == "action"]
        outs = [e for e in ev if e["source"] == arm and e["kind"] == "outcome"]
        assert len(outs) >= len(acts) - 1
        for a, o in zip(acts, outs):
            assert o["t"] == pytest.approx(a["t"] + a["data"]["duration"], abs=1e-9)
    assert [e["seq"] for e in ev] == list(range(len(ev)))


def test_wall_clock_trial_runs_in_real_time_locally():
    cfg = TrialConfig(strategy="rug", seed=3, duration_s=10.0, clock="wall")
    _check_wall_trial(run_local(cfg), cfg)


@pytest.mark.slow
def test_wall_clock_trial_runs_in_real_time_over_zenoh():
    cfg = TrialConfig(strategy="rug", seed=3, duration_s=12.0, clock="wall")
    res = run_trial(cfg, "zenoh")
    assert res.transport == "zenoh"
    _check_wall_trial(res, cfg)
