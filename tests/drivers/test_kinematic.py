"""The kinematic driver (robots/kinematic/): the SAPIEN world's rules without physics, and full
trials of the unchanged services against each driver."""
import numpy as np
import pytest

from orchestrator.run.installed import check_installed
from orchestrator.run.trial import run_local, run_zenoh
from protocol.config import ConfigError, TrialConfig
from robots.description import robot_named
from robots.interface import SimulatedRobot, missing_methods
from robots.kinematic.world import KinematicWorld
from tests.helpers import comparable_result

ROBOT = robot_named()


def world(seed=1, threshold=0.01, reach="physics"):
    return KinematicWorld(ROBOT, threshold, np.random.default_rng(seed), reach)


def act(w, arm, action, duration, target=None, landmark=None):
    w.start_action(arm, action, duration, None if target is None else np.asarray(target), landmark)
    events = w.advance(w.time + duration)
    return w.finish_action(arm), events


def test_it_implements_the_robot_interface():
    assert missing_methods(world(), SimulatedRobot) == []
    assert isinstance(world(), SimulatedRobot)


def test_objects_appear_where_the_sapien_world_puts_them():
    from robots.sapien_sim.world import World
    k, s = world(7), World(ROBOT, 0.01, np.random.default_rng(7))
    for _ in range(5):
        assert k.spawn_object() == s.spawn_object()
    for (ik, kk, pk), (is_, ks, ps) in zip(k.landmarks(), s.landmarks()):
        assert (ik, kk) == (is_, ks)
        assert np.allclose(pk, ps, atol=1e-6)


def test_a_reach_succeeds_within_the_threshold_and_fails_beyond_it():
    w = world()
    oid = w.spawn_object()
    arm = "left" if w.true_xy(oid)[1] > 0 else "right"
    res, _ = act(w, arm, "moveToObject", 2.0, w.true_xy(oid), oid)
    assert res["outcome"] == "success" and res["arm_position"] == "onObject"
    assert res["offset_m"] < 0.01                        # the controller's noise, sd 1.5 mm per axis
    res, _ = act(w, arm, "moveToObject", 2.0, w.true_xy(oid) + [0.03, 0.0], oid)
    assert res["outcome"] == "failure" and res["arm_position"] == "onTable"
    assert res["offset_m"] == pytest.approx(0.03, abs=0.006)


def test_a_grasp_takes_the_object_only_when_the_hand_is_over_it():
    w = world(threshold=0.01)
    oid = w.spawn_object()
    arm = "left" if w.true_xy(oid)[1] > 0 else "right"
    act(w, arm, "moveToObject", 2.0, w.true_xy(oid) + [0.03, 0.0], oid)
    res, _ = act(w, arm, "graspObject", 2.0, None, oid)
    assert res["outcome"] == "failure" and w.held(arm) is None
    act(w, arm, "moveToObject", 2.0, w.true_xy(oid), oid)
    res, _ = act(w, arm, "graspObject", 2.0, None, oid)
    assert res == {**res, "outcome": "success", "hand_status": "grasping"} and w.held(arm) == oid
    assert oid not in {lid for lid, _, _ in w.landmarks()}          # a held object is no landmark
    res, _ = act(w, arm, "graspObject", 2.0, None, oid)              # a grasp while holding fails
    assert res["outcome"] == "failure" and w.held(arm) == oid


def test_released_over_its_container_an_object_is_placed_and_leaves_the_world():
    w = world()
    oid = w.spawn_object()
    arm = "left" if w.true_xy(oid)[1] > 0 else "right"
    cid = ROBOT.arms[arm].container
    act(w, arm, "moveToObject", 2.0, w.true_xy(oid), oid)
    act(w, arm, "graspObject", 2.0, None, oid)
    res, _ = act(w, arm, "moveToContainer", 3.0, w.true_xy(cid), cid)
    assert res["outcome"] == "success" and res["arm_position"] == "onContainer"
    t0 = w.time
    res, events = act(w, arm, "releaseObject", 1.0, None, None)
    assert res["outcome"] == "success" and res["hand_status"] == "empty"
    assert [(e["kind"], e["landmark"], e["container"]) for e in events] == [("placed", oid, cid)]
    assert t0 < events[0]["t"] <= w.time
    assert oid not in w.objects()


def test_released_off_the_table_an_object_falls_and_on_it_it_stays():
    w = world(threshold=0.05)
    oid = w.spawn_object()
    arm = "left" if w.true_xy(oid)[1] > 0 else "right"
    act(w, arm, "moveToObject", 2.0, w.true_xy(oid), oid)
    act(w, arm, "graspObject", 2.0, None, oid)
    act(w, arm, "moveToObject", 2.0, [0.45, 0.0], None)            # over the table, clear of the containers
    _, events = act(w, arm, "releaseObject", 1.0)
    assert events == [] and oid in {lid for lid, _, _ in w.landmarks()}
    xy = w.true_xy(oid)
    act(w, arm, "moveToObject", 2.0, xy, oid)
    act(w, arm, "graspObject", 2.0, None, oid)
    act(w, arm, "moveToObject", 2.0, [ROBOT.table.x[1] + 0.1, 0.0], None)   # beyond the table's far edge
    _, events = act(w, arm, "releaseObject", 1.0)
    assert [(e["kind"], e["landmark"]) for e in events] == [("fallen", oid)]


def test_the_driver_is_chosen_by_name_and_an_unknown_name_is_refused():
    with pytest.raises(ConfigError, match="unknown driver 'nosuch'"):
        check_installed(TrialConfig(driver="nosuch"))   # where a trial is built: the CLI, a sweep, run_local


@pytest.mark.parametrize("setting, why", [({"task": "johansson"}, "pick & place and rewards tasks only"),
                                           ({"frames": "images"}, "detection frames only")])
def test_what_the_kinematic_driver_cannot_do_fails_the_trial_with_the_reason(setting, why):
    res = run_local(TrialConfig(driver="kinematic", duration_s=10, **setting))
    assert res.summary["status"] == "failed" and why in res.summary["error"], res.summary


@pytest.mark.parametrize("driver", ["kinematic", "sapien"])
def test_a_full_trial_runs_against_each_driver(driver):
    """The unchanged services (a gaze model, both arms, memory, perception) against each driver."""
    res = run_local(TrialConfig(strategy="rug", seed=2, duration_s=90, driver=driver))
    s = res.summary
    assert s["status"] == "completed", s
    assert s["sim_time_s"] == pytest.approx(90)
    assert s["fixations"] >= 30 and sum(s["actions"].values()) >= 10
    assert s["rejected"] == {}
    kinds = {e["kind"] for e in res.events}
    assert {"start", "fixation", "decision", "action", "outcome", "spawned", "end"} <= kinds
    start = next(e for e in res.events if e["kind"] == "start")
    assert start["data"]["config"]["driver"] == driver


def test_the_kinematic_driver_is_deterministic():
    a, b = (run_local(TrialConfig(strategy="random", seed=4, duration_s=60, driver="kinematic")) for _ in range(2))
    c = run_local(TrialConfig(strategy="random", seed=5, duration_s=60, driver="kinematic"))
    assert comparable_result(a) == comparable_result(b)
    assert comparable_result(a)[1] != comparable_result(c)[1]


@pytest.mark.slow
def test_a_kinematic_trial_over_zenoh_is_the_local_one():
    cfg = TrialConfig(strategy="unc", seed=3, duration_s=60, driver="kinematic")
    assert comparable_result(run_zenoh(cfg)) == comparable_result(run_local(cfg))


def test_it_decides_reaches_grasps_and_placements_as_the_sapien_world_does():
    """The same script on both worlds, from the same generator: the same outcomes and offsets."""
    from robots.sapien_sim.world import World

    def script(w):
        out = []
        oid, other = w.spawn_object(), w.spawn_object()
        arm = "left" if w.true_xy(oid)[1] > 0 else "right"
        cid = ROBOT.arms[arm].container
        xy = w.true_xy(oid)
        away = (xy - w.true_xy(other)) / np.linalg.norm(xy - w.true_xy(other))
        # 5 cm off, away from the other object: the failed grasp comes down clear of both (hand
        # radius 1.5 cm + object radius 2 cm), so SAPIEN's contacts push nothing
        for action, target, lm, k in [("moveToObject", xy + 0.05 * away, oid, 2.6),    # fails
                                      ("graspObject", None, oid, 2.9),                  # not over it: fails
                                      ("moveToObject", xy, oid, 2.6),
                                      ("graspObject", None, oid, 2.9),
                                      ("moveToContainer", w.true_xy(cid), cid, 3.2),
                                      ("releaseObject", None, None, 1.0),
                                      ("moveToTable", None, None, 2.9)]:
            res, events = act(w, arm, action, k, target, lm)
            out.append((res["action"], res["outcome"], res["arm_position"], res["hand_status"],
                        None if res["offset_m"] is None else round(res["offset_m"], 4),
                        [(e["kind"], e["landmark"], e.get("container")) for e in events]))
        w.advance(w.time + 2.0)                         # let a falling object come to rest
        return out, sorted(lid for lid, _, _ in w.landmarks())

    kin = script(KinematicWorld(ROBOT, 0.01, np.random.default_rng(11), "physics"))
    sap = script(World(ROBOT, 0.01, np.random.default_rng(11), "physics"))
    assert kin == sap
    assert [o[1] for o in kin[0]][:4] == ["failure", "failure", "success", "success"]


@pytest.mark.slow
def test_a_kinematic_trial_on_the_wall_clock():
    res = run_local(TrialConfig(strategy="roundrobin", seed=2, duration_s=20, driver="kinematic", clock="wall"))
    s = res.summary
    assert s["status"] == "completed", s
    assert s["fixations"] >= 5 and s["rejected"] == {}
    assert s["wall_s"] >= 20
