"""The exact pick & place SMDP over the full hidden state, and the shipped Q-table against it."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy import integrate, stats

from robots.description import load_robot
from services.arm.exact_smdp import (HiddenState, action_discounts, build_model, epsilon_greedy, expected_discount,
                                     occupancy, reference_policy, start_return, transition)
from services.arm.learning_env import PickPlaceLearningEnv
from services.arm.qlearning import EPSILON, RULE, default_qtable
from robots.tasks.smdp import PICKPLACE, PickPlaceWorld

ROBOT = load_robot()


@pytest.fixture(scope="module")
def reference():
    return reference_policy(ROBOT, EPSILON)


def test_shipped_qtable_takes_the_exact_greedy_action_in_every_reachable_state(reference):
    qt = default_qtable()
    reachable = reference.reachable()
    assert len(reachable) == 7
    assert {s: qt.best_action(s) for s in reachable} == {s: reference.best_action(s) for s in reachable}
    # the near-ties that constant-alpha learning got wrong: an empty hand heads for the object
    for s in [("onTable", "empty", "objectsOnTable"), ("outsideTable", "empty", "objectsOnTable")]:
        assert reference.best_action(s) == "moveToObject" and reference.gap(s) > 0.04


def test_expected_discount_is_the_integral_over_the_clipped_gaussian():
    for mean, sd, floor in [*((m, s, ROBOT.min_duration) for m, s in ROBOT.actions.values() if s > 0),
                            (0.3, 2.0, 0.2), (2.65, 0.56, 2.5)]:
        f = lambda x: 0.9 ** max(x, floor) * stats.norm.pdf(x, mean, sd)
        num = integrate.quad(f, -np.inf, floor)[0] + integrate.quad(f, floor, np.inf)[0]
        assert expected_discount(mean, sd, floor) == pytest.approx(num, abs=1e-9)
    assert action_discounts(ROBOT)["noAction"] == pytest.approx(0.9 ** 0.01, abs=1e-15)
    # Jensen: E[gamma^k] > gamma^E[k] for a spread duration
    assert expected_discount(3.25, 0.33, 0.2) > 0.9 ** 3.25


def test_the_last_placement_chain_by_hand():
    d = action_discounts(ROBOT)
    model = build_model(ROBOT)
    ref = reference_policy(ROBOT, EPSILON)
    q = ref.q_hidden
    v = lambda *h: q[model.index(HiddenState(*h))].max()
    assert v("onContainer", "grasping", 0, 0) == 0.0                       # release: terminal, reward 0
    assert v("onObject", "grasping", 0, 0) == pytest.approx(-1.0)            # moveToContainer, then release
    grasp = -1 - d["graspObject"]
    assert v("onObject", "empty", 1, 0) == pytest.approx(grasp)
    assert v("outsideTable", "empty", 1, 0) == pytest.approx(-1 + d["moveToObject"] * grasp)   # -2.32
    # one more to come: the placement clears the table (reward 0) and the last object appears
    assert q[model.index(HiddenState("onContainer", "grasping", 0, 1)), PICKPLACE.action_index("releaseObject")] == \
        pytest.approx(d["releaseObject"] * (-1 + d["moveToObject"] * grasp))
    # a move that stays put costs noAction's time
    i = model.index(HiddenState("onContainer", "empty", 1, 0))
    assert model.smdp.D[i, PICKPLACE.action_index("moveToContainer")] == pytest.approx(0.9 ** 0.01)


def test_hidden_counts_weigh_the_same_under_any_behaviour():
    """Every object's cycle is the same, so to_come = t is met in proportion to P(n > t)."""
    model = build_model(ROBOT)
    hold = [i for i, h in enumerate(model.states) if h.named() == ("onContainer", "grasping", "empty")]
    expect = np.array([10 - model.states[i].to_come for i in hold]) / 55
    chosen = {("onObject", "empty", "objectsOnTable"): "graspObject", ("onObject", "grasping", "empty"): "moveToContainer",
              ("onContainer", "grasping", "empty"): "releaseObject"}
    pick = np.array([PICKPLACE.action_index(chosen.get(tuple(s), "moveToObject")) for s in PICKPLACE.states()])
    for mu in (epsilon_greedy(model, pick, 0.1), np.full((len(model.states), 6), 1 / 6)):
        d = occupancy(model, mu)
        np.testing.assert_allclose(d[hold] / d[hold].sum(), expect, atol=1e-12)


def test_with_many_objects_to_come_the_hidden_optimum_stalls(reference):
    """gamma = 0.9/s with -1 per action: a table-container loop (-3.62) beats picking 7+ objects (-3.63)."""
    model, q = reference.model, reference.q_hidden
    act = lambda h: PICKPLACE.actions[int(np.argmax(q[model.index(h)]))]
    assert act(HiddenState("onContainer", "empty", 1, 0)) == "moveToObject"
    assert act(HiddenState("onContainer", "empty", 1, 9)) == "moveToTable"
    assert set(reference.hidden_greedy[("onContainer", "empty", "objectsOnTable")]) == {"moveToObject", "moveToTable"}


def test_exact_transitions_agree_with_the_learning_simulator():
    """Two codes written apart (exact_smdp.transition, learning_env via smdp.pickplace_effect)."""
    model = build_model(ROBOT)
    env, rng = PickPlaceLearningEnv(ROBOT, RULE), np.random.default_rng(0)
    noaction = ROBOT.actions["noAction"][0]
    for h in model.states:
        for a in PICKPLACE.actions:
            env.reset(rng)
            env.world, env.to_appear = PickPlaceWorld(h.armPosition, h.handStatus, h.on_table), h.to_come
            s2, r, k, done, _ = env.fast_step(PICKPLACE.action_index(a), 0.0)
            h2, r_exact, unchanged = transition(h, a)
            assert done == (h2 is None) and r == r_exact, (h, a)
            if h2 is not None:
                assert PICKPLACE.state(s2) == h2.named() and env.world.objects_on_table == h2.on_table
                assert env.to_appear == h2.to_come, (h, a)
            assert (k == noaction) == (unchanged or a == "noAction"), (h, a)


def test_reference_follows_the_robot_description():
    slow = dataclasses.replace(ROBOT, actions={**ROBOT.actions, "moveToObject": (9.0, 0.5)})
    d = action_discounts(slow)
    assert d["moveToObject"] == pytest.approx(expected_discount(9.0, 0.5, slow.min_duration))
    assert d["moveToObject"] < action_discounts(ROBOT)["moveToObject"]


def test_no_single_change_of_the_reference_policy_earns_more_from_the_start(reference):
    """The aliased fixed point also maximises the expected return from the start (exact_smdp.start_return)."""
    pi = np.array([int(np.argmax(row)) if not np.isnan(row).all() else 5 for row in reference.q])
    best = start_return(reference.model, pi)
    assert best == pytest.approx(-3.4248, abs=1e-4)
    for s in reference.reachable():
        for a in range(6):
            other = pi.copy()
            other[PICKPLACE.index(s)] = a
            assert start_return(reference.model, other) <= best + 1e-12, (s, PICKPLACE.actions[a])
    start = PICKPLACE.index(("outsideTable", "empty", "objectsOnTable"))
    other = pi.copy()
    other[start] = PICKPLACE.action_index("moveToContainer")
    assert start_return(reference.model, other) < best - 0.005      # the container first: -3.433
