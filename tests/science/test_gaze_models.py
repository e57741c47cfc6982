"""Unc, RU and RUG (Sec. 3.5) on constructed cases where the right answer is known."""
import numpy as np
import pytest

from protocol.config import TrialConfig
from robots.description import load_robot
from services.gaze.models import RU, RUG, Unc, arm_view
from services.gaze.registry import make_strategy
from services.gaze.strategies import Choice, GazeInput

ROBOT = load_robot()
CFG = TrialConfig(threshold_cm=1.0, particles=300, lookahead_forgetting="off")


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
    gaze.strategy.choose = lambda inp: (seen.append(dict(inp.arms)), Choice(None))[1]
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


# -- Eq. (2) in one place, Eq. (7)'s cached value, the look-ahead's forgetting ---------------------

def _random_case(rng):
    from services.arm.qlearning import default_qtable
    q = default_qtable()
    side = "left"
    lms = {f"obj-{k}": cloud(rng, (rng.uniform(0.35, 0.6), rng.uniform(0.06, 0.3)), rng.uniform(0.001, 0.02))
           for k in range(rng.integers(1, 4))}
    lms["container-left"] = cloud(rng, (0.24, 0.33), rng.uniform(0.001, 0.03))
    kinds = {k: ("container" if k.startswith("container") else "object") for k in lms}
    at = "obj-0" if rng.random() < 0.5 else None
    hand = None if at is None else (pf_mean(lms["obj-0"]) + rng.normal(0, 0.005, 2)).tolist()
    c = cmd(side, pos="onObject" if at else "onTable", action="noAction", at=at, hand_target=hand)
    return q, side, lms, kinds, c


def pf_mean(p):
    return np.asarray(p).mean(axis=0)


@pytest.mark.parametrize("reach", ["physics", "threshold"])
def test_the_gaze_values_an_arm_exactly_as_the_arm_selects_eq_2_in_one_place(reach):
    """The look-ahead's current value is max_a of the very values the arm controller computes."""
    from services.arm.qmdp import discrete_state, select_action
    from services.gaze.models import ArmValue
    rng = np.random.default_rng(11)
    cfg = TrialConfig(threshold_cm=1.0, container_reach=reach)
    radius = ROBOT.reach_radius("container", cfg.threshold_m, reach)
    for _ in range(40):
        q, side, lms, kinds, c = _random_case(rng)
        means = {i: pf_mean(p) for i, p in lms.items()}
        view = arm_view(ROBOT, side, c, means, kinds)
        objects = {i: lms[i] for i in view.objects}
        sel = select_action(q, discrete_state(*view.state[:2], bool(objects)), objects, lms["container-left"],
                            view.hand_xy, view.grasp_target, cfg.threshold_m, "container-left", radius)
        av = ArmValue(q, view, cfg.threshold_m, radius, lms)
        assert float(av.value()) == pytest.approx(max(sel.values.values()), abs=1e-12)


def test_eq_2_is_written_once():
    """No service keeps its own copy of Q-MDP's success/failure value (Sec. 3.4.2)."""
    import pathlib
    import re
    root = pathlib.Path(__file__).resolve().parents[2] / "services"
    pattern = re.compile(r"q_second\s*-\s*1|q2\s*-\s*1|- 1\.0\)|\(1\.0 - p\)")
    hits = [str(f.relative_to(root)) for f in root.rglob("*.py") if pattern.search(f.read_text())]
    assert hits == ["arm/qmdp.py"]


def test_rug_gain_uses_the_value_the_arm_cached_at_its_selection():
    """Eq. (7): max_a V^a "is calculated during the manipulation action selection ... can be cached".
    An arm that reports a high current value gains less from a look than one that reports a low
    one, whatever the clouds say now; recomputed, both arms are judged on the clouds alone."""
    rng = np.random.default_rng(5)
    lms = {"obj-1": cloud(rng, (0.45, 0.15), 0.006), "obj-2": cloud(rng, (0.45, -0.15), 0.006)}
    kinds = {k: "object" for k in lms}
    arms = {"left": {**cmd("left"), "values": {"moveToObject": -1.0, "noAction": -9.0}},
            "right": {**cmd("right"), "values": {"moveToObject": -9.0, "noAction": None}}}
    inp = GazeInput(lms, kinds, arms)
    cached = RUG(np.random.default_rng(0), robot=ROBOT,
                 config=TrialConfig(lookahead_forgetting="off", current_value="cached")).choose(inp)
    assert cached.arm == "right"
    recomputed = RUG(np.random.default_rng(0), robot=ROBOT,
                     config=TrialConfig(lookahead_forgetting="off", current_value="recomputed")).choose(inp)
    assert recomputed.candidates["left"][1] == pytest.approx(recomputed.candidates["right"][1], abs=0.5)
    assert cached.candidates["right"][1] > cached.candidates["left"][1] + 5


def test_allocation_goes_to_the_arm_with_the_higher_score_and_is_logged():
    rng = np.random.default_rng(6)
    lms = {"obj-1": cloud(rng, (0.45, 0.15), 0.003), "obj-2": cloud(rng, (0.45, -0.15), 0.02),
           "container-left": cloud(rng, (0.24, 0.33), 0.002), "container-right": cloud(rng, (0.24, -0.33), 0.002)}
    kinds = {k: ("container" if k.startswith("container") else "object") for k in lms}
    inp = GazeInput(lms, kinds, {"left": cmd("left"), "right": cmd("right")})
    for cls in (Unc, RU, RUG):
        ch = make(cls).choose(inp)
        scores = {a: c[1] for a, c in ch.candidates.items() if c is not None}
        assert ch.arm == max(scores, key=scores.get) and ch.landmark == ch.candidates[ch.arm][0]
        d = ch.decision()
        assert d["allocated"] == ch.arm and d["arms"][ch.arm]["landmark"] == ch.landmark


def test_the_look_ahead_forgets_as_memory_will_before_the_fixation_ends():
    """Memory adds N(0, 1 cm) per full 1.5 s unseen (Sec. 3.4.1); the imagined fixation ends
    robot.fixation_cost (2.65 s) later, so the look-ahead starts from clouds forgotten the same
    number of times as VisualMemory.advance will forget them."""
    from services.memory.visual_memory import VisualMemory
    from services.perception.observation_model import default_model
    rng = np.random.default_rng(8)
    t = 10.0
    lms = {f"obj-{k}": cloud(rng, (0.45, 0.1 + 0.05 * k), 0.0005, n=4000) for k in range(4)}
    seen = {"obj-0": 9.9, "obj-1": 9.0, "obj-2": 7.0, "obj-3": 3.0}
    unc = Unc(np.random.default_rng(0), robot=ROBOT, config=TrialConfig(particles=4000))
    then = unc.clouds_then(GazeInput(lms, {k: "object" for k in lms}, {}, t, seen))
    vm = VisualMemory((0.15, 0.7), (-0.45, 0.45), 4000, default_model(), 1.0, 1.5, 0.01, np.random.default_rng(1))
    vm.landmarks = {}
    from services.memory.visual_memory import Landmark
    for k, p in lms.items():
        vm.landmarks[k] = Landmark(k, "object", p.copy(), seen[k])
    vm.advance(t)
    before = {k: lm.particles.copy() for k, lm in vm.landmarks.items()}
    vm.advance(t + ROBOT.fixation_cost)
    for k in lms:
        added_mem = np.std(vm.landmarks[k].particles - before[k])
        added_gaze = np.std(then[k] - lms[k])
        assert added_gaze == pytest.approx(added_mem, rel=0.1, abs=1e-9)
    off = Unc(np.random.default_rng(0), robot=ROBOT, config=TrialConfig(particles=4000, lookahead_forgetting="off"))
    assert all(off.clouds_then(GazeInput(lms, {k: "object" for k in lms}, {}, t, seen))[k] is lms[k] for k in lms)


def test_imagined_observations_come_from_where_the_landmark_is_believed_to_be_not_the_forgotten_cloud():
    """Forgetting widens memory's cloud (Sec. 3.4.1) but does not move the landmark: an imagined
    fixation of a landmark known to 1 mm, forgotten by 1 cm before the fixation ends, must be
    imagined to see it within the OM's noise of where it is known to be (issue 12: drawing the
    true position from the forgotten cloud made a fixation of the bar's grasp site look as if it
    would reveal the bar 1 cm from the hand)."""
    rng = np.random.default_rng(3)
    xy = np.array([0.45, -0.1])
    lms = {"obj-1": cloud(rng, xy, 0.001, n=2000)}
    inp = GazeInput(lms, {"obj-1": "object"}, {}, 10.0, {"obj-1": 9.0})    # forgotten once by 11.65 s
    g = RU(np.random.default_rng(0), robot=ROBOT,
           config=TrialConfig(particles=2000, imagined_observations=200, lookahead_forgetting="on"))
    ids, _, prior = g.clouds_stacked(inp)
    assert np.std(prior[0] - lms["obj-1"]) > 0.008                         # the prior is forgotten
    means = g.imagine(inp, ids, prior).mean()[0]                            # (O, 2) posterior means
    # the OM's central bin has sd ~0.3-0.4 cm; from the forgotten cloud they would scatter ~1 cm
    assert np.sqrt(np.mean(np.sum((means - xy) ** 2, axis=1))) < 0.006
