"""The numbers the paper leaves open (issue 17, item 4): the camera's noise in the robot description,
the forgetting clock and the discount unit as switches, the robustness sweep and its map."""
from __future__ import annotations

import copy
import json

import numpy as np
import pandas as pd
import pytest

from protocol.config import ConfigError, TrialConfig
from robots import description as d


def _received(monkeypatch, name: str, **perception):
    """gazebot with other [perception] values, received by content under `name`."""
    raw = copy.deepcopy(d.robot_named().raw)
    raw["perception"].update(perception)
    monkeypatch.setattr(d, "_RECEIVED", dict(d._RECEIVED))
    return d.receive_description({"name": name, "description": raw, "sha256": d.description_sha256(raw)})


# -- the camera's noise: a robot-description parameter -------------------------------------------
def test_gazebot_has_its_calibrated_noise_and_the_variants_extend_it():
    g, s, c = d.robot_named(), d.robot_named("gazebot-sharp"), d.robot_named("gazebot-coarse")
    # docs/choices.md, "The camera's noise, calibrated": 0.6 x the first choice (0.2, 0.15), kept as gazebot-coarse
    assert (g.perception.odometry_sd_deg, g.perception.acuity_sd_deg, g.perception.acuity_knee_deg) == (0.12, 0.09, 10.0)
    assert (c.perception.odometry_sd_deg, c.perception.acuity_sd_deg) == (0.2, 0.15) and c.sha256 != g.sha256
    assert (s.perception.odometry_sd_deg, s.perception.acuity_sd_deg) == pytest.approx((0.08, 0.06))
    assert s.perception.acuity_knee_deg == 10.0 and s.camera == g.camera and s.actions == g.actions
    assert "extends" not in s.raw and s.raw["table"] == g.raw["table"] and s.sha256 != g.sha256
    assert d.description_sha256(s.raw) == s.sha256          # the merged content is what travels


def test_a_description_without_perception_is_refused():
    raw = copy.deepcopy(d.robot_named().raw)
    del raw["perception"]
    with pytest.raises(d.DescriptionError, match=r"\[perception\]"):
        d.parse_robot(raw)
    raw = copy.deepcopy(d.robot_named().raw)
    raw["perception"]["acuity_sd_deg"] = -1
    with pytest.raises(d.DescriptionError, match="perception.acuity_sd_deg"):
        d.parse_robot(raw)


def test_the_descriptions_noise_reaches_the_triangulation(monkeypatch):
    from orchestrator.run.services import build
    from services.perception.triangulation import PerceptionParams, perceive
    from services.runtime.bus import LocalBus

    exact = _received(monkeypatch, "gazebot-exact", odometry_sd_deg=0.0, acuity_sd_deg=0.0)
    svc = build("perception", "t1", TrialConfig(robot="gazebot-exact", strategy="random", noise=2.0), LocalBus())
    assert (svc.params.odometry_sd_deg, svc.params.acuity_sd_deg, svc.params.noise_factor) == (0.0, 0.0, 2.0)
    shipped = build("perception", "t2", TrialConfig(strategy="random"), LocalBus()).params
    assert (shipped.odometry_sd_deg, shipped.acuity_sd_deg) == (0.12, 0.09)
    # a landmark 15 cm aside of the fixation: exact with the noiseless camera, not with gazebot's
    from robots.camera import look_at, project
    head = np.array(exact.head.position)
    fix, obj = np.array([0.45, 0.0, 0.02]), np.array([[0.45, 0.15, 0.02]])
    pan, tilt = (float(a[0]) for a in look_at(head, fix[None]))
    uv, _ = project(head, np.array([pan]), np.array([tilt]), obj[None], 640, 480, exact.camera.fov)
    det = [("o1", "object", float(uv[0, 0, 0]), float(uv[0, 0, 1]))]
    err = lambda robot, seed: np.abs(perceive(robot, PerceptionParams.of(robot), pan, tilt, fix, det, {},
                                              np.random.default_rng(seed))[0].omega - obj[0, :2]).max()
    assert max(err(exact, s) for s in range(5)) < 1e-9
    assert min(err(d.robot_named(), s) for s in range(5)) > 1e-5


def test_the_om_is_learnt_through_the_descriptions_noise(monkeypatch):
    from services.perception.learn import learn_om
    wide = _received(monkeypatch, "gazebot-blurred", acuity_sd_deg=0.18, odometry_sd_deg=0.24)
    a, b = learn_om(d.robot_named(), samples_per_point=3), learn_om(wide, samples_per_point=3)
    assert a.meta["params"]["acuity_sd_deg"] == 0.09 and b.meta["params"]["acuity_sd_deg"] == 0.18
    ratio = np.sqrt(np.median(b.cov[:, 0, 0] / a.cov[:, 0, 0]))
    assert 1.7 < ratio < 2.3                                  # twice the noise, twice the sd


@pytest.mark.slow     # among the longest of the suite: in `make test-slow` (docs/architecture.md, 'Tests')
def test_a_variant_reads_its_models_from_the_cache_by_hash(monkeypatch, tmp_path):
    from orchestrator.run.robustness import learn_missing_models
    from services import models as m

    monkeypatch.setattr(m, "CACHE", tmp_path)
    cfg = TrialConfig(robot="gazebot-sharp", strategy="rug", duration_s=20)
    sharp = d.robot_named("gazebot-sharp")
    with pytest.raises(d.ModelMismatch, match=r"robot 'gazebot-sharp' .*relearn it with "
                                               r"`gazelab learn qtable --task pickplace --robot gazebot-sharp`$"):
        m.check_models(cfg, sharp)            # learn --robot writes into the model cache: no --out to give
    written = learn_missing_models([cfg, TrialConfig(strategy="rug")], say=lambda _: None)
    assert sorted(p.split("/")[-1] for p in written) == ["om-v1.npz", "qtable-pickplace-v1.json"]
    assert all(sharp.sha256[:16] in p for p in written)
    m.check_models(cfg, sharp)                                # now made for it
    assert m.load_om(cfg, sharp).meta["params"]["acuity_sd_deg"] == pytest.approx(0.06)
    assert m.load_om(TrialConfig(), d.robot_named()).meta["params"]["acuity_sd_deg"] == 0.09
    # perception's noise does not enter the Q-table: relearnt for the variant it is the shipped one
    np.testing.assert_array_equal(m.load_qtable(cfg, sharp).q, m.load_qtable(TrialConfig(), d.robot_named()).q)
    assert learn_missing_models([cfg], say=lambda _: None) == []      # nothing left to learn


# -- the forgetting clock -------------------------------------------------------------------------
def _memory(clock):
    from services.memory.visual_memory import Landmark, VisualMemory
    vm = VisualMemory((0.15, 0.7), (-0.45, 0.45), 200, None, 1.0, 1.5, 0.01, np.random.default_rng(0), clock=clock)
    vm.landmarks["a"] = Landmark("a", "object", np.full((200, 2), 0.4), last_seen=0.0)
    return vm


def _spread(vm):
    return float(vm.landmarks["a"].particles.std(axis=0).max())


def test_timer_forgets_a_landmark_in_every_frame_frames_does_not():
    timer, frames = _memory("timer"), _memory("frames")
    for vm in (timer, frames):
        vm.advance(2.65, in_frame={"a"})              # the next frame holds it, 2.65 s after the last
    assert _spread(timer) > 0.005 and _spread(frames) < 1e-12


def test_the_frames_clock_starts_at_the_first_frame_that_misses_the_landmark():
    vm = _memory("frames")
    vm.advance(2.65, in_frame={"b"})                  # absent from this frame: its clock starts now
    vm.advance(4.0, in_frame=None)                    # an arm's event, 1.35 s later: not yet
    assert _spread(vm) < 1e-12 and vm.landmarks["a"].absent_since == 2.65
    vm.advance(4.2, in_frame=None)                    # 1.55 s absent: one step
    assert vm.landmarks["a"].forgotten == 1 and _spread(vm) > 0.005
    vm.advance(5.3, in_frame={"a"})                   # in a frame again: its clock stops
    assert vm.landmarks["a"].absent_since is None and vm.landmarks["a"].forgotten == 1
    timer = _memory("timer")
    timer.advance(4.2, in_frame=None)
    assert timer.landmarks["a"].forgotten == 2        # the timer counts from last seen: 4.2 s, two steps


def test_the_lookahead_imagines_no_forgetting_under_the_frames_clock():
    from services.gaze.models import RUG
    robot = d.robot_named()
    on = RUG(np.random.default_rng(0), robot=robot, config=TrialConfig(strategy="rug"))
    off = RUG(np.random.default_rng(0), robot=robot, config=TrialConfig(strategy="rug", forgetting_clock="frames"))
    assert on.forgetting and not off.forgetting


# -- the discount unit ----------------------------------------------------------------------------
def test_the_per_decision_table_is_the_exact_smdps_and_switches_earlier():
    from services.arm.exact_smdp import reference_policy
    from services.arm.qlearning import EPSILON, default_qtable
    from services.arm.qmdp import switch_point
    from robots.tasks.smdp import PICKPLACE

    robot = d.robot_named()
    per_s, per_d = default_qtable(), default_qtable("pickplace", discount_unit="decision")
    assert per_d.meta["discount_unit"] == "decision" and per_d.meta["robot_sha256"] == robot.sha256
    assert per_d.meta["filled_from"] == per_s.meta["filled_from"]
    ref_s = reference_policy(robot, EPSILON)
    ref_d = reference_policy(robot, EPSILON, discount_unit="decision")
    reach = ref_d.reachable()
    assert {s: per_d.best_action(s) for s in reach} == {s: ref_d.best_action(s) for s in reach}
    rows = [PICKPLACE.index(s) for s in reach]
    assert np.abs(per_d.q[rows] - ref_d.q[rows]).max() < 0.1
    assert np.abs(ref_d.q[rows] - ref_s.q[rows]).max() > 0.3      # the two units are different problems

    def point(q, s):
        row = q[PICKPLACE.index(s)] if isinstance(q, np.ndarray) else q.values(s)
        return switch_point(row, int(np.argmax(row)))
    for s in [("onObject", "empty", "objectsOnTable"), ("onTable", "empty", "objectsOnTable")]:
        assert point(ref_d.q, s) < point(ref_s.q, s) - 0.08
        assert point(per_d, s) == pytest.approx(point(ref_d.q, s), abs=0.02)
    assert point(per_s, ("onTable", "empty", "objectsOnTable")) > 0.95      # per second: near-certainty
    assert point(per_d, ("onTable", "empty", "objectsOnTable")) < 0.75


def test_switch_point_by_hand():
    from services.arm.qmdp import expected_value, switch_point
    q = np.array([-3.0, -3.25, -5.0])
    p = switch_point(q, 0)
    assert p == pytest.approx(1 / 1.25)
    assert expected_value(p, q[0], q[1]) == pytest.approx(q[1])           # Eq. (2) ties the second best there
    with pytest.raises(ValueError):
        switch_point(q, 1)


def test_a_decision_trial_uses_the_per_decision_table():
    from orchestrator.run.services import build
    from services.runtime.bus import LocalBus
    arm = build("arm-left", "t1", TrialConfig(strategy="rug", discount_unit="decision"), LocalBus())
    assert arm.qtable.meta["discount_unit"] == "decision"
    assert build("arm-left", "t2", TrialConfig(strategy="rug"), LocalBus()).qtable.meta.get("discount_unit", "second") == "second"
    with pytest.raises(ConfigError, match="discount_unit is for pickplace"):
        TrialConfig(task="johansson", discount_unit="decision")


def test_the_new_switches_at_their_defaults_keep_stored_trials_identity():
    from orchestrator.results.store import config_hash
    old = TrialConfig(strategy="rug").to_dict()
    for k in ("forgetting_clock", "discount_unit"):
        old.pop(k)
    assert config_hash(TrialConfig(strategy="rug").to_dict()) == config_hash(old)
    assert config_hash(TrialConfig(strategy="rug", discount_unit="decision").to_dict()) != config_hash(old)


# -- the robustness sweep and its map -------------------------------------------------------------
def test_the_robustness_sweep_is_the_grid_of_the_unknowns():
    from orchestrator.run.robustness import ROBUSTNESS_TRIALS
    from orchestrator.run.sweep import PAPER_STRATEGIES, named
    sw = named("robustness")
    assert sw.trials == ROBUSTNESS_TRIALS and sw.duration_s == 300
    cfgs = sw.configs()
    per_trial = 8 * (6 + 4) * 5          # settings x (thresholds + noise factors) x strategies
    assert len(cfgs) == per_trial * ROBUSTNESS_TRIALS
    settings = {(c.robot, c.forgetting_clock, c.discount_unit) for c in cfgs}
    assert settings == {(r, f, u) for r in ("", "gazebot-coarse") for f in ("timer", "frames") for u in ("second", "decision")}
    assert {c.strategy for c in cfgs} == set(PAPER_STRATEGIES)
    sens = [c for c in cfgs if c.experiment == "robustness-sensitivity:gazebot-coarse,frames,decision" and c.seed == 1]
    assert sorted({c.threshold_cm for c in sens}) == [0.5, 1.0, 1.5, 2.0, 2.5, 3.0] and {c.noise for c in sens} == {1.0}
    assert all(c.robot == "gazebot-coarse" and c.forgetting_clock == "frames" and c.discount_unit == "decision" for c in sens)
    noise = [c for c in cfgs if c.experiment == "robustness-noise:gazebot,timer,second" and c.seed == 1]
    assert sorted({c.noise for c in noise}) == [1.0, 1.5, 2.0, 2.5] and {c.threshold_cm for c in noise} == {1.0}
    assert len({c.experiment for c in cfgs}) == 16


def _store(rows):
    """A report Experiment list from constructed trials: (experiment, setting, strategy, value, placed)."""
    from orchestrator.report.document import experiments
    recs = []
    for i, (exp, setting, strategy, value, placed) in enumerate(rows):
        thr, noise = (value, 1.0) if "sensitivity" in exp else (1.0, value)
        cfg = TrialConfig(strategy=strategy, threshold_cm=thr, noise=noise, sweep="robustness", experiment=exp,
                          robot=setting[0], forgetting_clock=setting[1], discount_unit=setting[2]).to_dict()
        recs.append(dict(trial_id=f"t{i}", sweep="robustness", experiment=exp, strategy=strategy, threshold_cm=thr,
                         noise=noise, fov_h=60.0, fov_v=40.0, seed=i, duration_s=300.0, status="completed",
                         objects_placed=placed, config=json.dumps(cfg), error=None))
    return experiments(pd.DataFrame(recs))


def test_the_map_reads_each_settings_verdicts_from_a_constructed_store():
    from orchestrator.report import claims
    from orchestrator.run.robustness import experiment_name
    from orchestrator.report.robustness import robustness_map, section
    rng = np.random.default_rng(0)
    good, flat = ("", "timer", "second"), ("gazebot-coarse", "frames", "decision")
    rows = []
    for setting in (good, flat):
        name = experiment_name("noise", dict(zip(("robot", "forgetting_clock", "discount_unit"), setting)))
        for noise in (1.0, 1.5, 2.0, 2.5):
            for s in claims.PAPER_STRATEGIES:
                for _ in range(6):
                    if setting == good:    # RUG far ahead everywhere, everyone declining with noise
                        mean = (20 if s == "rug" else 12 if s == "ru" else 5) - 2 * noise
                        rows.append((name, setting, s, noise, max(0, round(mean + rng.normal(0, 0.5)))))
                    else:                  # RUG far behind: "RUG outperforms" does not hold
                        rows.append((name, setting, s, noise, 2 if s == "rug" else 8))
    exps = _store(rows)
    found = robustness_map(exps)
    assert list(found) == ["noise"]
    settings, cl, verdicts = found["noise"]
    assert [s["robot"] for s in settings] == ["", "gazebot-coarse"]
    v = {c.text: [x.verdict for x in row] for c, row in zip(cl, verdicts)}
    assert v["RUG outperforms all other schemes (at every noise factor)"] == [claims.HOLDS, claims.FAILS]
    assert v["The task performance of all gaze schemes decreases as observation noise accrues"][0] == claims.HOLDS
    assert v["The task performance of all gaze schemes decreases as observation noise accrues"][1] != claims.HOLDS
    doc = section(exps)
    figs = [b for b in doc if b[0] == "fig"]
    assert len(figs) == 1 and figs[0][1] == "fig-robustness-noise.png" and figs[0][2][:4] == b"\x89PNG"
    table = next(b[1] for b in doc if b[0] == "table")
    assert table[0][1:] == ["camera x1, timer clock, per second", "camera x1.67, frames clock, per decision"]
    assert len(table) == 1 + len(claims.claims_for("noise"))


def test_the_map_says_cannot_be_tested_where_a_strategy_is_missing():
    from orchestrator.report import claims
    from orchestrator.report.robustness import robustness_map
    setting = ("", "timer", "second")
    rows = [("robustness-sensitivity:gazebot,timer,second", setting, "rug", t, 3) for t in (0.5, 1.0) for _ in range(3)]
    _, cl, verdicts = robustness_map(_store(rows))["sensitivity"]
    assert {row[0].verdict for row in verdicts} == {claims.NO_DATA}


def test_the_report_puts_the_map_in_and_leaves_the_robustness_experiments_out_of_the_detail():
    from orchestrator.report.document import build
    from orchestrator.report import claims
    setting = ("", "timer", "second")
    rows = [("robustness-noise:gazebot,timer,second", setting, s, n, 3) for s in claims.PAPER_STRATEGIES
            for n in (1.0, 1.5, 2.0, 2.5) for _ in range(2)]
    exps = _store(rows)
    header = dict(db="x", sweep="robustness", date="-", trials=len(rows), completed=len(rows), failed=0,
                  stored_from="-", stored_to="-")
    heads = [b[2] for b in build(exps, header) if b[0] == "h"]
    assert "Robustness: the paper's claims under the numbers it leaves open" in heads
    assert not any(h.startswith("Experiment robustness-") for h in heads)
