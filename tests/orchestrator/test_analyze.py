"""gazelab analyze's mechanism figures on a hand-made event log whose answers are counted by hand."""
import pytest

from orchestrator.report.analyze import by_strategy, figures, format_table, pool, trial_counts


def _ev(seq, t, source, kind, **data):
    return {"seq": seq, "t": t, "source": source, "kind": kind, "data": data}


def _placed(seq, t, landmark):
    return _ev(seq, t, "world", "placed", landmark=landmark, container="container-left") | {
        "data": {"t": t, "kind": "placed", "landmark": landmark, "container": "container-left"}}


def _act(seq, t, arm, action, landmark, duration, p=None, position="onTable"):
    d = {"action": action, "landmark": landmark, "target": None, "duration": duration,
         "state": {"armPosition": position, "handStatus": "empty", "tableStatus": "objectsOnTable"}}
    if p is not None:
        d["p_success"] = p
    return {"seq": seq, "t": t, "source": arm, "kind": "action", "data": d}


def _out(seq, t, arm, action, outcome, landmark=None):
    return _ev(seq, t, arm, "outcome", action=action, outcome=outcome, arm_position="onTable",
               hand_status="empty", offset_m=None, landmark=landmark)


def hand_made_trial(with_p=True, with_decisions=True):
    p = (lambda v: v) if with_p else (lambda v: None)
    ev = [
        _ev(0, 0.0, "trial", "start", config={"forget_after_s": 1.5}),
        _ev(1, 0.0, "gaze", "fixation", landmark=None, target=[0, 0, 0], seen=["obj-1", "obj-2"]),
        _act(2, 0.0, "left", "moveToObject", "obj-1", 2.0, p(0.8)),        # reach, fresh (age 0)
        _act(3, 0.0, "right", "moveToObject", "obj-2", 3.0, p(0.6)),       # reach, fresh
        _out(4, 2.0, "left", "moveToObject", "success", "obj-1"),
        _act(5, 2.0, "left", "graspObject", "obj-1", 1.0, p(0.4)),         # grasp, stale (age 2.0)
        _ev(6, 2.65, "gaze", "fixation", landmark="obj-2", target=[0, 0, 0], seen=["obj-2"]),
        _out(7, 3.0, "left", "graspObject", "success", "obj-1"),
        _out(8, 3.0, "right", "moveToObject", "failure", "obj-2"),
        _act(9, 3.0, "left", "moveToContainer", "container-left", 2.0),
        _act(10, 3.0, "right", "moveToObject", "obj-2", 2.0, p(0.7)),      # reach, fresh (age 0.35)
        _ev(11, 4.0, "gaze", "fixation", landmark="obj-2", target=[0, 0, 0], seen=["obj-2"]),       # repeat
        _out(12, 5.0, "left", "moveToContainer", "success", "container-left"),
        _out(13, 5.0, "right", "moveToObject", "success", "obj-2"),
        _act(14, 5.0, "left", "releaseObject", None, 1.0, position="onContainer"),
        _act(15, 5.0, "right", "graspObject", "obj-2", 1.0, p(0.2)),       # grasp, fresh (age 1.0)
        _ev(16, 5.3, "gaze", "fixation", landmark="obj-2", target=[0, 0, 0], seen=["obj-2"]),       # repeat
        _placed(17, 5.5, "obj-1"),
        _out(18, 6.0, "left", "releaseObject", "success"),
        _out(19, 6.0, "right", "graspObject", "failure", "obj-2"),
        _act(20, 6.0, "right", "moveToObject", "obj-3", 10.0),             # reach, never seen; cut off at 10 s
        _ev(21, 7.95, "gaze", "fixation", landmark="container-left", target=[0, 0, 0], seen=[]),
        _ev(24, 10.0, "trial", "end", sim_time_s=10.0),
    ]
    if with_decisions:
        ev += [_ev(22, 8.0, "gaze", "decision", arms={}, allocated="left", landmark="obj-2", search=False),
               _ev(23, 8.1, "gaze", "decision", arms={}, allocated=None, landmark=None, search=True)]
    return ev


def test_hand_made_trial_gives_the_hand_counted_figures():
    f = figures(trial_counts(hand_made_trial()))
    assert f["trials"] == 1
    assert f["reach_fresh"] == pytest.approx(3 / 4)
    assert f["grasp_fresh"] == pytest.approx(1 / 2)
    assert f["p_success_fresh"] == pytest.approx((0.8 + 0.6 + 0.7 + 0.2) / 4)
    assert f["p_success_stale"] == pytest.approx(0.4)
    assert f["reach_success"] == pytest.approx(2 / 3)       # the cut-off reach has no outcome
    assert f["grasp_success"] == pytest.approx(1 / 2)
    assert f["place_success"] == pytest.approx(1.0)
    assert f["arm_idle"] == pytest.approx(1 - (6 + 10) / 20)
    assert f["fix_container"] == pytest.approx(1 / 5)
    assert f["fix_repeat"] == pytest.approx(2 / 4)
    assert f["alloc_left"] == pytest.approx(0.5) and f["alloc_none"] == pytest.approx(0.5)
    assert f["alloc_right"] == 0 and f["search"] == pytest.approx(0.5)


def test_forgetting_interval_comes_from_the_config():
    c = trial_counts(hand_made_trial(), forget_after_s=2.5)     # the stale grasp (age 2.0) becomes fresh
    assert figures(c)["grasp_fresh"] == 1.0
    ev = hand_made_trial()
    ev[0]["data"]["config"]["forget_after_s"] = 0.5             # ages 0.35 fresh, 1.0 not
    f = figures(trial_counts(ev))
    assert f["reach_fresh"] == pytest.approx(3 / 4) and f["grasp_fresh"] == 0.0


def test_a_release_whose_object_is_not_placed_fails_the_place():
    ev = [e for e in hand_made_trial() if e["kind"] != "placed"]
    assert figures(trial_counts(ev))["place_success"] == 0.0


def test_absent_records_leave_their_figures_out():
    f = figures(trial_counts(hand_made_trial(with_p=False, with_decisions=False)))
    assert "p_success_fresh" not in f and "alloc_left" not in f and "search" not in f
    rows = format_table({"rug": f})
    assert not any("P(success)" in r[0] or "allocated" in r[0] for r in rows)


def test_trials_pool_by_counts_per_strategy():
    a = hand_made_trial()
    b = [e for e in hand_made_trial() if not (e["kind"] == "fixation" and e["data"]["landmark"] == "container-left")]
    figs = by_strategy([("rug", a, None), ("rug", b, None), ("unc", a, None)])
    assert list(figs) == ["rug", "unc"] and figs["rug"]["trials"] == 2
    assert figs["rug"]["fix_container"] == pytest.approx(1 / 9)        # 1 of 5 + 4 fixations
    assert figs["rug"]["reach_fresh"] == pytest.approx(6 / 8)
    assert figures(pool([trial_counts(a)] * 3))["arm_idle"] == pytest.approx(0.2)


def test_decisions_over_an_object_and_targets_just_fixated():
    ev = [
        _ev(0, 0.0, "trial", "start", config={"forget_after_s": 1.5}),
        _ev(1, 0.0, "gaze", "fixation", landmark="obj-1", target=[0, 0, 0], seen=["obj-1"]),
        _act(2, 0.0, "left", "moveToObject", "obj-1", 2.0),                          # target just fixated
        _ev(3, 2.65, "gaze", "fixation", landmark="obj-2", target=[0, 0, 0], seen=["obj-1", "obj-2"]),
        _act(4, 2.65, "left", "moveToContainer", "container-left", 3.0, position="onObject"),   # over it, no grasp
        _ev(5, 5.3, "gaze", "fixation", landmark="obj-1", target=[0, 0, 0], seen=["obj-1"]),
        _act(6, 5.65, "left", "graspObject", "obj-1", 1.0, position="onObject"),     # over it, grasps, just fixated
        _act(7, 6.0, "right", "moveToObject", "obj-3", 2.0),                         # not the fixated one
    ]
    f = figures(trial_counts(ev))
    assert f["on_object_grasp"] == pytest.approx(1 / 2)
    assert f["reach_fixated"] == pytest.approx(1 / 2) and f["grasp_fixated"] == pytest.approx(1.0)
