"""Q-MDP action selection from particle beliefs (Sec. 3.4.2, Eq. 2)."""
from __future__ import annotations

import numpy as np
import pytest

from services.arm.qlearning import QTable, default_qtable
from services.arm.qmdp import discrete_state, expected_value, select_action, success_probability
from robots.tasks.smdp import PICKPLACE

THR = 0.01
J = 2000
#                 moveToObject moveToTable moveToContainer graspObject releaseObject noAction
ROWS = {("onContainer", "empty", "objectsOnTable"): [-3.2, -3.5, -3.4, -3.9, -4.0, -4.3],
        ("onObject", "empty", "objectsOnTable"): [-3.6, -3.7, -3.5, -2.9, -3.8, -3.9]}


def table(rows=ROWS) -> QTable:
    q = np.full((PICKPLACE.n_states, PICKPLACE.n_actions), -5.0)
    for s, row in rows.items():
        q[PICKPLACE.index(s)] = row
    return QTable("pickplace", PICKPLACE.variables, PICKPLACE.actions, q, np.ones_like(q, dtype=np.int64))


def cloud(xy, sd, seed=0, n=J) -> np.ndarray:
    return np.random.default_rng(seed).normal(xy, sd, (n, 2))


S_CONT = ("onContainer", "empty", "objectsOnTable")
S_OBJ = ("onObject", "empty", "objectsOnTable")
CONTAINER = cloud((0.24, 0.33), 0.001, seed=9)


def test_tight_cloud_chooses_move_to_object_then_grasp():
    qt = table()
    sel = select_action(qt, S_CONT, {"obj-1": cloud((0.45, 0.2), 0.001)}, CONTAINER, threshold=THR)
    assert sel.action == "moveToObject" and sel.landmark == "obj-1"
    assert np.allclose(sel.target_xy, (0.45, 0.2), atol=1e-3)
    assert sel.values["moveToObject"] == pytest.approx(-3.2, abs=1e-9)      # every particle succeeds
    sel = select_action(qt, S_OBJ, {"obj-1": cloud((0.45, 0.2), 0.001)}, CONTAINER,
                        hand_xy=(0.45, 0.2), grasp_target="obj-1", threshold=THR)
    assert sel.action == "graspObject" and sel.landmark == "obj-1" and sel.target_xy == (0.45, 0.2)


def test_wide_cloud_falls_to_second_best_minus_one_and_another_action_wins():
    qt = table()
    sel = select_action(qt, S_CONT, {"obj-1": cloud((0.45, 0.2), 0.2)}, CONTAINER, threshold=THR)
    p = sel.success["moveToObject"]
    assert p < 0.01
    second = -3.4                                                # moveToContainer, the 2nd best
    assert sel.values["moveToObject"] == pytest.approx(p * -3.2 + (1 - p) * (second - 1))
    assert sel.values["moveToObject"] < second - 0.95
    assert sel.action == "moveToContainer"                       # the best of the rest

def test_grasp_off_target_hand_loses_to_another_action():
    qt = table()
    obj = {"obj-1": cloud((0.45, 0.2), 0.001)}
    sel = select_action(qt, S_OBJ, obj, CONTAINER, hand_xy=(0.45, 0.23), grasp_target="obj-1", threshold=THR)
    assert sel.success["graspObject"] == 0.0 and sel.values["graspObject"] == pytest.approx(-3.5 - 1)
    assert sel.action == "moveToContainer"


def test_success_probability_matches_the_gaussian_offset_distribution():
    # isotropic Gaussian particles around the target: offset is Rayleigh, P(r <= t) = 1 - exp(-t^2 / 2 sd^2)
    rng = np.random.default_rng(1)
    sd = np.array([0.005, 0.01, 0.02])
    target = np.array([[0.4, 0.1], [0.5, -0.2], [0.3, 0.0]])
    n = 20000
    particles = target[:, None, :] + rng.normal(0, 1, (3, n, 2)) * sd[:, None, None]    # (landmarks, J, 2)
    p = success_probability(particles, target, THR)
    exact = 1 - np.exp(-THR ** 2 / (2 * sd ** 2))
    assert p.shape == (3,)
    assert np.all(np.abs(p - exact) < 4 * np.sqrt(exact * (1 - exact) / n))
    # vectorised over (landmarks, imagined observations, particles, 2) == looped
    big = rng.normal(0.4, 0.01, (4, 5, 300, 2))
    tgt = rng.normal(0.4, 0.005, (4, 5, 2))
    loop = np.array([[np.mean(np.linalg.norm(big[i, j] - tgt[i, j], axis=1) <= THR) for j in range(5)] for i in range(4)])
    np.testing.assert_allclose(success_probability(big, tgt, THR), loop)


def test_the_most_certain_of_two_objects_is_targeted():
    qt = table()
    objs = {"obj-1": cloud((0.40, 0.2), 0.012, seed=1), "obj-2": cloud((0.55, 0.1), 0.003, seed=2)}
    sel = select_action(qt, S_CONT, objs, CONTAINER, threshold=THR)
    assert sel.action == "moveToObject" and sel.landmark == "obj-2"
    assert sel.success["moveToObject"] > 0.99
    assert np.allclose(sel.target_xy, (0.55, 0.1), atol=1e-3)


def test_unavailable_actions_are_never_chosen():
    qt = table()
    sel = select_action(qt, S_CONT, {}, None, threshold=THR)      # nothing in memory
    for a in ("moveToObject", "moveToContainer", "graspObject"):
        assert sel.values[a] == -np.inf
    assert sel.action == "moveToTable"
    # grasp without a target object, even when its Q-value is the best
    sel = select_action(qt, S_OBJ, {"obj-1": cloud((0.45, 0.2), 0.001)}, None, hand_xy=(0.45, 0.2), threshold=THR)
    assert sel.values["graspObject"] == -np.inf and sel.action != "graspObject"
    # second best is ranked over available actions: with the container unseen it is moveToTable
    sel = select_action(qt, S_CONT, {"obj-1": cloud((0.45, 0.2), 0.3)}, None, threshold=THR)
    assert sel.values["moveToObject"] == pytest.approx(-3.5 - 1, abs=0.01)


def test_no_action_wins_exact_ties_and_first_listed_wins_other_ties():
    zeros = QTable("pickplace", PICKPLACE.variables, PICKPLACE.actions,
                   np.zeros((PICKPLACE.n_states, PICKPLACE.n_actions)), np.zeros((16, 6), dtype=np.int64))
    assert select_action(zeros, ("onContainer", "empty", "empty"), {}, CONTAINER, threshold=THR).action == "noAction"
    tie = table({S_CONT: [-3.0, -3.0, -3.0, -4.0, -4.0, -4.0]})
    sel = select_action(tie, S_CONT, {}, CONTAINER, threshold=THR)
    assert sel.action == "moveToTable"         # moveToObject unavailable; first listed of the tie


def test_expected_value_is_the_particle_mean_of_eq2():
    p = np.array([0.0, 0.25, 1.0])
    np.testing.assert_allclose(expected_value(p, -3.0, -3.5), [-4.5, 0.25 * -3.0 + 0.75 * -4.5, -3.0])


def test_learnt_table_picks_a_well_seen_object_and_skips_a_poorly_seen_one():
    qt = default_qtable()
    s = discrete_state("onContainer", "empty", True)
    good = select_action(qt, s, {"obj-1": cloud((0.45, 0.2), 0.002)}, CONTAINER, threshold=THR)
    assert good.action == "moveToObject"
    bad = select_action(qt, s, {"obj-1": cloud((0.45, 0.2), 0.15)}, CONTAINER, threshold=THR)
    assert bad.action != "moveToObject"


def test_discrete_state_validates_its_inputs():
    assert discrete_state("onTable", "grasping", False) == ("onTable", "grasping", "empty")
    with pytest.raises(ValueError, match="armPosition"):
        discrete_state("onShelf", "empty", True)
    with pytest.raises(ValueError, match="handStatus"):
        discrete_state("onTable", "full", True)
