"""A rewards-task trial (the paper's Sec. 6) end to end, and the pieces that run and report its sweep:
`gazelab sweep rewards` (the named grid), the measures of its event log, `gazelab report`'s section."""
import json

import numpy as np
import pytest

from orchestrator.measures.rewards import measures
from orchestrator.run import sweep as sweeps
from orchestrator.run.trial import run_local
from protocol.config import TrialConfig
from tests.helpers import gazelab

SHORT = 60.0


@pytest.fixture(scope="module")
def trial():
    cfg = TrialConfig(task="rewards", strategy="rug", seed=2, duration_s=SHORT, driver="kinematic")
    return cfg, run_local(cfg)


def test_a_rewards_trial_runs_and_spawns_both_kinds(trial):
    cfg, res = trial
    s = res.summary
    assert s["status"] == "completed", s["error"]
    assert not res.errors and not any(s["rejected"].values())
    spawned = [e["data"]["landmark"] for e in res.events if e["source"] == "world" and e["kind"] == "spawned"]
    assert spawned[:3] == ["hr-1", "lr-2", "lr-3"]         # fewer of a kind first; ties in turn (hr first)
    from robots.tasks.rewards import rewards_layout
    lay = rewards_layout()
    for e in res.events:
        if e["source"] == "world" and e["kind"] == "spawned":
            k = lay.kind_of(e["data"]["landmark"])
            x, y = e["data"]["xy"]
            assert k.spawn_x[0] <= x <= k.spawn_x[1] and k.spawn_y[0] <= abs(y) <= k.spawn_y[1]
    # the arms' commands name objects of the task; the table keeps both kinds within one of each other
    m = measures(res.events)
    assert m["fixations_total"] == s["fixations"] > 0
    assert m["fixations"]["HRLU"] + m["fixations"]["LRHU"] > 0
    assert sum(m["placed"].values()) == s["objects_placed"]
    assert m["reward"] == pytest.approx(m["placed"]["HRLU"] * lay.kinds["high"].reward
                                        + m["placed"]["LRHU"] * lay.kinds["low"].reward)


def test_the_same_seed_gives_the_same_rewards_trial(trial):
    cfg, res = trial
    again = run_local(cfg)
    strip = lambda evs: [(e["seq"], e["source"], e["kind"], json.dumps(e["data"], sort_keys=True)) for e in evs
                         if e["kind"] != "end"]
    assert strip(again.events) == strip(res.events)


def test_the_measures_read_fixations_and_placements_from_the_log():
    ev = [{"source": "gaze", "kind": "fixation", "data": {"landmark": "hr-1"}},
          {"source": "gaze", "kind": "fixation", "data": {"landmark": "hr-1"}},
          {"source": "gaze", "kind": "fixation", "data": {"landmark": "lr-2"}},
          {"source": "gaze", "kind": "fixation", "data": {"landmark": "container-left"}},
          {"source": "gaze", "kind": "fixation", "data": {"landmark": None}},
          {"source": "world", "kind": "placed", "data": {"landmark": "hr-1"}},
          {"source": "world", "kind": "placed", "data": {"landmark": "lr-2"}}]
    m = measures(ev)
    assert m["fixations"] == {"HRLU": 2, "LRHU": 1} and m["fixations_total"] == 5
    assert m["share"] == {"HRLU": 0.4, "LRHU": 0.2}
    assert m["hrlu_share_of_objects"] == pytest.approx(2 / 3)
    assert m["placed"] == {"HRLU": 1, "LRHU": 1} and m["reward"] == pytest.approx(2.8)


def test_the_rewards_sweep_is_15_trials_of_the_five_strategies_at_the_default_condition():
    sw = sweeps.named("rewards")
    assert sw.trials == 15 and sw.duration_s == 300.0
    (exp,) = sw.experiments
    assert exp.strategies == ("unc", "ru", "rug", "random", "roundrobin")
    cfgs = sw.configs()
    assert len(cfgs) == 75 and {c.task for c in cfgs} == {"rewards"}
    assert {(c.threshold_cm, c.noise, tuple(c.fov)) for c in cfgs} == {(1.0, 1.0, (60.0, 40.0))}


@pytest.mark.slow
def test_cli_sweep_and_report_of_the_rewards_task(tmp_path):
    db = tmp_path / "r.db"
    r = gazelab("sweep", "rewards", "--trials", 2, "--duration", 30, "--workers", 1, "--db", db, timeout=600)
    assert r.returncode == 0, r.stderr
    r = gazelab("report", "--db", db, "--sweep", "rewards", "--out", tmp_path / "rep")
    assert r.returncode == 0, r.stderr
    md = (tmp_path / "rep" / "report.md").read_text()
    assert "The rewards task: the experiment that tells RU from RUG (Sec. 6)" in md
    assert "Verdict on the prediction" in md and "Welch" in md
    assert (tmp_path / "rep" / "fig-rewards-shares.png").stat().st_size > 1000
    r = gazelab("trial", "--task", "rewards", "--strategy", "ru", "--seed", 1, "--duration", 20, "--db", db,
                "--driver", "kinematic")
    assert r.returncode == 0, r.stderr
    assert "HRLU:" in r.stdout and "reward collected" in r.stdout


def test_cli_rejects_a_rewards_trial_it_cannot_run():
    r = gazelab("trial", "--task", "rewards", "--frames", "images", "--duration", 5)
    assert r.returncode == 2 and r.stderr.strip().count("\n") == 0
    assert "task rewards takes --frames detections" in r.stderr
