"""The Johansson sweep and report section (Sec. 5.2-5.3, Fig. 8): the sweep's grid, the section's
figures and tables from a constructed store, the one-way ANOVA on known data, the fixation
profile on known trials, and claims whose verdicts follow the data."""
import hashlib
import json
import re

import numpy as np
import pytest
from scipy import stats as sps

from orchestrator.report import johansson_claims as jc
from orchestrator.report import johansson as jr
from orchestrator.report import stats
from orchestrator.cli import main
from orchestrator.measures.johansson import levenshtein, merge_repeats
from orchestrator.results.store import open_store, store_trial
from orchestrator.run.sweep import JOHANSSON_DURATION_S, named
from protocol.config import TASKS, TrialConfig
from tests.helpers import verdicts

PHASES = {"reach": [1.0, 10.0], "load_lift": [10.0, 15.0], "target_switch": [15.0, 25.0],
          "replace_unload": [25.0, 35.0], "reset": [35.0, 40.0]}
# TEAM contract: the johansson table jtask's store writes (created here only if absent)
JOHANSSON_TABLE = """CREATE TABLE IF NOT EXISTS johansson (
    trial_id TEXT PRIMARY KEY REFERENCES trials(trial_id), sequence_raw TEXT, sequence TEXT, distance INTEGER,
    distance_raw INTEGER, fixations INTEGER, duration_s REAL, completed INTEGER, phases TEXT, fixation_log TEXT)"""


# -- the sweep ------------------------------------------------------------------------------
def test_the_johansson_sweep_is_sec_5_2s():
    sw = named("johansson")
    assert sw.trials == 20 and sw.duration_s == JOHANSSON_DURATION_S == 300.0
    (exp,) = sw.experiments
    assert exp.name == "johansson" and exp.vary == {}
    assert exp.strategies == ("unc", "ru", "rug", "random", "roundrobin")          # no oracle
    assert exp.fixed == {"task": "johansson", "threshold_cm": 1.0, "noise": 1.0, "fov": (60.0, 40.0)}
    small = named("johansson", trials=3, duration_s=90.0, seed_base=7)
    assert (small.trials, small.duration_s, small.seed_base) == (3, 90.0, 7)


@pytest.mark.skipif("johansson" not in TASKS, reason="--task johansson is not in this tree yet (branch jtask)")
def test_the_johansson_sweeps_trials():
    configs = named("johansson").configs()
    assert len(configs) == 100
    assert {c.task for c in configs} == {"johansson"} and {c.sweep for c in configs} == {"johansson"}
    assert {(c.threshold_cm, c.noise, c.fov, c.duration_s) for c in configs} == {(1.0, 1.0, (60.0, 40.0), 300.0)}
    for s in ("unc", "ru", "rug", "random", "roundrobin"):
        assert sorted(c.seed for c in configs if c.strategy == s) == list(range(1, 21))       # paired seeds


def test_sweep_johansson_bad_trials_exits_2(capsys):
    assert main(["sweep", "johansson", "--trials", "0", "--db", "/nonexistent/x.db"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--trials" in err[0]


# -- statistics -----------------------------------------------------------------------------
def test_one_way_anova_on_known_data():
    import pandas as pd
    d = pd.DataFrame({"strategy": ["a"] * 3 + ["b"] * 3, "distance": [1, 2, 3, 4, 5, 6]})
    t = stats.anova_one_way(d, "distance")
    # SSB = 2 * 3 * 1.5^2 = 13.5 on 1 df, SSW = 2 + 2 = 4 on 4 df: F = 13.5
    assert t.loc["strategy", "sum_sq"] == pytest.approx(13.5) and t.loc["residual", "sum_sq"] == pytest.approx(4.0)
    assert (t.loc["strategy", "df"], t.loc["residual", "df"]) == (1, 4)
    assert t.loc["strategy", "F"] == pytest.approx(13.5)
    assert t.loc["strategy", "p"] == pytest.approx(sps.f.sf(13.5, 1, 4))
    rng = np.random.default_rng(3)
    groups = [rng.normal(m, 1.0, 20) for m in (0.0, 0.3, 1.0)]
    d = pd.DataFrame({"strategy": np.repeat(["x", "y", "z"], 20), "distance": np.concatenate(groups)})
    assert stats.anova_one_way(d, "distance").loc["strategy", "p"] == pytest.approx(sps.f_oneway(*groups).pvalue)
    same = pd.DataFrame({"strategy": ["a", "a", "b", "b"], "distance": [2, 2, 2, 2]})
    assert np.isnan(stats.anova_one_way(same, "distance").loc["strategy", "p"])        # no variance: undefined
    with pytest.raises(ValueError):
        stats.anova_one_way(same[same.strategy == "a"], "distance")


def test_first_visits_and_gaze_leading():
    assert jc.first_visits("ggbootos") == "gbots" and jc.in_human_order("gbotos")
    assert not jc.in_human_order("bgotos") and not jc.in_human_order("gbot")
    log = [(1.0, 3.0, "g"), (16.0, 18.0, "t"), (26.0, 28.0, "s")]
    phases = {k: tuple(v) for k, v in PHASES.items()}
    assert jc.gaze_leads(phases, log) is True
    assert jc.gaze_leads(phases, [(1.0, 3.0, "g"), (11.0, 13.0, "t"), (26.0, 28.0, "s")]) is False  # t too early
    assert jc.gaze_leads({"reach": (1.0, 10.0)}, log) is None
    # gaze and actions in the human order: g most in reach, b in load & lift, t in target switch, s in replace
    ordered = [(1.0, 9.0, "g"), (10.0, 14.0, "b"), (16.0, 24.0, "t"), (26.0, 34.0, "s")]
    assert jc.phase_ordering(phases, ordered) is True
    assert jc.phase_ordering(phases, [*ordered[:3], (26.0, 27.0, "s"), (2.0, 4.0, "s")]) is False   # s most in reach
    assert jc.phase_ordering(phases, ordered[:3]) is False                                         # s never fixated
    assert jc.phase_ordering({k: v for k, v in phases.items() if k != "replace_unload"}, ordered) is None


# -- a constructed store ----------------------------------------------------------------------
def _log(seq, start=1.0, end=40.0):
    """Fixations of `seq` spread evenly over [start, end], each 80% of its slot."""
    slot = (end - start) / len(seq)
    return [[start + i * slot, start + (i + 0.8) * slot, c] for i, c in enumerate(seq)]


# a model's fixations, each in the phase whose action it leads (gbotos; a second s in the reset)
MODEL_LOG = [[1.0, 9.0, "g"], [10.0, 13.0, "b"], [13.0, 15.0, "o"], [16.0, 24.0, "t"], [25.0, 28.0, "o"],
             [28.0, 34.0, "s"], [35.0, 39.0, "s"]]


def _sequences(strategy, seed, ru_like_baseline=False):
    rng = np.random.default_rng([seed, sum(map(ord, strategy))])
    if strategy in ("rug", "ru") and not (strategy == "ru" and ru_like_baseline):
        return "gbotos" if seed % 5 else "gbotoss"           # one trial in five fixates the support twice
    letters = "gbts" if strategy == "unc" else "gbots"      # Unc never fixates the obstacle
    return "".join(rng.choice(list(letters), size=20 + seed % 3))


def johansson_store(path, ru_like_baseline=False, trials=8, failed=True):
    con = open_store(path)
    con.execute(JOHANSSON_TABLE)
    for s in ("rug", "ru", "unc", "random", "roundrobin"):
        for seed in range(1, trials + 1):
            raw = _sequences(s, seed, ru_like_baseline)
            merged = merge_repeats(raw)
            model = s in ("rug", "ru") and not (s == "ru" and ru_like_baseline)
            done = model or seed % 4 != 0
            dur = (40.0 + seed * 0.1) if model else 55.0 + seed
            cfg = TrialConfig(strategy=s, seed=seed, duration_s=180.0, sweep="johansson")
            tid = "j" + hashlib.sha1(f"{s}{seed}".encode()).hexdigest()[:12]
            store_trial(con, cfg.to_dict(), {"trial_id": tid, "status": "completed", "fixations": len(raw),
                                             "sim_time_s": 180.0, "wall_s": 1.0}, [], "local")
            con.execute("UPDATE trials SET task='johansson', experiment='johansson' WHERE trial_id=?", (tid,))
            phases = dict(PHASES) if done else {k: v for k, v in PHASES.items() if k in ("reach", "load_lift")}
            con.execute("INSERT INTO johansson VALUES (?,?,?,?,?,?,?,?,?,?)",
                        (tid, raw, merged, levenshtein(merged, "gbotos"), levenshtein(raw, "gbotos"), len(raw),
                         dur if done else None, int(done), json.dumps(phases),
                         json.dumps(MODEL_LOG[:len(raw)] if model else _log(raw))))
    if failed:
        cfg = TrialConfig(strategy="rug", seed=99, duration_s=180.0, sweep="johansson")
        store_trial(con, cfg.to_dict(), {"trial_id": "jfailed", "status": "failed",
                                         "error": "no answer from arm for event 7 within 20 s"}, [], "local")
        con.execute("UPDATE trials SET task='johansson', experiment='johansson' WHERE trial_id='jfailed'")
    con.commit()
    con.close()


def _verdicts(md: str) -> dict:
    return verdicts(md, r"5\.[23]")


ORDERING = "RUG and RU produce the same relative ordering of gaze and actions as the human data"
FIRST_VISITS = "RUG and RU fixate the landmarks in the human order gbotos"
SAME = "RUG and RU necessarily behave the same in this task (one arm: no gaze allocation problem)"


def test_report_of_a_constructed_johansson_store(tmp_path, capsys):
    db = tmp_path / "j.db"
    johansson_store(db)
    before = hashlib.sha256(db.read_bytes()).hexdigest()
    assert main(["report", "--db", str(db), "--sweep", "johansson", "--out", str(tmp_path / "rep")]) == 0
    assert hashlib.sha256(db.read_bytes()).hexdigest() == before                   # read-only
    assert "Johansson's task (41 trials)" in capsys.readouterr().out
    md = (tmp_path / "rep" / "report.md").read_text()
    assert md.startswith("# gazelab report: Nunez-Varela & Wyatt (2013), Sec. 5")
    assert "## Johansson's task (Sec. 5.2-5.3, Fig. 8)" in md
    assert "Sec. 4.1.1" not in md and "objects placed against" not in md          # no Sec. 4 experiment here
    assert sorted(p.name for p in (tmp_path / "rep").glob("*.png")) == ["fig-johansson-distance.png",
                                                                         "fig-johansson-fixations.png"]
    assert "### Failed Johansson trials (1)" in md and "no answer from arm" in md
    # the summary table: RUG's median fixations beside the paper's, the humans' row, the most common sequence
    rug = next(line for line in md.splitlines() if line.startswith("| RUG |"))
    assert "| 8 / 8 |" in rug and "| 6 (8) |" in rug and "(42.7)" in rug and "gbotos (8/8)" in rug and "| 0.12 |" in rug
    assert "| 8/8 | 8/8 |" in rug                                       # gaze-action and first-visit order
    unc = next(line for line in md.splitlines() if line.startswith("| Unc |"))
    assert "6 / 8" in unc and "(22)" in unc
    assert "| humans (Johansson et al. 2001) | - | (16) | (7.8) |" in md
    assert re.search(r"\| strategy \| [0-9.]+ \| 4 \| [0-9.]+ \| ", md)                     # the one-way ANOVA: 5 strategies
    v = _verdicts(md)
    assert len(v) == len(jc.CLAIMS)
    assert v[ORDERING] == "holds" and v[FIRST_VISITS] == "holds" and v[SAME] == "holds"
    assert v["The rest of the gaze schemes (Unc, Random, Round Robin) do not reproduce the human data"] == "holds"
    assert v["Levenshtein distance to gbotos close to zero for RUG and RU: lower than Unc, Random, Round Robin"] == "holds"
    assert v["The differences in Levenshtein distance are statistically significant at p < .0001 (one-way ANOVA)"] == "holds"
    assert v["The robot performs fewer fixations per trial than the humans (RUG/RU median 8 vs 16)"] == "holds"
    assert v["The robot is slower than the humans (median task duration 42.6 s vs 7.8 s)"] == "holds"
    assert v["Unc: the probability of fixating the obstacle is small"] == "holds"
    assert v["The grasping contact occurs after the grasp site has been fixated, and the same for the rest of "
             "the events (RUG, RU)"] == "holds"
    html = (tmp_path / "rep" / "report.html").read_text()
    assert html.count("data:image/png;base64,") == 2


def test_a_claims_verdict_flips_when_the_data_do(tmp_path):
    db = tmp_path / "flip.db"
    johansson_store(db, ru_like_baseline=True, failed=False)      # RU now gazes like a baseline
    assert main(["report", "--db", str(db), "--out", str(tmp_path / "rep")]) == 0
    v = _verdicts((tmp_path / "rep" / "report.md").read_text())
    assert v[ORDERING] == "does not hold" and v[FIRST_VISITS] == "does not hold"
    assert v[SAME] == "does not hold"
    assert v["RUG and RU make fewer fixations per trial (medians 8, 8.5) than Unc, Random, Round Robin "
             "(22, 24, 23.5)"] != "holds"


def test_claims_without_data_say_so():
    assert all(jc.evaluate(c, None).verdict == jc.NO_DATA for c in jc.CLAIMS)


def test_a_mixed_store_reports_both_sections(tmp_path):
    from tests.stores import constructed_store
    db = tmp_path / "m.db"
    constructed_store(db)
    johansson_store(db, trials=3, failed=False)
    assert main(["report", "--db", str(db), "--out", str(tmp_path / "rep")]) == 0
    md = (tmp_path / "rep" / "report.md").read_text()
    assert md.startswith("# gazelab report: Nunez-Varela & Wyatt (2013), Sec. 4 and 5")
    assert "Experiment sensitivity (sweep paper)" in md and "## Johansson's task" in md
    assert "Experiment johansson" not in md                     # Johansson trials are not a Sec. 4 experiment


# -- the fixation profile (Fig. 8b-f) -------------------------------------------------------------
def test_fixation_profile_scales_phases_to_their_medians():
    import pandas as pd
    # two trials: the second's phases twice as long; both fixate g through reach, t through target switch
    rows = []
    for k in (1.0, 2.0, 3.0):
        ph = {name: [a * k, b * k] for name, (a, b) in PHASES.items()}
        log = [[1.0 * k, 10.0 * k, "g"], [15.0 * k, 25.0 * k, "t"]]
        rows.append({"phases": ph, "fixation_log": log})
    d = jr.frame(pd.DataFrame({"trial_id": ["a", "b", "c"], "strategy": "rug", "seed": [1, 2, 3], "status": "completed",
                               "limit_s": 180.0, "error": None, "sequence": "gt", "sequence_raw": "gt", "distance": 4,
                               "distance_raw": 4, "fixations": 2, "duration_s": 35.0, "completed": 1,
                               "phases": [json.dumps(r["phases"]) for r in rows],
                               "fixation_log": [json.dumps(r["fixation_log"]) for r in rows]}))
    med = jr.phase_medians(d)
    assert med == pytest.approx({"reach": 18.0, "load_lift": 10.0, "target_switch": 20.0, "replace_unload": 20.0,
                                 "reset": 10.0})
    prof = jr.fixation_profile(d, bin_s=2.5)
    assert list(prof.phases) == list(jr.PHASE_KEYS)
    assert prof.bounds == pytest.approx([0, 18, 28, 48, 68, 78])
    assert len(prof.edges) - 1 == 7 + 4 + 8 + 8 + 4                        # round(median / 2.5) bins per phase
    g, t = jr.LETTERS.index("g"), jr.LETTERS.index("t")
    reach = prof.phase_of_bin == 0
    assert prof.probability[reach, g] == pytest.approx(1.0)
    assert prof.probability[prof.phase_of_bin == 2, t] == pytest.approx(1.0)
    assert prof.probability[prof.phase_of_bin == 1].sum() == pytest.approx(0.0)       # nothing fixated in load & lift
    assert set(prof.trials) == {3}
    # a trial that never lifts contributes to reach only
    half = d.iloc[:1].copy()
    half.at[half.index[0], "phases"] = {"reach": (1.0, 10.0)}
    prof2 = jr.fixation_profile(pd.concat([d, half], ignore_index=True))
    assert set(prof2.trials[prof2.phase_of_bin == 0]) == {4} and set(prof2.trials[prof2.phase_of_bin > 0]) == {3}


def test_phase_names_in_either_spelling():
    assert jr.phase_key("load & lift") == "load_lift" and jr.phase_key("replace & unload") == "replace_unload"
    assert jr.phase_key("target switch") == "target_switch" and jr.phase_key("reset") == "reset"


def test_the_sweeps_summary_table_for_johansson(tmp_path):
    from orchestrator.run.runner import table
    from orchestrator.results.store import open_readonly
    db = tmp_path / "t.db"
    johansson_store(db, trials=3)
    con = open_readonly(db)
    lines = table(con, named("johansson", trials=3))
    con.close()
    assert lines[0] == "experiment johansson (Johansson's task, Sec. 5.2); 1 failed"
    rug = next(line for line in lines if line.startswith("rug"))
    assert rug.split() == ["rug", "3", "3", "6", "40.2", "0.00"]


@pytest.mark.slow
def test_a_small_real_johansson_sweep_and_its_report(tmp_path):
    """Two trials per strategy of the real task, stored by the sweep, read back by the report."""
    from orchestrator.run.runner import run_sweep
    db = tmp_path / "real.db"
    sw = named("johansson", trials=2, duration_s=120.0)
    out = run_sweep(sw, str(db), 2, "local", False, progress=False)
    assert out.ran == 10 and out.failed == 0
    con = open_store(db)
    assert con.execute("SELECT count(*) FROM johansson").fetchone()[0] == 10
    con.close()
    assert main(["report", "--db", str(db), "--sweep", "johansson", "--out", str(tmp_path / "rep")]) == 0
    md = (tmp_path / "rep" / "report.md").read_text()
    assert "## Johansson's task (Sec. 5.2-5.3, Fig. 8)" in md and "10 Johansson trials: 10 measured" in md
    v = _verdicts(md)
    assert len(v) == len(jc.CLAIMS) and set(v.values()) <= {"holds", "does not hold", "not significant", "no data"}
    assert len(list((tmp_path / "rep").glob("fig-johansson-*.png"))) == 2


def test_trials_without_measures_are_counted_not_used(tmp_path):
    import sqlite3
    db = tmp_path / "old.db"
    johansson_store(db, trials=3, failed=False)
    con = sqlite3.connect(db)
    con.execute("DELETE FROM johansson WHERE trial_id IN (SELECT trial_id FROM trials WHERE strategy='rug')")
    con.commit()
    con.close()
    assert main(["report", "--db", str(db), "--out", str(tmp_path / "rep")]) == 0
    md = (tmp_path / "rep" / "report.md").read_text()
    assert "15 Johansson trials: 12 measured" in md and "3 completed trial(s) have no row" in md
    assert _verdicts(md)[SAME] == "no data"
