"""SMDP Q-learning (Eq. 1) against value iteration on the same sampled SMDP; the shipped table."""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from robots.description import load_robot
from services.arm.learning_env import PickPlaceLearningEnv
from services.arm.qlearning import ALPHA, EPISODES, RULE, QTable, default_qtable, learn_qtable, q_learning
from services.arm.smdp import PICKPLACE, PICKPLACE_START, PickPlaceWorld, pickplace_effect
from services.arm.value_iteration import SMDPModel, estimate_model, target_sd, value_iteration

ROBOT = load_robot()
OFTEN = 200          # a (state, action) pair updated this often is compared


@pytest.fixture(scope="module")
def learnt() -> QTable:
    return learn_qtable(ROBOT, seed=0)


def vi_for(q: np.ndarray, seed: int = 100) -> tuple[SMDPModel, np.ndarray]:
    model = estimate_model(ROBOT, q, episodes=5000, seed=seed)
    return model, value_iteration(model)


def tolerance(model: SMDPModel, q_vi: np.ndarray) -> np.ndarray:
    # A constant step alpha leaves Q fluctuating around its fixed point with sd about
    # sqrt(alpha / (2 - alpha)) x the sd of the one-step target (0.33 x for alpha = 0.2);
    # allow 3 of those, plus 0.3 for the noise of Q(s') carried into every target.
    # Measured over seeds 0-5: worst |Q - Q_VI| / tolerance = 0.81; with gamma^k -> gamma, ~8.
    return 0.3 + 3 * np.sqrt(ALPHA / (2 - ALPHA)) * target_sd(model, q_vi)


def disagreements(q: np.ndarray, visits: np.ndarray, model: SMDPModel, q_vi: np.ndarray) -> list[str]:
    tol = tolerance(model, q_vi)
    out = []
    for s in range(PICKPLACE.n_states):
        ok = visits[s] >= OFTEN
        if not ok.any():
            continue
        name = tuple(PICKPLACE.state(s))
        bad = ok & ~(np.abs(q[s] - q_vi[s]) <= tol[s])
        out += [f"{name} {PICKPLACE.actions[a]}: Q={q[s, a]:.3f} VI={q_vi[s, a]:.3f} tol={tol[s, a]:.3f}"
                for a in np.flatnonzero(bad)]
        if visits[s].sum() >= 5 * OFTEN:
            a_q, v_best = int(np.argmax(q[s])), np.nanmax(q_vi[s])
            # the same greedy action, unless value iteration itself calls it a tie within noise
            if q_vi[s, a_q] < v_best - tol[s, a_q]:
                out.append(f"{name}: greedy {PICKPLACE.actions[a_q]} but VI says {PICKPLACE.actions[int(np.nanargmax(q_vi[s]))]}")
    return out


def test_qlearning_agrees_with_value_iteration_on_often_visited_states(learnt):
    model, q_vi = vi_for(learnt.q)
    assert disagreements(learnt.q, learnt.visits, model, q_vi) == []
    # the pick cycle states are all among the compared ones and VI's greedy policy does the cycle
    for state, action in [(("onObject", "empty", "objectsOnTable"), "graspObject"),
                          (("onObject", "grasping", "empty"), "moveToContainer"),
                          (("onContainer", "grasping", "empty"), "releaseObject"),
                          (("onContainer", "empty", "objectsOnTable"), "moveToObject")]:
        s = PICKPLACE.index(state)
        assert learnt.visits[s].sum() >= 5 * OFTEN
        assert PICKPLACE.actions[int(np.nanargmax(q_vi[s]))] == action


class DiscountPerAction(PickPlaceLearningEnv):
    """Reports every duration as 1 s to the learner: Eq. (1) with gamma instead of gamma^k."""

    def fast_step(self, action, z):
        s, r, _, done, event = super().fast_step(action, z)
        return s, r, 1.0, done, event


def test_agreement_check_rejects_gamma_instead_of_gamma_to_the_duration():
    q, visits = q_learning(DiscountPerAction(ROBOT, RULE), np.random.default_rng(0), EPISODES)
    model, q_vi = vi_for(q)
    assert len(disagreements(q, visits, model, q_vi)) >= 5


def test_value_iteration_solves_a_known_smdp():
    # state 0 --a0 (r=-1, gamma^k = 0.5)--> state 1 --a0 (r=0)--> terminal; a1 loops (r=-1, 0.9).
    counts = np.zeros((2, 2, 3))
    counts[0, 0, 1] = counts[1, 0, 2] = counts[0, 1, 0] = counts[1, 1, 1] = 10
    disc = np.zeros((2, 2, 3))
    disc[0, 0, 1], disc[1, 0, 2], disc[0, 1, 0], disc[1, 1, 1] = 0.5, 0.7, 0.9, 0.9
    model = SMDPModel(counts, np.array([[-1.0, -1.0], [0.0, -1.0]]), np.zeros((2, 2)), disc, disc ** 2, 0.9)
    q = value_iteration(model)
    np.testing.assert_allclose(q, [[-1.0, -1.9], [0.0, -1.0]], atol=1e-8)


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
    assert qt.meta["robot"] == ROBOT.name and qt.meta["gamma"] == 0.9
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
    assert learn_qtable(slow, episodes=10).meta["durations"]["moveToTable"] == [7.0, 0.5]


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
    a, b, c = (learn_qtable(ROBOT, episodes=300, seed=s) for s in (4, 4, 5))
    np.testing.assert_array_equal(a.q, b.q)
    assert not np.array_equal(a.q, c.q)


def test_state_index_round_trip():
    for i in range(PICKPLACE.n_states):
        assert PICKPLACE.index(PICKPLACE.state(i)) == i
    assert PICKPLACE.index({"armPosition": "onTable", "handStatus": "empty", "tableStatus": "empty"}) == \
        PICKPLACE.index(("onTable", "empty", "empty"))
    with pytest.raises(ValueError, match="armPosition"):
        PICKPLACE.index(("onShelf", "empty", "empty"))
