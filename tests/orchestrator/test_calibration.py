"""Calibration of Eq. 2's P(success): reliability bins, ECE, pairing decisions with outcomes
(orchestrator/report/calibration.py). Constructed cases whose true success rate is known."""
import numpy as np
import pytest

from orchestrator.report import calibration as cal


# -- the reliability table on cases whose truth is known --------------------------------------
def test_hand_counted_table():
    r = cal.reliability([0.05, 0.05, 0.95, 1.0], [False, True, True, True])
    full = [b for b in r.bins if b.n]
    assert [(b.lo, b.n) for b in full] == [(0.0, 2), (0.9, 2)]           # p = 1 falls in the closed last bin
    assert full[0].predicted == pytest.approx(0.05) and full[0].realised == 0.5
    assert full[1].predicted == pytest.approx(0.975) and full[1].realised == 1.0
    assert r.ece == pytest.approx(0.5 * 0.45 + 0.5 * 0.025)
    assert r.mce == pytest.approx(0.45)
    assert r.brier == pytest.approx((0.05 ** 2 + 0.95 ** 2 + 0.05 ** 2 + 0.0) / 4)
    assert r.n == 4 and r.realised == 0.75


def test_wilson_interval_known_values():
    lo, hi = cal.wilson(5, 10)
    assert (lo, hi) == pytest.approx((0.2366, 0.7634), abs=1e-4)
    lo, hi = cal.wilson(0, 20)
    assert lo == 0.0 and hi == pytest.approx(0.1611, abs=1e-4)
    assert np.isnan(cal.wilson(0, 0)[0])


def test_calibrated_predictions_give_small_ece_and_intervals_cover_at_their_rate():
    """p ~ U(0, 1), outcome ~ Bernoulli(p): the true rate of a bin is its mean prediction."""
    rng = np.random.default_rng(11)
    covered = total = 0
    eces, over_null = [], 0
    for _ in range(200):
        p = rng.random(2000)
        r = cal.reliability(p, rng.random(2000) < p, null_draws=100, seed=int(rng.integers(1 << 30)))
        covered += sum(b.covers for b in r.bins if b.n)
        total += sum(1 for b in r.bins if b.n)
        eces.append(r.ece)
        over_null += r.ece > r.ece_null95
    assert total == 2000
    assert 0.93 <= covered / total <= 0.97            # Wilson 95% intervals hold the diagonal ~95% of the time
    assert np.mean(eces) < 0.025
    assert over_null / 200 <= 0.10                    # a calibrated predictor exceeds its null's 95% rarely


def test_miscalibration_is_detected():
    """Outcome ~ Bernoulli(p^2): the prediction p overstates success by p - p^2 (ECE 1/6)."""
    rng = np.random.default_rng(12)
    p = rng.random(2000)
    bad = cal.reliability(p, rng.random(2000) < p ** 2)
    good = cal.reliability(p, rng.random(2000) < p)
    assert bad.ece == pytest.approx(1 / 6, abs=0.03)
    assert bad.ece > bad.ece_null95 > good.ece
    assert len(bad.miscalibrated_bins) >= 6
    assert bad.brier > good.brier
    assert all(b.realised < b.predicted for b in bad.miscalibrated_bins)     # overconfident, not just off


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match="in \\[0, 1\\]"):
        cal.reliability([0.5, 1.2], [True, False])
    with pytest.raises(ValueError, match="predictions but"):
        cal.reliability([0.5], [True, False])
    empty = cal.reliability([], [])
    assert empty.n == 0 and np.isnan(empty.ece)


# -- pairing decisions with outcomes in an event log ------------------------------------------
def _ev(seq, t, source, kind, **data):
    return {"seq": seq, "t": t, "source": source, "kind": kind, "data": data}


def _act(seq, t, arm, action, landmark, target, p):
    return _ev(seq, t, arm, "action", action=action, landmark=landmark, target=target, duration=1.0,
               state={}, p_success=p)


def _out(seq, t, arm, action, outcome, landmark, offset=None):
    return _ev(seq, t, arm, "outcome", action=action, outcome=outcome, arm_position="onTable",
               hand_status="empty", offset_m=offset, landmark=landmark)


def constructed_log():
    return [
        _ev(0, 0.0, "world", "spawned", landmark="obj-1", xy=[0.40, 0.10]),
        _ev(1, 0.0, "world", "spawned", landmark="obj-2", xy=[0.40, -0.10]),
        _ev(2, 0.0, "gaze", "fixation", landmark=None, target=[0, 0, 0], seen=["obj-1", "obj-2"]),
        _act(3, 0.0, "left", "moveToObject", "obj-1", [0.403, 0.104], 0.9),      # aim 5 mm off, one look
        _act(4, 0.0, "right", "moveToTable", None, None, 1.0),                    # not a reach: not counted
        _out(5, 1.0, "right", "moveToTable", "success", None),
        _ev(6, 1.2, "gaze", "fixation", landmark="obj-1", target=[0, 0, 0], seen=["obj-1"]),
        _out(7, 2.0, "left", "moveToObject", "success", "obj-1", 0.006),
        _act(8, 2.0, "left", "graspObject", "obj-1", [0.403, 0.104], 0.7),        # two looks
        _act(9, 2.0, "right", "moveToObject", "obj-2", [0.40, -0.12], 1.0),       # aim 2 cm off
        _out(10, 3.0, "left", "graspObject", "success", "obj-1", 0.006),          # obj-1 goes with the hand
        _out(11, 3.0, "right", "moveToObject", "failure", "obj-2", 0.021),
        _act(12, 3.0, "left", "moveToObject", "obj-1", [0.2, 0.2], 0.5),          # held: truth unknown
        _act(13, 3.0, "right", "moveToObject", "obj-2", [0.40, -0.10], None),     # no p logged: not counted
        _out(14, 4.0, "left", "moveToObject", "failure", "obj-1"),
        _out(15, 4.0, "right", "moveToObject", "success", "obj-2", 0.001),
        _act(16, 4.0, "right", "graspObject", "obj-2", [0.40, -0.10], 0.8),       # cut off by the end: no outcome
        _ev(17, 5.0, "trial", "end", sim_time_s=5.0),
    ]


def test_pairs_from_a_constructed_log():
    ds = cal.decisions(constructed_log())
    got = [(d.arm, d.action, d.landmark, d.p, d.ok, d.looks) for d in ds]
    assert got == [("left", "moveToObject", "obj-1", 0.9, True, 1),
                   ("left", "graspObject", "obj-1", 0.7, True, 2),
                   ("right", "moveToObject", "obj-2", 1.0, False, 1),
                   ("left", "moveToObject", "obj-1", 0.5, False, 2)]
    assert ds[0].aim_error_m == pytest.approx(0.005)
    assert ds[1].aim_error_m == pytest.approx(0.005) and ds[1].kind == "grasp"
    assert ds[2].aim_error_m == pytest.approx(0.02) and ds[2].offset_m == 0.021
    assert ds[3].aim_error_m is None                         # after its successful grasp obj-1's spawn place is stale
    only_grasps = cal.decisions(constructed_log(), kinds=["graspObject"])
    assert [d.action for d in only_grasps] == ["graspObject"]


def test_an_outcome_answering_another_action_is_a_broken_log():
    ev = constructed_log()
    ev[7] = _out(7, 2.0, "left", "graspObject", "success", "obj-1")
    with pytest.raises(ValueError, match="answers its action 'moveToObject'"):
        cal.decisions(ev)
    with pytest.raises(ValueError, match="answers no action"):
        cal.decisions([_out(0, 1.0, "left", "moveToObject", "success", "obj-1")])


def test_groups_rows_and_figure():
    ev = constructed_log()
    g = cal.by_group([("1 cm", "rug", ev), ("1 cm", "ru", ev), ("1 cm", "rug", ev)])
    assert list(g) == ["1 cm"] and list(g["1 cm"]) == ["rug", "ru"]
    assert g["1 cm"]["rug"].n == 8 and g["1 cm"]["ru"].n == 4
    rows = cal.summary_rows(g, {"rug": "RUG"})
    assert rows[1][:3] == ["1 cm", "RUG", "8"]
    assert cal.bin_rows(g["1 cm"]["ru"])[1][0] == "[0.5, 0.6)"
    png = cal.figure(g["1 cm"], "1 cm")
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    j = cal.to_json(g["1 cm"]["ru"])
    assert j["n"] == 4 and sum(b["n"] for b in j["bins"]) == 4


# -- a real trial's event log ---------------------------------------------------------------
def test_a_real_trial_logs_a_p_and_an_outcome_for_every_reach_and_grasp():
    from orchestrator.report.analyze import trial_counts
    from orchestrator.run.trial import run_local
    from protocol.config import TrialConfig

    res = run_local(TrialConfig(strategy="rug", seed=1, duration_s=120))
    ds = cal.decisions(res.events)
    c = trial_counts(res.events)
    assert len(ds) == c["reach_n"] + c["grasp_n"] > 5         # every reach and grasp with an outcome is paired
    assert all(0.0 <= d.p <= 1.0 for d in ds)
    assert {d.kind for d in ds} == {"reach", "grasp"}
    assert sum(d.ok for d in ds) == c["reach_ok"] + c["grasp_ok"]
    reaches = [d for d in ds if d.kind == "reach"]
    known = [d.aim_error_m for d in reaches if d.aim_error_m is not None]     # spawns give the truth
    assert len(known) >= len(reaches) / 2 and max(known) < 0.2
    assert all(d.offset_m is not None for d in reaches)


def test_analyze_and_report_show_the_calibration_of_a_small_real_sweep(tmp_path, capsys):
    import json

    from orchestrator.cli import main
    from orchestrator.results.store import open_store, store_trial
    from orchestrator.run.trial import run_local
    from protocol.config import TrialConfig

    db = tmp_path / "r.db"
    con = open_store(db)
    n_pairs = {}
    for s in ("rug", "roundrobin"):
        cfg = TrialConfig(strategy=s, seed=2, duration_s=60.0, sweep="mini")
        res = run_local(cfg)
        store_trial(con, cfg.to_dict(), res.summary, res.events, "local")
        n_pairs[s] = len(cal.decisions(res.events))
    con.close()
    assert main(["analyze", "--db", str(db), "--json"]) == 0
    j = json.loads(capsys.readouterr().out)["calibration"]
    assert list(j) == ["1 cm, noise 1, FoV 60x40"]
    g = j["1 cm, noise 1, FoV 60x40"]
    assert {s: g[s]["n"] for s in g} == n_pairs and all(n > 0 for n in n_pairs.values())
    assert all(sum(b["n"] for b in g[s]["bins"]) == g[s]["n"] for s in g)
    assert main(["analyze", "--db", str(db)]) == 0
    text = capsys.readouterr().out
    assert "Calibration of P(success) (Eq. 2)" in text and "95% interval (Wilson)" in text
    assert main(["report", "--db", str(db), "--out", str(tmp_path / "rep")]) == 0
    md = (tmp_path / "rep" / "report.md").read_text()
    assert "## Calibration: P(success) of Eq. 2 against realised success" in md
    assert (tmp_path / "rep" / "fig-calibration-mini-1.png").read_bytes()[:4] == b"\x89PNG"
    row = next(line for line in md.splitlines() if line.startswith("| RUG | ") and f"({n_pairs['rug']})" in line)
    assert row.count("|") == 3                                        # one condition


# -- the causes ------------------------------------------------------------------------------
def test_controller_model_and_its_estimate_from_a_constructed_log():
    assert cal.controller_success(0.0, 0.01, 0.0015) == pytest.approx(1.0)
    assert cal.controller_success(0.01, 0.01, 0.0015) == pytest.approx(0.5, abs=0.06)   # on the edge: about half
    assert cal.controller_success(0.02, 0.01, 0.0015) < 1e-6
    assert cal.controller_success(0.009, 0.01, 0.0) == 1.0 and cal.controller_success(0.011, 0.01, 0.0) == 0.0
    rng = np.random.default_rng(3)
    sd, items = 0.0015, []
    for _ in range(3000):            # reaches sent to a known aim; the hand ends at aim + N(0, sd^2 I)
        aim = rng.uniform(-0.004, 0.004, 2)
        end = aim + rng.normal(0, sd, 2)
        d = cal.Decision("left", "moveToObject", "reach", "obj-1", 0.0, 0.9, bool(np.hypot(*end) <= 0.01), 3,
                         float(np.hypot(*aim)), float(np.hypot(*end)))
        items.append((d, 0.01, sd))
    assert cal.controller_sd_estimate(items) == pytest.approx(sd, rel=0.1)


def test_causes_table_of_a_constructed_log():
    items = [(d, 0.01, 0.0015) for d in cal.decisions(constructed_log())]
    rows = {r[0]: r[1:] for r in cal.causes(items)[1:]}
    assert rows["reach, 1 look"][:3] == ["2", "0.95", "0.50"]          # obj-1 (aim 5 mm, ok), obj-2 (2 cm, failed)
    assert rows["reach, 1 look"][3] == "0.50"
    assert rows["reach, aim within threshold"][:2] == ["1", "0.90"]
    assert rows["reach, aim beyond threshold"][:3] == ["1", "1.00", "0.00"]
    assert rows["reach, all"][0] == "3" and rows["grasp, all"][:3] == ["1", "0.70", "1.00"]
    assert cal.causes([(d, 0.01, None) for d, _, _ in items])[1][5] == "-"      # no controller model: no column
