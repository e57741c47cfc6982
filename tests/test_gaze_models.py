"""Unc, RU and RUG (Sec. 3.5) on constructed cases where the right answer is known."""
import numpy as np
import pytest

from protocol.config import TrialConfig
from robots.description import load_robot
from services.gaze.models import RU, RUG, Unc, arm_view
from services.gaze.strategies import GazeInput, make_strategy

ROBOT = load_robot()
CFG = TrialConfig(threshold_cm=1.0, particles=300)


def cloud(rng, xy, sd, n=300):
    return np.asarray(xy) + rng.normal(0, sd, (n, 2))


def cmd(arm, pos="onTable", hand="empty", action="noAction", at=None, hand_target=None, held=None):
    return {"arm": arm, "action": action, "landmark": None, "target": None,
            "state": {"armPosition": pos, "handStatus": hand, "tableStatus": "objectsOnTable"},
            "values": {}, "hand_target": hand_target, "at_object": at, "held": held}


def make(cls, seed=0):
    return cls(np.random.default_rng(seed), robot=ROBOT, config=CFG)


def test_unc_fixates_the_landmark_whose_uncertainty_falls_most():
    rng = np.random.default_rng(1)
    lms = {"obj-1": cloud(rng, (0.45, 0.15), 0.002), "obj-2": cloud(rng, (0.45, -0.15), 0.03),
           "container-left": cloud(rng, (0.24, 0.33), 0.002)}
    kinds = {"obj-1": "object", "obj-2": "object", "container-left": "container"}
    ch = make(Unc).choose(GazeInput(lms, kinds, {"left": cmd("left"), "right": cmd("right")}))
    assert ch.landmark == "obj-2" and ch.arm == "right" and ch.score > 0.005


def test_ru_looks_where_value_is_highest_rug_where_the_gain_is():
    """Fig. 1's point: the left arm's object is already certain (high value, nothing to gain);
    the right arm's is uncertain (lower value, much to gain). RU picks the first, RUG the second."""
    rng = np.random.default_rng(2)
    lms = {"obj-1": cloud(rng, (0.45, 0.15), 0.001), "obj-2": cloud(rng, (0.45, -0.15), 0.015)}
    kinds = {k: "object" for k in lms}
    inp = GazeInput(lms, kinds, {"left": cmd("left"), "right": cmd("right")})
    ru, rug = make(RU).choose(inp), make(RUG).choose(inp)
    assert (ru.landmark, ru.arm) == ("obj-1", "left")
    assert (rug.landmark, rug.arm) == ("obj-2", "right") and rug.score > 0


def test_rug_helps_the_arm_that_waits_to_grasp():
    """An arm over its object needs the object inside the threshold of its hand to grasp."""
    rng = np.random.default_rng(3)
    lms = {"obj-1": cloud(rng, (0.45, 0.15), 0.012), "obj-2": cloud(rng, (0.50, -0.20), 0.012),
           "container-right": cloud(rng, (0.24, -0.33), 0.012)}
    kinds = {"obj-1": "object", "obj-2": "object", "container-right": "container"}
    arms = {"left": cmd("left", pos="onObject", at="obj-1", hand_target=[0.45, 0.15]),
            "right": cmd("right", pos="outsideTable")}
    ch = make(RUG).choose(GazeInput(lms, kinds, arms))
    assert ch.landmark == "obj-1" and ch.arm == "left"


def test_models_plan_for_the_state_the_running_action_leads_to():
    means = {"obj-1": np.array([0.45, 0.15]), "container-left": np.array([0.24, 0.33])}
    kinds = {"obj-1": "object", "container-left": "container"}
    v = arm_view(ROBOT, "left", cmd("left", action="graspObject", pos="onObject", at="obj-1",
                                     hand_target=[0.45, 0.15]), means, kinds)
    assert v.state == ("onObject", "grasping", "empty") and v.objects == () and v.container == "container-left"
    v = arm_view(ROBOT, "left", cmd("left", action="moveToObject", at="obj-1", hand_target=[0.45, 0.15]), means, kinds)
    assert v.state == ("onObject", "empty", "objectsOnTable") and v.grasp_target == "obj-1"
    v = arm_view(ROBOT, "right", cmd("right"), means, kinds)
    assert v.objects == () and v.container is None             # nothing of the right arm's is known


@pytest.mark.parametrize("name", ["unc", "ru", "rug"])
def test_models_are_seeded_and_handle_empty_memory(name):
    kw = dict(robot=ROBOT, config=CFG)
    assert make_strategy(name, np.random.default_rng(0), **kw).choose(GazeInput({}, {}, {})).landmark is None
    rng = np.random.default_rng(4)
    lms = {"obj-1": cloud(rng, (0.45, 0.15), 0.01), "obj-2": cloud(rng, (0.4, -0.2), 0.01)}
    inp = GazeInput(lms, {k: "object" for k in lms}, {})
    a = make_strategy(name, np.random.default_rng(7), **kw).choose(inp)
    b = make_strategy(name, np.random.default_rng(7), **kw).choose(inp)
    assert a == b


def test_the_gaze_reads_each_arms_last_applied_command_and_waits_for_it():
    """A model plans with every arm's latest command the sim applied, whichever event it came
    with; if that command has not arrived yet, the gaze waits for it (order across services
    is not guaranteed)."""
    from protocol import keys
    from protocol.codec import decode, encode
    from protocol.config import TrialConfig
    from protocol.messages import make
    from services.gaze.service import GazeService
    from services.runtime.bus import LocalBus

    bus = LocalBus()
    gaze = GazeService("tg", TrialConfig(strategy="rug", seed=1), bus)
    seen = []
    gaze.strategy.choose = lambda inp: (seen.append(dict(inp.arms)), type("C", (), {"landmark": None})())[1]
    gaze.attach()
    answers = []
    bus.subscribe(keys.gaze_command("tg"), lambda k, p: answers.append(decode(p)))

    def command(seq, arm, action):
        return encode(make("arm_command", seq=seq, arm=arm, action=action, landmark=None, target=None,
                           state={"armPosition": "onTable", "handStatus": "empty", "tableStatus": "empty"},
                           values={}, hand_target=None, at_object=None, held=None))
    beliefs = make("beliefs", seq=5, t=10.0, frame=True, acting=[], arm_results=[],
                   commands={"left": 3, "right": -1}, landmarks=[])
    bus.publish(keys.arm_command("tg", "left"), command(1, "left", "moveToTable"))
    bus.publish(keys.beliefs("tg", keys.event_tag(True, [])), encode(beliefs))
    bus.drain()
    assert answers == []                          # the left arm's command 3 has not come yet
    bus.publish(keys.arm_command("tg", "left"), command(3, "left", "graspObject"))
    bus.drain()
    assert [a["seq"] for a in answers] == [5]
    assert seen[-1]["left"]["seq"] == 3 and seen[-1]["left"]["action"] == "graspObject"
    assert "right" not in seen[-1]
