"""The rewards task (the paper's Sec. 6) on constructed cases: which target RU (Eq. 4-6) and RUG
(Eq. 7-8) fixate when an HRLU and an LRHU object compete, each arm with one of them.

The clouds are built so that the equations fix the outcome. A Dirac-like cloud (every particle
within 1 mm of its mean, threshold 1 cm) has success probability 1 now and after any imagined look:
its arm's Eq. 5 value is Q(s, moveToObject) of its object's kind exactly and its Eq. 7 gain exactly
0. A wide cloud (sd 3 cm) has a low success probability now and a high one after a look (the
observation model's sd is 0.3-0.45 cm): its arm's Eq. 5 value is at most Q(s, moveToObject) of its
kind, and its gain positive. No container is in memory, so each arm's one candidate is its object.
With the shipped Q-table an HRLU object's actions are worth more than an LRHU one's (the table's
objectReward rows); a table with the two kinds' rows swapped stands for a task where the
low-reward kind is worth more, and turns Eq. 5's answer round.
"""
import math

import numpy as np
import pytest

from protocol.config import ConfigError, TrialConfig
from robots.description import load_robot
from robots.errors import DescriptionError
from robots.tasks.rewards import parse_rewards, rewards_layout
from services.arm.qlearning import QTable, default_qtable
from services.arm.qmdp import action_values
from services.arm.rewards_qmdp import q_rows, rewards_action_values, select_rewards_action
from services.gaze.models import RU, RUG
from services.gaze.strategies import GazeInput

ROBOT = load_robot()
CFG = TrialConfig(task="rewards", threshold_cm=1.0, particles=400, lookahead_forgetting="off")
START = ("outsideTable", "empty", "objectsOnTable")
HR, LR = "hr-1", "lr-2"
HR_XY, LR_XY = (0.40, -0.10), (0.60, 0.28)          # the right arm's side, the left arm's side


def table(swapped=False) -> QTable:
    q = default_qtable("rewards")
    if not swapped:
        return q
    v = q.q.copy()
    v[0::2], v[1::2] = q.q[1::2], q.q[0::2]          # objectReward is the last variable: high, low alternate
    return QTable(q.task, q.variables, q.actions, v, q.visits, q.meta)


def clouds(hr_wide: bool, seed=3):
    rng = np.random.default_rng(seed)
    tight = lambda xy: np.asarray(xy) + rng.uniform(-0.0007, 0.0007, (400, 2))
    wide = lambda xy: np.asarray(xy) + rng.normal(0, 0.03, (400, 2))
    return {HR: (wide if hr_wide else tight)(HR_XY), LR: (tight if hr_wide else wide)(LR_XY)}


def choose(cls, q, lms, seed=0):
    inp = GazeInput(lms, {k: "object" for k in lms}, {}, 0.0, {k: 0.0 for k in lms})
    return cls(np.random.default_rng(seed), robot=ROBOT, config=CFG, qtable=q).choose(inp)


def q_of(q, kind, action="moveToObject"):
    return q_rows(q, START)[kind][action]


def test_the_shipped_table_values_an_hrlu_object_above_an_lrhu_one():
    q = table()
    assert q_of(q, "high") > q_of(q, "low") + 0.5        # the 2.8 reward, discounted over a cycle (rewards.toml)
    assert max(q_rows(q, START)["low"].values()) < q_of(q, "high")


@pytest.mark.parametrize("swapped, hr_wide, ru_to, rug_to", [
    (False, False, HR, LR),     # Sec. 6's case: HRLU certain, LRHU uncertain -> RU: HRLU, RUG: LRHU
    (False, True, HR, HR),      # the HRLU object uncertain: both look at it (RU for its worth, RUG for its gain)
    (True, False, LR, LR),      # the low-reward kind worth more, and uncertain: both look at it
    (True, True, LR, HR),       # worth swapped, uncertainty swapped: RU to LRHU, RUG to HRLU
])
def test_ru_follows_eq5_and_rug_eq7(swapped, hr_wide, ru_to, rug_to):
    q = table(swapped)
    lms = clouds(hr_wide)
    tight_kind, tight_arm, wide_arm = ("low", "left", "right") if hr_wide else ("high", "right", "left")
    wide_kind = "high" if tight_kind == "low" else "low"
    # what the equations say: Eq. 5's value of the certain target is its kind's Q exactly, the
    # uncertain one's at most its kind's Q; Eq. 7's gain of the certain one is 0, of the other > 0
    ru = choose(RU, q, lms)
    assert ru.candidates[tight_arm][1] == pytest.approx(q_of(q, tight_kind), abs=1e-9)
    assert ru.candidates[wide_arm][1] <= q_of(q, wide_kind) + 1e-9
    eq5 = tight_arm if q_of(q, tight_kind) > ru.candidates[wide_arm][1] else wide_arm
    assert ru.arm == eq5 and ru.landmark == ru_to
    rug = choose(RUG, q, lms)
    assert rug.candidates[tight_arm][1] == pytest.approx(0.0, abs=1e-9)
    assert rug.candidates[wide_arm][1] > 0.01
    assert rug.arm == wide_arm and rug.landmark == rug_to


def test_the_arm_values_each_object_in_the_state_of_its_kind():
    """Eq. (2) per object (services/arm/rewards_qmdp.py): both certain, the arm reaches for the HRLU
    object with the shipped table and for the LRHU one with the kinds' rows swapped; holding an object,
    every action is valued in the held object's state."""
    rng = np.random.default_rng(0)
    objs = {LR: np.asarray((0.30, 0.10)) + rng.uniform(-5e-4, 5e-4, (200, 2)),
            HR: np.asarray((0.40, 0.12)) + rng.uniform(-5e-4, 5e-4, (200, 2))}
    sel = select_rewards_action(table(), START, objs, None)
    assert (sel.action, sel.landmark) == ("moveToObject", HR)
    assert sel.values["moveToObject"] == pytest.approx(q_of(table(), "high"))
    sel = select_rewards_action(table(True), START, objs, None)
    assert (sel.action, sel.landmark) == ("moveToObject", LR)
    rows = q_rows(table(), ("onObject", "grasping", "objectsOnTable"))
    v, _ = rewards_action_values(rows, ["high", "low"], "low", np.array([1.0, 1.0]))
    assert v["noAction"] == pytest.approx(rows["low"]["noAction"])
    # one kind only: pick & place's Eq. 2 (qmdp.action_values) exactly
    rows = q_rows(table(), START)
    p = np.array([0.3, 0.9])
    v1, b1 = rewards_action_values(rows, ["low", "low"], None, p)
    v0, b0 = action_values(rows["low"], p)
    assert int(b1) == int(b0) == 1 and {a: float(x) for a, x in v1.items()} == {a: float(x) for a, x in v0.items()}


def _raw():
    import tomllib
    from robots.tasks.rewards import REWARDS_FILE
    return tomllib.loads(REWARDS_FILE.read_text())


@pytest.mark.parametrize("value, message", [
    (-1.0, "kinds.low.reward must be >= 0"),
    (float("nan"), "kinds.low.reward must be a finite number"),
    (math.inf, "kinds.low.reward must be a finite number"),
    ("high", "kinds.low.reward must be a finite number"),
    (True, "kinds.low.reward must be a finite number"),
])
def test_a_bad_reward_in_the_description_is_a_clear_error(value, message):
    raw = _raw()
    raw["kinds"]["low"]["reward"] = value
    with pytest.raises(DescriptionError, match=message):
        parse_rewards(raw)


def test_other_bad_descriptions_name_what_is_wrong():
    raw = _raw()
    raw["kinds"]["high"]["spawn_x"] = [0.5, 0.4]
    with pytest.raises(DescriptionError, match="kinds.high.spawn_x must have low < high"):
        parse_rewards(raw)
    raw = _raw()
    del raw["kinds"]["low"]
    with pytest.raises(DescriptionError, match=r"\[kinds\] must define exactly"):
        parse_rewards(raw)
    raw = _raw()
    raw["kinds"]["low"]["prefix"] = raw["kinds"]["high"]["prefix"]
    with pytest.raises(DescriptionError, match="prefix of its own"):
        parse_rewards(raw)


def test_the_shipped_description_parses_and_names_kinds_by_id():
    lay = rewards_layout()
    assert lay.kind_of("hr-7").label == "HRLU" and lay.kind_of("lr-8").label == "LRHU"
    assert lay.kind_of("container-left") is None
    assert lay.kinds["high"].reward > lay.kinds["low"].reward >= 0


def test_the_task_fixes_the_fields_it_has_one_reading_of():
    with pytest.raises(ConfigError, match="task rewards takes --frames detections"):
        TrialConfig(task="rewards", frames="images")


def test_within_one_arm_a_certain_hrlu_object_makes_every_look_tie():
    """Both objects in the left arm's reach, the LRHU one first in memory. With the HRLU object
    certain, the arm's best value after any look is that object's (Eq. 2): RU's Eq. 5 score is the
    same for both looks and RUG's Eq. 7 gain is 0 for both, so both take the first in memory (the
    LRHU object); with some uncertainty left on the HRLU object, a look at it raises the arm's value
    and both take it. Within one arm the equations do not tell RU from RUG: only the allocation
    between the arms does (test_ru_follows_eq5_and_rug_eq7)."""
    q = table()
    rng = np.random.default_rng(3)
    for hr_sd, expected in ((0.0005, LR), (0.004, HR)):
        lms = {LR: np.asarray((0.60, 0.28)) + rng.normal(0, 0.02, (400, 2)),
               HR: np.asarray((0.40, 0.10)) + rng.normal(0, hr_sd, (400, 2))}
        ru, rug = choose(RU, q, lms), choose(RUG, q, lms)
        assert ru.arm == rug.arm == "left" and ru.landmark == rug.landmark == expected
        if expected == LR:
            assert ru.score == pytest.approx(q_of(q, "high"), abs=1e-9) and rug.score == pytest.approx(0.0, abs=1e-9)
        else:
            assert rug.score > 0.01


def test_a_table_learnt_with_other_rewards_is_refused_naming_the_command(tmp_path):
    from robots.errors import ModelMismatch
    from services.models import check_task_rewards
    meta = dict(default_qtable("rewards").meta)
    assert meta["task_rewards"] == {k.name: k.reward for k in rewards_layout().kinds.values()}
    check_task_rewards(meta, "qtable-rewards-v1.json", "gazelab learn qtable --task rewards")
    meta["task_rewards"] = {"high": 5.0, "low": 0.0}
    with pytest.raises(ModelMismatch, match=r"learnt with the rewards .* relearn it with `gazelab learn qtable --task rewards`"):
        check_task_rewards(meta, "qtable-rewards-v1.json", "gazelab learn qtable --task rewards")
