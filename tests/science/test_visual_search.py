"""Visual search (Sec. 4.3, Eq. 9): the gain, the regions, the shipped model, a trial with it on."""
import numpy as np
import pytest

from protocol.config import ConfigError, TrialConfig
from robots.description import load_robot
from services.arm.qlearning import default_qtable
from services.gaze.search import (PAPER_FOVS, VisualSearch, default_search_model, gain, least_recently_seen,
                                  search_regions, state_with_objects, with_visual_search)
from services.gaze.registry import make_strategy
from services.gaze.strategies import GazeInput
from tests.helpers import gazelab

ACTS = ("moveToObject", "moveToTable", "moveToContainer", "graspObject", "releaseObject", "noAction")
NOW = {"moveToTable", "releaseObject", "noAction", "moveToContainer"}


def test_gain_is_the_product_when_the_arm_knows_no_object():
    q_s = np.zeros(6)                                   # an empty table: every action worth 0, noAction wins
    q_new = np.array([-3.0, -3.5, -3.4, -3.2, -4.0, -4.2])
    g = gain(0.5, 0.8, q_s, q_new, ACTS, NOW, NOW | {"moveToObject"})
    assert g == pytest.approx(0.5 * 0.8 * (-3.0 - -4.2))
    assert g > 0


def test_gain_is_zero_when_the_arm_knows_an_object():
    q = np.array([-3.0, -3.5, -3.4, -3.2, -4.0, -4.2])  # s' = s: tableStatus is objectsOnTable already
    assert gain(0.9, 1.0, q, q, ACTS, NOW | {"moveToObject"}, NOW | {"moveToObject"}) == 0.0


def test_gain_of_the_shipped_table_for_an_idle_arm_is_about_one_action():
    """With the shipped Q-table: the literal max Q(s') - max Q(s) is negative (an empty table is
    worth 0), the value-of-information reading about one wasted action."""
    q = default_qtable()
    s = ("onTable", "empty", "empty")
    q_s, q_new = q.values(s), q.values(state_with_objects(s))
    assert q_new.max() - q_s.max() < 0
    assert 0.5 < gain(1.0, 1.0, q_s, q_new, q.actions, NOW, NOW | {"moveToObject"}) < 1.5


def test_region_choice_picks_the_least_recently_seen():
    assert least_recently_seen(np.array([5, 2, 9])) == 1
    assert least_recently_seen(np.array([-1, -1])) == 0          # never seen: the first listed
    assert least_recently_seen(np.array([3, -1])) == 1


def test_the_search_wrapper_remembers_which_regions_it_saw():
    robot = load_robot()
    vs = VisualSearch(make_strategy("roundrobin", np.random.default_rng(0)), robot,
                      TrialConfig(strategy="roundrobin", fov=(25.0, 20.0), visual_search="on"))
    left = search_regions(robot)["left"]
    vs.fixated(tuple(left[1]))                    # look at the far left region
    assert vs.last_seen["left"][1] == vs.fixations - 1
    assert least_recently_seen(vs.last_seen["left"]) == 0
    # with no arm command yet both arms plan as outsideTable/empty/empty: each may search
    cands = vs.candidates(GazeInput({}, {}, {}))
    left_obj = [c for c in cands if c.arm == "left" and c.looks_for == "object"]
    assert left_obj and np.allclose(left_obj[0].target, left[0])


def test_shipped_model_loads_with_probabilities_in_range():
    m = default_search_model()
    assert m.p_new.shape[0] == len(PAPER_FOVS)
    assert np.all((m.p_new >= 0) & (m.p_new <= 1))
    for side in ("left", "right"):
        p = m.p_see[side]
        assert np.all((p >= 0) & (p <= 1))
        best = p.max(axis=1)                       # per FoV, the best region: falls as the FoV narrows
        assert np.all(np.diff(best) <= 1e-9) and best[-1] < best[0]
    # an arm that knows no object is likelier to miss one when the FoV is narrow
    assert m.prob_new((25, 20), 0) > m.prob_new((60, 40), 0)
    assert m.fov_index((26, 21)) == m.fov_index((25, 20))


def test_visual_search_is_validated_and_off_by_default():
    assert TrialConfig().visual_search == "off"
    with pytest.raises(ConfigError, match="visual-search"):
        TrialConfig(visual_search="maybe")
    rr = make_strategy("roundrobin", np.random.default_rng(0))
    assert with_visual_search(rr, load_robot(), TrialConfig()) is rr


@pytest.fixture(scope="module")
def narrow_runs():
    from orchestrator.run.trial import run_local
    cfg = dict(strategy="rug", fov=(25.0, 20.0), seed=1, duration_s=120)
    return {vs: run_local(TrialConfig(visual_search=vs, **cfg)) for vs in ("off", "on")}


def test_a_trial_with_visual_search_logs_search_fixations_when_an_arm_knows_no_object(narrow_runs):
    on, off = narrow_runs["on"], narrow_runs["off"]
    assert on.summary["status"] == off.summary["status"] == "completed"
    fix = [e for e in on.events if e["kind"] == "fixation"]
    searches = [e for e in fix if e["data"].get("search")]
    assert searches and all(e["data"]["landmark"] is None for e in searches)
    assert not any(e["data"].get("search") for e in off.events if e["kind"] == "fixation")
    # at 25x20 the first fixation (the table centre) shows neither arm's side: the first search
    # finds what the home fixation could not
    seen_on = {i for e in fix for i in e["data"]["seen"]}
    seen_off = {i for e in off.events if e["kind"] == "fixation" for i in e["data"]["seen"]}
    assert seen_on - seen_off


def test_gaze_command_may_say_it_is_a_search():
    from protocol.messages import InvalidMessage, make
    from protocol.codec import validate
    base = dict(seq=3, target=[0.4, 0.2, 0.02], landmark=None, strategy="rug")
    validate(make("gaze_command", **base), "gaze_command")                    # absent: not a search
    validate(make("gaze_command", search=True, **base), "gaze_command")
    with pytest.raises(InvalidMessage, match="search"):
        validate(make("gaze_command", search="yes", **base), "gaze_command")


def test_cli_rejects_a_bad_visual_search_and_learns_a_small_model(tmp_path):
    import json
    p = gazelab("trial", "--visual-search", "maybe", timeout=120)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1
    from orchestrator.run.search_trials import learn_search_in_sim
    from services.gaze.search import SearchModel
    m = learn_search_in_sim(load_robot(), seed=3, trials=1, duration_s=30, fovs=[(60, 40), (25, 20)])
    m.save(tmp_path / "s.json")
    back = SearchModel.load(tmp_path / "s.json")
    assert back.meta["seed"] == 3 and np.allclose(back.p_new, m.p_new)
    assert sum(json.loads((tmp_path / "s.json").read_text())["meta"]["p_new"]["samples"][0]) > 0
