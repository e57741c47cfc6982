"""SMDP Q-learning (Eq. 1) against the exact SMDP (services/arm/exact_smdp.py); the shipped table."""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from robots.description import load_robot
from services.arm.exact_smdp import Reference, reference_policy
from services.arm.learning_env import PickPlaceLearningEnv
from services.arm.qlearning import (ALPHA, EPISODES, EPSILON, RULE, QTable, default_qtable, learn_qtable,
                                    q_learning)
from robots.tasks.smdp import PICKPLACE, PICKPLACE_START, PickPlaceWorld, pickplace_effect

ROBOT = load_robot()
CLOSE = 0.1          # |Q - Q_exact| allowed after the decaying phase (measured, seeds 0-7: at most 0.041)


@pytest.fixture(scope="module")
def learnt() -> QTable:
    # a shorter paper phase than the default 20 000 episodes keeps the test at ~2 s; the
    # decaying phase is the default one (the shipped table, made with the defaults, is tested
    # in test_exact_smdp)
    return learn_qtable(ROBOT, episodes=2000, seed=1)


@pytest.fixture(scope="module")
def reference() -> Reference:
    return reference_policy(ROBOT, EPSILON)


def rows(reference: Reference) -> list[int]:
    return [PICKPLACE.index(s) for s in reference.reachable()]


def test_learning_converges_to_the_exact_aliased_solution(learnt, reference):
    """After the paper's phase, the decaying step settles the greedy policy: the exact one."""
    assert learnt.meta["policy_stable"] and learnt.meta["episodes_run"] > learnt.meta["episodes"]
    assert {s: learnt.best_action(s) for s in reference.reachable()} == \
        {s: reference.best_action(s) for s in reference.reachable()}
    i = rows(reference)
    assert np.abs(learnt.q[i] - reference.q[i]).max() < CLOSE


class DiscountPerAction(PickPlaceLearningEnv):
    """Reports every duration as 1 s to the learner: Eq. (1) with gamma instead of gamma^k."""

    def fast_step(self, action, z):
        s, r, _, done, event = super().fast_step(action, z)
        return s, r, 1.0, done, event


def test_the_exact_check_rejects_gamma_instead_of_gamma_to_the_duration(reference):
    # measured, 20 000 episodes: constant-alpha Q-learning with gamma^k is within 0.3-0.65 of the
    # exact Q (seeds 0-2), with gamma per action 3.0 off
    q, _ = q_learning(DiscountPerAction(ROBOT, RULE), np.random.default_rng(0), 5000)
    i = rows(reference)
    assert np.abs(q[i] - reference.q[i]).max() > 1.5


def greedy_rollout(qt: QTable, n_steps: int = 12) -> list[str | None]:
    env, rng = PickPlaceLearningEnv(ROBOT, RULE), np.random.default_rng(0)
    s, events = env.reset(rng), []
    assert tuple(PICKPLACE.state(s)) == PICKPLACE_START
    for _ in range(n_steps):
        st = env.step(PICKPLACE.action_index(qt.best_action(s)), rng)
        events.append(st.event)
        s = st.state
        if st.event == "placed":
            break
    return events


def test_learnt_policy_picks_and_places_from_the_start_state(learnt):
    events = greedy_rollout(learnt)
    assert events[-1] == "placed" and "grasped" in events and len(events) <= 6


def test_shipped_qtable_was_made_with_the_defaults_and_does_the_task():
    qt = default_qtable()
    assert qt.meta["env_rule"] == RULE and qt.meta["episodes"] == EPISODES and qt.meta["alpha"] == ALPHA
    assert qt.meta["robot"] == ROBOT.name and qt.meta["gamma"] == 0.9 and qt.meta["policy_stable"]
    assert greedy_rollout(qt)[-1] == "placed"
    # holding one object while another is on the table: carry on (filled from the 1-object state)
    assert qt.best_action(("onObject", "grasping", "objectsOnTable")) == "moveToContainer"
    assert qt.best_action(("onContainer", "grasping", "objectsOnTable")) == "releaseObject"


def test_durations_come_from_the_robot_description():
    slow = dataclasses.replace(ROBOT, actions={**ROBOT.actions, "moveToTable": (7.0, 0.5)}, min_duration=0.2)
    rng = np.random.default_rng(3)
    before = {"graspObject": ["moveToObject"], "releaseObject": ["moveToObject", "graspObject"]}
    for robot in (ROBOT, slow):
        env = PickPlaceLearningEnv(robot, RULE)
        for name, (mean, sd) in robot.actions.items():
            a = PICKPLACE.action_index(name)
            k = []
            for _ in range(2000):
                env.reset(rng)
                for b in before.get(name, []):
                    env.step(PICKPLACE.action_index(b), rng)
                k.append(env.step(a, rng).duration)
            k = np.array(k)
            assert abs(k.mean() - mean) < 0.05 + 4 * sd / np.sqrt(len(k))
            assert k.min() >= (0.0 if name == "noAction" else robot.min_duration)
    assert learn_qtable(slow, episodes=10, max_decay_episodes=10).meta["durations"]["moveToTable"] == [7.0, 0.5]


def test_an_action_that_stays_put_takes_noaction_time():
    """A move to where the hand already is (smdp.stays_put) costs no motion: noAction's duration."""
    env, rng = PickPlaceLearningEnv(ROBOT, RULE), np.random.default_rng(4)
    env.reset(rng)
    env.step(PICKPLACE.action_index("moveToTable"), rng)
    again = env.step(PICKPLACE.action_index("moveToTable"), rng)
    assert again.duration == ROBOT.actions["noAction"][0]
    assert again.reward == -1.0
    release_empty = env.step(PICKPLACE.action_index("releaseObject"), rng)
    assert release_empty.duration == ROBOT.actions["noAction"][0]


def test_durations_are_clipped_below_at_min_duration():
    wide = dataclasses.replace(ROBOT, actions={**ROBOT.actions, "moveToObject": (0.3, 2.0)})
    env, rng = PickPlaceLearningEnv(wide, RULE), np.random.default_rng(0)
    env.reset(rng)
    k = np.array([env.step(PICKPLACE.action_index("moveToObject"), rng).duration for _ in range(2000)])
    assert k.min() == wide.min_duration and (k == wide.min_duration).mean() > 0.3


@pytest.mark.parametrize("world, action, after, event", [
    (("onTable", "empty", 0), "moveToObject", ("onTable", "empty", 0), None),
    (("onTable", "empty", 2), "moveToObject", ("onObject", "empty", 2), None),
    (("onObject", "empty", 2), "graspObject", ("onObject", "grasping", 1), "grasped"),
    (("onTable", "empty", 2), "graspObject", ("onTable", "empty", 2), None),
    (("onContainer", "grasping", 1), "releaseObject", ("onContainer", "empty", 1), "placed"),
    (("onObject", "grasping", 0), "releaseObject", ("onObject", "empty", 1), "returned"),
    (("onTable", "grasping", 0), "releaseObject", ("onTable", "empty", 1), "returned"),
    (("outsideTable", "grasping", 0), "releaseObject", ("outsideTable", "empty", 0), "lost"),
    (("onTable", "empty", 1), "releaseObject", ("onTable", "empty", 1), None),
    (("onObject", "grasping", 1), "moveToContainer", ("onContainer", "grasping", 1), None),
    (("onContainer", "empty", 1), "noAction", ("onContainer", "empty", 1), None),
])
def test_pickplace_transition_semantics(world, action, after, event):
    new, ev = pickplace_effect(PickPlaceWorld(*world), action)
    assert (new.armPosition, new.handStatus, new.objects_on_table) == after and ev == event


def test_last_placement_ends_the_episode_with_reward_zero():
    env, rng = PickPlaceLearningEnv(ROBOT, RULE), np.random.default_rng(0)
    env.reset(rng)
    env.world, env.to_appear = PickPlaceWorld("onContainer", "grasping", 0), 0
    st = env.step(PICKPLACE.action_index("releaseObject"), rng)
    assert st.done and st.reward == 0.0
    env.world = PickPlaceWorld("onContainer", "empty", 1)
    st = env.step(PICKPLACE.action_index("moveToTable"), rng)
    assert not st.done and st.reward == -1.0


def test_qtable_round_trips_through_json_and_rejects_other_formats(tmp_path, learnt):
    p = tmp_path / "q.json"
    learnt.save(p)
    back = QTable.load(p)
    np.testing.assert_array_equal(back.q, learnt.q)
    np.testing.assert_array_equal(back.visits, learnt.visits)
    assert back.meta == learnt.meta and back.best_action(PICKPLACE_START) == learnt.best_action(PICKPLACE_START)
    assert back.value(PICKPLACE_START) == learnt.q[PICKPLACE.index(PICKPLACE_START)].max()
    d = json.loads(p.read_text())
    d["version"] = 99
    p.write_text(json.dumps(d))
    with pytest.raises(ValueError, match="relearn"):
        QTable.load(p)


def test_learning_is_reproducible_from_the_seed():
    a, b, c = (learn_qtable(ROBOT, episodes=300, seed=s, block=200, max_decay_episodes=400) for s in (4, 4, 5))
    np.testing.assert_array_equal(a.q, b.q)
    assert not np.array_equal(a.q, c.q)


def test_state_index_round_trip():
    for i in range(PICKPLACE.n_states):
        assert PICKPLACE.index(PICKPLACE.state(i)) == i
    assert PICKPLACE.index({"armPosition": "onTable", "handStatus": "empty", "tableStatus": "empty"}) == \
        PICKPLACE.index(("onTable", "empty", "empty"))
    with pytest.raises(ValueError, match="armPosition"):
        PICKPLACE.index(("onShelf", "empty", "empty"))


def test_the_learner_fills_the_unvisited_holding_states(learnt):
    # `gazelab learn qtable` must make what is shipped: without the fill, an arm holding an object
    # while another waits on the table finds Q = 0 everywhere and waits (noAction) for ever
    for arm in ("onObject", "onTable", "onContainer"):
        held = (arm, "grasping", "objectsOnTable")
        assert learnt.meta["filled_from"]["|".join(held)] == f"{arm}|grasping|empty"
        np.testing.assert_array_equal(learnt.values(held), learnt.values((arm, "grasping", "empty")))
