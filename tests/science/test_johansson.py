"""Johansson's task (Sec. 5): its SMDP's semantics, the learnt policy, the landmarks, the measures."""
from __future__ import annotations

import json

import numpy as np
import pytest

from orchestrator.measures.johansson import (HUMAN_SEQUENCE, PHASES, action_phases, fixation_sequence, levenshtein,
                                    merge_repeats, trial_measures)
from robots.description import load_robot
from services.arm.exact_smdp import SMDP, expected_discount, solve
from services.arm.learning_env import JohanssonLearningEnv
from services.arm.qlearning import GAMMA, QTable, default_qtable, learn_qtable
from robots.tasks.smdp import (BAR_PATH, JOHANSSON, JOHANSSON_START, LANDMARKS, TASKS, JohanssonWorld,
                               johansson_effect, johansson_landmarks, johansson_stays_put, sample_duration)
from tests.helpers import gazelab

ROBOT = load_robot()
CARRY = "graspingBar"
EMPTY = "handEmpty"
UNTOUCHED, TOUCHED = "targetUntouched", "targetTouched"


# -- the SMDP -------------------------------------------------------------------------------

def test_the_smdp_is_sec_5_1s():
    assert TASKS["johansson"] is JOHANSSON
    assert JOHANSSON.n_states == 10 * 2 * 2 and JOHANSSON.n_actions == 11
    assert [v for v, _ in JOHANSSON.variables] == ["armPosition", "handStatus", "targetStatus"]
    for a in JOHANSSON.actions:
        if a.startswith("moveTo"):
            assert JOHANSSON.duration_params(ROBOT, a) == ROBOT.actions["moveToObject"] == (2.65, 0.56)
    assert JOHANSSON.duration_params(ROBOT, "graspBar") == ROBOT.actions["graspObject"]
    assert JOHANSSON.duration_params(ROBOT, "releaseBar") == ROBOT.actions["releaseObject"]
    k = sample_duration(JOHANSSON, ROBOT, "moveToPos3", np.random.default_rng(0), size=4000)
    assert abs(k.mean() - 2.65) < 0.05 and abs(k.std() - 0.56) < 0.05
    for i in range(JOHANSSON.n_states):
        assert JOHANSSON.index(JOHANSSON.state(i)) == i


@pytest.mark.parametrize("world, action, after, event", [
    (("onTable", EMPTY, UNTOUCHED), "moveToBar", ("onBar", EMPTY, UNTOUCHED), None),
    (("onTable", EMPTY, UNTOUCHED), "moveToTarget", ("onTarget", EMPTY, UNTOUCHED), None),   # no bar, no touch
    (("onTable", EMPTY, UNTOUCHED), "graspBar", ("onTable", EMPTY, UNTOUCHED), None),        # only at onBar
    (("onBar", EMPTY, UNTOUCHED), "graspBar", ("onBar", CARRY, UNTOUCHED), "grasped"),
    (("onBar", CARRY, UNTOUCHED), "moveToPos1", ("onPos1", CARRY, UNTOUCHED), "lifted"),
    (("onBar", CARRY, UNTOUCHED), "moveToTarget", ("onBar", CARRY, UNTOUCHED), "blocked"),  # through the obstacle
    (("onBar", CARRY, UNTOUCHED), "moveToPos4", ("onBar", CARRY, UNTOUCHED), "blocked"),
    (("onPos1", CARRY, UNTOUCHED), "moveToPos3", ("onPos1", CARRY, UNTOUCHED), "blocked"),  # skips a via-point
    (("onPos2", CARRY, UNTOUCHED), "moveToPos1", ("onPos1", CARRY, UNTOUCHED), None),       # back along the path
    (("onPos3", CARRY, UNTOUCHED), "moveToTarget", ("onTarget", CARRY, TOUCHED), "touched"),
    (("onPos4", CARRY, UNTOUCHED), "moveToTarget", ("onTarget", CARRY, TOUCHED), "touched"),
    (("onTarget", CARRY, TOUCHED), "moveToPos4", ("onPos4", CARRY, TOUCHED), None),
    (("onTarget", CARRY, TOUCHED), "moveToBar", ("onTarget", CARRY, TOUCHED), "blocked"),
    (("onPos5", CARRY, TOUCHED), "moveToBar", ("onPos5", CARRY, TOUCHED), "blocked"),
    (("onPos6", CARRY, TOUCHED), "moveToBar", ("onSupport", CARRY, TOUCHED), None),         # the bar back home
    (("onSupport", CARRY, TOUCHED), "releaseBar", ("onSupport", EMPTY, TOUCHED), "replaced"),
    (("onSupport", CARRY, UNTOUCHED), "releaseBar", ("onSupport", EMPTY, UNTOUCHED), "released"),
    (("onPos2", CARRY, TOUCHED), "releaseBar", ("onPos2", EMPTY, TOUCHED), "dropped"),
    (("onBar", CARRY, UNTOUCHED), "releaseBar", ("onBar", EMPTY, UNTOUCHED), "released"),
    (("onPos5", EMPTY, TOUCHED), "moveToBar", ("onBar", EMPTY, TOUCHED), None),             # the empty hand is free
    (("onPos5", EMPTY, TOUCHED), "releaseBar", ("onPos5", EMPTY, TOUCHED), None),
    (("onPos5", CARRY, TOUCHED), "noAction", ("onPos5", CARRY, TOUCHED), None),
])
def test_johansson_transition_semantics(world, action, after, event):
    new, ev = johansson_effect(JohanssonWorld(*world), action)
    assert new.discrete() == after and ev == event


def test_unknown_action_is_refused():
    with pytest.raises(ValueError, match="unknown action"):
        johansson_effect(JohanssonWorld(*JOHANSSON_START), "moveToObject")


def test_what_changes_nothing_takes_noaction_time():
    env, rng = JohanssonLearningEnv(ROBOT), np.random.default_rng(0)
    env.reset(rng)
    noaction = ROBOT.actions["noAction"][0]
    assert env.step(JOHANSSON.action_index("graspBar"), rng).duration == noaction       # not at the bar
    assert env.step(JOHANSSON.action_index("moveToBar"), rng).duration > 0.2
    env.step(JOHANSSON.action_index("graspBar"), rng)
    st = env.step(JOHANSSON.action_index("moveToTarget"), rng)                          # blocked
    assert st.event == "blocked" and st.duration == noaction and st.reward == -1.0
    assert johansson_stays_put(JohanssonWorld("onBar", CARRY, UNTOUCHED), "moveToTarget")
    assert not johansson_stays_put(JohanssonWorld("onBar", CARRY, UNTOUCHED), "moveToPos1")


def test_only_the_replace_with_the_target_touched_ends_the_episode():
    env, rng = JohanssonLearningEnv(ROBOT), np.random.default_rng(0)
    env.reset(rng)
    env.world = JohanssonWorld("onSupport", CARRY, UNTOUCHED)
    st = env.step(JOHANSSON.action_index("releaseBar"), rng)
    assert not st.done and st.reward == -1.0
    env.world = JohanssonWorld("onSupport", CARRY, TOUCHED)
    st = env.step(JOHANSSON.action_index("releaseBar"), rng)
    assert st.done and st.reward == 0.0 and st.event == "replaced"


# -- learning -------------------------------------------------------------------------------

def exact_q() -> np.ndarray:
    """Q* of the Johansson SMDP: its transitions are deterministic (johansson_effect), the
    durations Gaussian; E[gamma^k] in closed form, solved by policy iteration."""
    n_s, n_a = JOHANSSON.n_states, JOHANSSON.n_actions
    P, R, D = np.zeros((n_s, n_a, n_s)), np.zeros((n_s, n_a)), np.zeros((n_s, n_a))
    for s in range(n_s):
        w = JohanssonWorld(*JOHANSSON.state(s))
        for j, a in enumerate(JOHANSSON.actions):
            new, event = johansson_effect(w, a)
            mean, sd = JOHANSSON.duration_params(ROBOT, a)
            if johansson_stays_put(w, a) or a == "noAction":
                D[s, j] = GAMMA ** ROBOT.actions["noAction"][0]
            else:
                D[s, j] = expected_discount(mean, sd, ROBOT.min_duration, GAMMA)
            if event == "replaced":
                R[s, j] = 0.0                      # terminal: no mass on any s'
            else:
                R[s, j] = -1.0
                P[s, j, JOHANSSON.index(new.discrete())] = 1.0
    return solve(SMDP(P, R, D))


PATH = ["moveToBar", "graspBar", "moveToPos1", "moveToPos2", "moveToPos3", "moveToTarget",
        "moveToPos4", "moveToPos5", "moveToPos6", "moveToBar", "releaseBar"]


def rollout(qt: QTable, seed: int = 0, n_steps: int = 40) -> tuple[list[str], list[str | None], list[tuple]]:
    """The greedy policy from the start state, fully observable: actions, events, states visited."""
    env, rng = JohanssonLearningEnv(ROBOT), np.random.default_rng(seed)
    s = env.reset(rng)
    assert tuple(JOHANSSON.state(s)) == JOHANSSON_START
    actions, events, states = [], [], [tuple(JOHANSSON.state(s))]
    for _ in range(n_steps):
        a = qt.best_action(s)
        st = env.step(JOHANSSON.action_index(a), rng)
        actions.append(a)
        events.append(st.event)
        s = st.state
        states.append(tuple(JOHANSSON.state(s)))
        if st.done:
            break
    return actions, events, states


@pytest.fixture(scope="module")
def learnt() -> QTable:
    # a shorter paper phase (2000 episodes) than the shipped table's 20 000 keeps this ~1.5 s
    return learn_qtable(ROBOT, episodes=2000, seed=1, task="johansson")


@pytest.mark.parametrize("which", ["shipped", "learnt"])
def test_learnt_policy_reaches_lifts_avoids_touches_and_replaces(which, learnt):
    qt = default_qtable("johansson") if which == "shipped" else learnt
    actions, events, states = rollout(qt)
    # reaches the bar, grasps, lifts off the support, goes round the obstacle by the via-points,
    # touches the target with the bar's tip, comes back round and replaces the bar
    assert events[-1] == "replaced"
    assert events.index("grasped") < events.index("lifted") < events.index("touched") < len(events) - 1
    assert "blocked" not in events and "dropped" not in events
    carried = [s[0] for s in states if s[1] == CARRY]
    assert carried == [p for p in BAR_PATH]           # every via-point, in order, never through the obstacle
    assert actions == PATH


def test_learning_converges_to_the_exact_values(learnt):
    q_star = exact_q()
    _, _, states = rollout(learnt)
    rows = [JOHANSSON.index(s) for s in states[:-1]]
    for i in rows:
        assert learnt.best_action(i) == JOHANSSON.actions[int(np.argmax(q_star[i]))]
    # measured, 2000 + decaying episodes, seeds 0-5: |V - V*| <= 0.008, |Q - Q*| <= 0.18 (the
    # second-best actions, tried only by exploration)
    assert np.abs(learnt.q[rows].max(axis=1) - q_star[rows].max(axis=1)).max() < 0.02
    assert np.abs(learnt.q[rows] - q_star[rows]).max() < 0.25
    # the start state's gap (best against second best) is small: the reason the decaying phase is needed
    gap = np.diff(np.sort(q_star[JOHANSSON.index(JOHANSSON_START)])[-2:])[0]
    assert 0.0 < gap < 0.1


def test_shipped_table_provenance():
    qt = default_qtable("johansson")
    assert qt.task == "johansson" and qt.meta["policy_stable"] and qt.meta["gamma"] == 0.9
    assert qt.meta["alpha"] == 0.2 and qt.meta["durations"]["moveToPos1"] == [2.65, 0.56]
    np.testing.assert_array_equal(default_qtable("johansson", "single-bar").q, qt.q)


# -- landmarks ------------------------------------------------------------------------------

def test_every_action_depends_on_the_landmark_it_is_directed_at():
    start = JOHANSSON_START
    assert johansson_landmarks(start, "moveToBar") == ("grasp_site",)
    assert johansson_landmarks(("onBar", EMPTY, UNTOUCHED), "graspBar") == ("grasp_site",)
    assert johansson_landmarks(("onBar", CARRY, UNTOUCHED), "moveToPos1") == ("bar_tip",)
    assert johansson_landmarks(("onPos1", CARRY, UNTOUCHED), "moveToPos2") == ("obstacle",)
    assert johansson_landmarks(("onPos3", CARRY, UNTOUCHED), "moveToTarget") == ("target", "bar_tip")
    assert johansson_landmarks(start, "moveToTarget") == ("target",)
    assert johansson_landmarks(("onPos6", CARRY, TOUCHED), "moveToBar") == ("support",)
    assert johansson_landmarks(("onSupport", CARRY, TOUCHED), "releaseBar") == ("support",)
    assert johansson_landmarks(start, "noAction") == ()
    for s in JOHANSSON.states():
        for a in JOHANSSON.actions:
            assert set(johansson_landmarks(s, a)) <= set(LANDMARKS)


def test_a_gaze_that_looks_where_each_action_goes_gives_the_human_order(learnt):
    """The mapping's consequence: fixating each action's landmark before it (Johansson et al. 2001:
    gaze leads the hand to the landmarks) along the learnt path gives "gbotos", distance 0."""
    actions, _, states = rollout(learnt)
    letters = "".join(LANDMARKS[johansson_landmarks(s, a)[0]] for s, a in zip(states, actions))
    assert letters == "ggbootoooss"
    assert merge_repeats(letters) == HUMAN_SEQUENCE


# -- measures -------------------------------------------------------------------------------

@pytest.mark.parametrize("a, b, d", [
    ("gbotos", "gbotos", 0), ("gotos", "gbotos", 1), ("", "gbotos", 6), ("sotobg", "gbotos", 4),
    ("gbtos", "gbotos", 1), ("gbxtos", "gbotos", 1), ("ggbotos", "gbotos", 1), ("tsgbo", "gbotos", 5),
])
def test_levenshtein_on_known_pairs(a, b, d):
    assert levenshtein(a, b) == d == levenshtein(b, a)


def fix(seq, t, lm):
    return {"seq": seq, "t": t, "source": "gaze", "kind": "fixation", "data": {"landmark": lm, "seen": []}}


def test_sequence_letters_from_fixation_records():
    ids = ["grasp_site", "grasp_site", "bar_tip", None, "obstacle", "target", "target", "obstacle", "support"]
    events = [fix(i, 2.65 * i, lm) for i, lm in enumerate(ids)]
    events.append({"seq": 99, "t": 30.0, "source": "right", "kind": "action", "data": {"action": "noAction"}})
    events.insert(0, events.pop(4))                        # out of order on arrival: seq decides
    seq = fixation_sequence(events)
    assert seq.raw == "ggbottos" and seq.merged == "gbotos"
    assert seq.distance == 0 and seq.raw_distance == 2
    assert merge_repeats("") == "" and merge_repeats("ooo") == "o"
    assert fixation_sequence([fix(0, 0.0, "container-left")]).raw == ""


def arm(seq, t, kind, **data):
    return {"seq": seq, "t": t, "source": "right", "kind": kind, "data": data}


def event_log() -> list[dict]:
    """A constructed trial: the first grasp fails, one move is refused, then the task as in PATH."""
    ev, t, n = [], 1.0, 0
    state = {"armPosition": "onTable", "handStatus": EMPTY, "targetStatus": UNTOUCHED}

    def act(action, dt, outcome="success", pos=None, hand=None):
        nonlocal t, n
        ev.append(arm(n, t, "action", action=action, duration=dt, state=dict(state)))
        t += dt
        pos = pos or state["armPosition"]
        hand = hand or state["handStatus"]
        ev.append(arm(n + 1, t, "outcome", action=action, outcome=outcome, arm_position=pos, hand_status=hand))
        n += 2
        if outcome == "success":
            state.update(armPosition=pos, handStatus=hand)
        t += 0.5
    ev.append(fix(-1, 0.5, "grasp_site"))
    act("moveToBar", 2.6, pos="onBar")
    act("graspBar", 2.9, outcome="failure")                 # t = 4.1 .. 7.0
    act("graspBar", 2.8, hand=CARRY)                        # contact at 10.3
    act("moveToTarget", 0.01, outcome="failure")            # refused: the bar would hit the obstacle
    for p in ("onPos1", "onPos2", "onPos3"):                # lift-off at the end of the first
        act("moveTo" + p[2:], 2.5, pos=p)
    act("moveToTarget", 2.5, pos="onTarget")
    for p in ("onPos4", "onPos5", "onPos6"):
        act("moveTo" + p[2:], 2.5, pos=p)
    act("moveToBar", 2.5, pos="onSupport")
    act("releaseBar", 1.0, hand=EMPTY)
    return ev


def test_phase_boundaries_from_a_constructed_event_log():
    ev = event_log()
    out = {e["t"]: e for e in ev if e["kind"] == "outcome"}
    grasp = next(e["t"] for e in ev if e["kind"] == "outcome" and e["data"]["action"] == "graspBar"
                 and e["data"]["outcome"] == "success")
    lift = next(e["t"] for e in ev if e["kind"] == "outcome" and e["data"]["arm_position"] == "onPos1")
    touch = next(e["t"] for e in ev if e["kind"] == "outcome" and e["data"]["arm_position"] == "onTarget")
    release = max(out)
    ph = action_phases(ev, end=60.0)
    assert list(ph) == list(PHASES)
    assert ph["reach"] == (1.0, grasp) and grasp == pytest.approx(1.0 + 2.6 + 0.5 + 2.9 + 0.5 + 2.8)
    assert ph["load & lift"] == (grasp, lift) and lift == pytest.approx(grasp + 0.5 + 0.01 + 0.5 + 2.5)
    assert ph["target switch"] == (lift, touch) and touch == pytest.approx(lift + 3 * 3.0)
    assert ph["replace & unload"] == (touch, release) and release == pytest.approx(touch + 4 * 3.0 + 1.5)
    assert ph["reset"] == (release, 60.0)
    assert action_phases(ev)["reset"] == (release, release)        # no end given: the log's last record
    m = trial_measures(ev + [fix(500, 40.0, "support")], end=60.0)
    assert m["task_duration_s"] == release and m["fixations"] == 2 and m["sequence"] == "gs"
    assert m["levenshtein"] == 4 and m["phases"]["reset"] == [release, 60.0]
    json.dumps(m)


def test_phases_not_reached_are_none():
    ev = event_log()
    touch_i = next(i for i, e in enumerate(ev) if e["kind"] == "outcome" and e["data"]["arm_position"] == "onTarget")
    ph = action_phases(ev[:touch_i])                        # the trial ended before the touch
    assert ph["reach"] is not None and ph["load & lift"] is not None
    assert ph["target switch"] is None and ph["replace & unload"] is None and ph["reset"] is None
    assert all(v is None for v in action_phases([]).values())
    other = [dict(e, source="left") for e in ev]            # another arm's records are not the task arm's
    assert all(v is None for v in action_phases(other).values())


# -- the CLI ----------------------------------------------------------------------------------

@pytest.mark.slow     # among the longest of the suite: in `make test-slow` (docs/architecture.md, 'Tests')
def test_learn_qtable_for_johansson_and_a_bogus_task(tmp_path):
    q = tmp_path / "qj.json"
    p = gazelab("learn", "qtable", "--task", "johansson", "--episodes", "300", "--out", str(q))
    assert p.returncode == 0, p.stderr
    assert "40 states x 11 actions" in p.stdout
    back = QTable.load(q)
    assert back.task == "johansson" and back.meta["episodes"] == 300 and back.meta["env_rule"] == "single-bar"
    p = gazelab("learn", "qtable", "--task", "bogus")
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1 and "johansson" in p.stderr


def test_after_a_missed_move_the_arm_judges_the_grasp_where_its_hand_is_again():
    """A missed move is aborted and the hand returns to where it started (docs/choices.md "moving
    to a landmark"), so the arm's aim for the grasp must be the one it had before the move (issue
    12: it kept the missed move's aim, 15 cm away, and could not grasp the bar it was on)."""
    from protocol.config import TrialConfig
    from services.arm.johansson_service import JohanssonArmService
    from services.runtime.bus import LocalBus
    arm = JohanssonArmService("t-test", TrialConfig(task="johansson"), LocalBus(), side="right")
    rng = np.random.default_rng(0)
    g, o = np.array([0.42, -0.23]), np.array([0.42, -0.08])
    sharp = {"grasp_site": g + rng.normal(0, 0.002, (300, 2)), "obstacle": o + rng.normal(0, 0.002, (300, 2)),
             "target": np.array([0.42, 0.06]) + rng.normal(0, 0.002, (300, 2))}
    beliefs = [{"id": k, "particles": v} for k, v in sharp.items()]
    arm.world = JohanssonWorld("onTable", EMPTY, UNTOUCHED)
    arm.decide(0, {"landmarks": beliefs})                      # moveToBar, aimed at the grasp site
    assert arm.at == "grasp_site" and np.allclose(arm.hand_xy, g, atol=0.001)
    arm.record({"action": "moveToBar", "outcome": "success", "arm_position": "onBar",
                "hand_status": EMPTY, "target_status": UNTOUCHED})
    aim = arm.hand_xy.copy()
    wide = [{"id": k, "particles": v if k != "grasp_site" else g + rng.normal(0, 0.02, (300, 2))}
            for k, v in sharp.items()]
    sent = []
    arm.send = lambda key, typ, **m: sent.append(m)
    arm.decide(1, {"landmarks": wide})                         # the grasp looks unlikely: a move away
    away = sent[-1]["action"]
    assert away.startswith("moveTo") and away != "moveToBar" and arm.at != "grasp_site"
    arm.record({"action": away, "outcome": "failure", "arm_position": "onBar",          # ... missed
                "hand_status": EMPTY, "target_status": UNTOUCHED})
    assert arm.at == "grasp_site" and np.array_equal(arm.hand_xy, aim)
    arm.decide(2, {"landmarks": beliefs})
    assert sent[-1]["action"] == "graspBar" and sent[-1]["p_success"] > 0.95


def test_each_move_depends_on_the_landmark_the_world_places_its_goal_from():
    """The arm aims a move at the belief mean of its landmark (`johansson_landmarks`) and the world
    adds the via-point's offset from its landmark (robots/tasks/johansson.toml [moves]) and judges
    the move against that landmark's true position: the two must be the same landmark (issue 12:
    the empty hand's moveToPos1 was aimed at the obstacle and judged against the bar's tip)."""
    from robots.tasks import johansson_layout
    moves = johansson_layout().moves
    for s in JOHANSSON.states():
        w = JohanssonWorld(*s)
        for a in JOHANSSON.actions:
            new, event = johansson_effect(w, a)
            if a.startswith("moveTo") and event != "blocked" and new.armPosition != w.armPosition:
                assert johansson_landmarks(s, a)[0] == moves[new.armPosition][0], (s, a)
