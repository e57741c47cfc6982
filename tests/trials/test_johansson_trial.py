"""Johansson's task as a trial (Sec. 5): the SAPIEN world, the one-arm services, the stored measures."""
from __future__ import annotations

import json
import sqlite3

import numpy as np
import pytest

from orchestrator.measures.johansson import HUMAN_SEQUENCE
from orchestrator.run.services import build, roles
from orchestrator.results.store import open_store, store_trial
from orchestrator.run.trial import run_local
from protocol.config import ConfigError, TrialConfig
from robots.description import load_robot
from robots.sapien_sim.johansson_world import JohanssonTaskWorld
from robots.tasks import johansson_layout
from services.arm.qlearning import default_qtable
from robots.tasks.smdp import BAR_PATH, JOHANSSON, johansson_landmarks
from tests.helpers import gazelab

ROBOT = load_robot()
STRATEGIES = ("unc", "ru", "rug", "random", "roundrobin")


def run_world(world: JohanssonTaskWorld, policy=None, n: int = 40, aim_error=(0.0, 0.0)):
    """Drive the world with the learnt policy under full observability (every aim the true
    position, plus `aim_error`): actions, results, world events."""
    qt = policy or default_qtable("johansson")
    target = "targetUntouched"
    t, out, events = 0.0, [], []
    for _ in range(n):
        s = (world.state.armPosition, world.state.handStatus, world.state.targetStatus)
        a = qt.best_action(JOHANSSON.index(s))
        lms = johansson_landmarks(s, a)
        aim = None if not lms else world.true_xy(lms[0]) + np.asarray(aim_error)
        world.start_action("right", a, 2.65, aim, lms[0] if lms else None)
        t += 2.65
        events += world.advance(t)
        r = world.finish_action("right")
        out.append((a, r))
        if world.task_done:
            events += world.advance(t + 1.0)
            break
    return out, events


def test_the_world_executes_the_learnt_policy_under_full_observability():
    world = JohanssonTaskWorld(ROBOT, 0.01, np.random.default_rng(0))
    assert {lid for lid, _, _ in world.landmarks()} == {"grasp_site", "bar_tip", "obstacle", "target", "support"}
    rest = world.true_xy("grasp_site")
    out, events = run_world(world)
    assert all(r["outcome"] == "success" for _, r in out)
    assert [r["event"] for _, r in out if r["event"]] == ["grasped", "lifted", "touched", "replaced"]
    carried = ["onBar"] + [r["arm_position"] for a, r in out if r["hand_status"] == "graspingBar"]
    assert carried[1:] == list(BAR_PATH)        # every via-point, in order, never through the obstacle
    assert world.task_done and world.state.targetStatus == "targetTouched"
    assert [e["kind"] for e in events] == ["lifted", "set_down", "replaced"]
    # the bar is back on its place on the support, at rest, within the controller's noise
    assert np.linalg.norm(world.true_xy("grasp_site") - rest) < 0.01
    assert world.true_xy("grasp_site")[0] == pytest.approx(johansson_layout().bar.centre[0], abs=0.01)


def test_carried_landmarks_leave_the_camera_and_aims_off_by_more_than_the_threshold_fail():
    world = JohanssonTaskWorld(ROBOT, 0.01, np.random.default_rng(0))
    world.start_action("right", "moveToBar", 2.65, world.true_xy("grasp_site") + [0.02, 0.0], "grasp_site")
    world.advance(2.65)
    r = world.finish_action("right")
    assert r["outcome"] == "failure" and r["arm_position"] == "onTable" and r["offset_m"] > 0.01
    world = JohanssonTaskWorld(ROBOT, 0.01, np.random.default_rng(0))
    out, _ = run_world(world, n=3)                       # reach, grasp, lift
    assert out[-1][1]["event"] == "lifted"
    assert {lid for lid, _, _ in world.landmarks()} == {"obstacle", "target", "support"}
    assert world.held("right") == "bar"


def test_johansson_trials_run_one_arm_and_refuse_what_does_not_apply():
    assert "arm-left" not in roles("johansson") and "arm-left" in roles("pickplace")
    with pytest.raises(ValueError, match="one arm"):
        build("arm-left", "t", TrialConfig(task="johansson"), None)
    with pytest.raises(ConfigError, match="visual-search"):
        TrialConfig(task="johansson", visual_search="on")
    with pytest.raises(ConfigError, match="unknown task"):
        TrialConfig(task="bogus")


@pytest.fixture(scope="module")
def trial():
    cfg = TrialConfig(task="johansson", strategy="roundrobin", seed=1, duration_s=300)
    return cfg, run_local(cfg)


def test_a_local_trial_does_the_task_and_stores_its_measures(trial, tmp_path):
    cfg, res = trial
    s = res.summary
    assert s["status"] == "completed", s["error"]
    assert not res.errors and not any(s["rejected"].values())
    assert s["actions"]["left"] == 0                      # the left arm never runs
    # the task is done (the bar replaced) before the limit, or the trial says it was not
    assert s["task_done"] is True, "the bar was not replaced within 300 s"
    assert s["sim_time_s"] < cfg.duration_s
    con = open_store(tmp_path / "r.db")
    store_trial(con, cfg.to_dict(), s, res.events, "local")
    row = con.execute("SELECT sequence, sequence_raw, distance, distance_raw, fixations, duration_s, completed, "
                      "phases, fixation_log FROM johansson WHERE trial_id=?", (s["trial_id"],)).fetchone()
    seq, raw, dist, dist_raw, fixations, duration, completed, phases, log = row
    assert completed == 1 and set(seq) <= set("gbots") and raw and fixations == len(raw)
    assert all(a != b for a, b in zip(seq, seq[1:]))      # consecutive repeats merged
    from rapidfuzz.distance import Levenshtein
    assert dist == Levenshtein.distance(seq, HUMAN_SEQUENCE) and dist_raw == Levenshtein.distance(raw, HUMAN_SEQUENCE)
    phases = json.loads(phases)
    assert list(phases) == ["reach", "load_lift", "target_switch", "replace_unload", "reset"]
    bounds = [b for p in phases.values() for b in p]
    assert bounds == sorted(bounds) and phases["replace_unload"][1] == pytest.approx(duration)
    log = json.loads(log)
    assert "".join(x[2] for x in log) == raw and all(a[1] == b[0] for a, b in zip(log, log[1:]))
    con.close()
    # an older store without the table gains it when opened
    old = tmp_path / "old.db"
    c = sqlite3.connect(old)
    c.executescript("CREATE TABLE trials (trial_id TEXT PRIMARY KEY, sweep TEXT, task TEXT, strategy TEXT, "
                    "threshold_cm REAL, noise REAL, fov_h REAL, fov_v REAL, seed INTEGER, status TEXT, config TEXT, "
                    "summary TEXT)")
    c.close()
    con = open_store(old)
    assert con.execute("SELECT count(*) FROM johansson").fetchone() == (0,)
    con.close()


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_every_strategy_runs_a_short_trial(strategy):
    res = run_local(TrialConfig(task="johansson", strategy=strategy, seed=2, duration_s=30))
    s = res.summary
    assert s["status"] == "completed", s["error"]
    assert not res.errors and s["fixations"] > 5 and s["actions"]["right"] > 0 and s["actions"]["left"] == 0


# -- over Zenoh (slow: a router and a process per role) ---------------------------------------

def _comparable(res):
    s = {k: v for k, v in res.summary.items() if k not in ("wall_s", "trial_id", "rejected")}
    ev = [{k: e[k] for k in ("seq", "t", "source", "kind", "data")} for e in res.events
          if not (e["source"] == "trial" and e["kind"] in ("start", "end"))]
    return s, ev


@pytest.mark.slow
@pytest.mark.parametrize("strategy, seed, duration", [
    ("rug", 3, 25),              # the models read the arm's commands; ends at the duration (it finishes the task at 39.75 s)
    ("roundrobin", 1, 300),      # ends when the bar is replaced (about 90 s)
])
def test_zenoh_gives_the_same_johansson_trial_as_one_process(strategy, seed, duration):
    from orchestrator.run.trial import run_zenoh
    cfg = TrialConfig(task="johansson", strategy=strategy, seed=seed, duration_s=duration)
    a, b = run_local(cfg), run_zenoh(cfg)
    assert b.transport == "zenoh" and b.summary["status"] == "completed", b.summary
    assert a.summary["task_done"] == (strategy == "roundrobin")
    assert _comparable(a) == _comparable(b)


@pytest.mark.slow
@pytest.mark.parametrize("strategy", STRATEGIES)
def test_every_strategy_over_zenoh_stores_its_sequence_and_distance(strategy, tmp_path):
    import subprocess
    db = tmp_path / "z.db"
    p = gazelab("trial", "--task", "johansson", "--strategy", strategy,
                "--seed", "4", "--duration", "90", "--transport", "zenoh", "--db", db, timeout=600)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "Levenshtein distance to the human gbotos" in p.stdout and "[zenoh]" in p.stdout
    con = sqlite3.connect(db)
    (tid, transport, status), = con.execute("SELECT trial_id, transport, status FROM trials").fetchall()
    seq, raw, dist, fixations = con.execute("SELECT sequence, sequence_raw, distance, fixations FROM johansson "
                                            "WHERE trial_id=?", (tid,)).fetchone()
    con.close()
    from rapidfuzz.distance import Levenshtein
    assert transport == "zenoh" and status == "completed"
    assert raw and set(raw) <= set("gbots") and fixations == len(raw) and dist == Levenshtein.distance(seq, HUMAN_SEQUENCE)


def test_cli_trial_prints_the_measures_and_refuses_bad_input(tmp_path):
    import subprocess
    db = tmp_path / "c.db"
    p = gazelab("trial", "--task", "johansson", "--strategy", "roundrobin", "--seed", "1", "--db", str(db))
    assert p.returncode == 0, p.stderr
    assert "task done" in p.stdout and "fixation sequence gbots" in p.stdout
    assert "Levenshtein distance to the human gbotos" in p.stdout and "phase reach" in p.stdout
    tid = p.stdout.split()[1]
    shown = gazelab("results", "show", tid, "--db", str(db))
    assert shown.returncode == 0 and '"sequence": "gbots' in shown.stdout and '"completed": 1' in shown.stdout
    for bad in (["--task", "bogus"], ["--task", "johansson", "--visual-search", "on"]):
        p = gazelab("trial", *bad, "--db", str(tmp_path / "x.db"))
        assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1, p.stderr


def test_under_full_observability_the_trial_follows_the_learnt_path():
    """The oracle bound (memory holds the true positions): the arm's Q-MDP runs the learnt policy
    through the simulator: reach, grasp, lift, round the obstacle, touch, back, replace."""
    res = run_local(TrialConfig(task="johansson", strategy="oracle", seed=1, duration_s=300))
    s = res.summary
    assert s["status"] == "completed" and s["task_done"] is True and s["failures"]["right"] == 0
    acts = [e["data"]["action"] for e in res.events if e["source"] == "right" and e["kind"] == "action"]
    assert acts == ["moveToBar", "graspBar", "moveToPos1", "moveToPos2", "moveToPos3", "moveToTarget",
                    "moveToPos4", "moveToPos5", "moveToPos6", "moveToBar", "releaseBar"]
    world = [e["kind"] for e in res.events if e["source"] == "world"]
    assert world == ["lifted", "set_down", "replaced"]


def test_while_the_bar_is_carried_its_landmarks_are_neither_seen_nor_in_memory(trial):
    _, res = trial
    t_lift = next(e["t"] for e in res.events if e["source"] == "world" and e["kind"] == "lifted")
    t_down = next(e["t"] for e in res.events if e["source"] == "world" and e["kind"] == "set_down")
    fx = [e for e in res.events if e["source"] == "gaze" and e["kind"] == "fixation"]
    carried = [e for e in fx if t_lift < e["t"] <= t_down]
    assert carried and not any({"grasp_site", "bar_tip"} & set(e["data"]["seen"]) for e in carried)
    # memory dropped them at the lift: from the second frame on (the first was chosen before it
    # knew), the gaze (Round Robin over memory) never picks them
    assert {e["data"]["landmark"] for e in carried[2:]} <= {"obstacle", "target", "support"}
    assert {e["data"]["landmark"] for e in fx if e["t"] <= t_lift} >= {"grasp_site", "bar_tip"}
