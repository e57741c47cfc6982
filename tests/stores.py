"""Results stores built by hand for the report's tests: trials whose outcome is chosen, so the
report's verdicts on them are known (tests/orchestrator/test_report.py, tests/orchestrator/test_johansson_report.py)."""
import hashlib

from orchestrator.results.store import open_store, store_trial
from protocol.config import TrialConfig

OFFSETS = (-1, 0, 0, 0, 1)
SENS = {"rug": [8, 8, 8, 8, 6, 6], "unc": [2, 3, 3, 4, 9, 9], "ru": [4, 1, 3, 3, 6, 6],
        "random": [3] * 6, "roundrobin": [3] * 6, "oracle": [12] * 6}


def store_constructed(con, cfg: TrialConfig, placed, experiment, status="completed", error=None, strategy=None):
    """Store one constructed trial; `strategy` overrides the config's (the oracle may not be a
    TrialConfig strategy yet)."""
    strategy = strategy or cfg.strategy
    tid = "t" + hashlib.sha1(repr((strategy, cfg.threshold_cm, cfg.noise, cfg.fov, cfg.seed, experiment)).encode()).hexdigest()[:12]
    summary = {"trial_id": tid, "status": status, "objects_placed": None if error else placed, "fixations": 0,
               "sim_time_s": cfg.duration_s, "wall_s": 0.0, "error": error}
    # the strategy and experiment in the config too: one row per (sweep, configuration, seed)
    store_trial(con, {**cfg.to_dict(), "strategy": strategy, "experiment": experiment}, summary, [], "local")
    con.execute("UPDATE trials SET experiment=?, strategy=? WHERE trial_id=?", (experiment, strategy, tid))
    con.commit()


def constructed_store(path):
    """Sweep 'paper': a sensitivity experiment (SENS, five trials per cell), a noise experiment
    at only two of the paper's four factors, one failed trial; no FoV experiment."""
    con = open_store(path)
    if "experiment" not in {r[1] for r in con.execute("PRAGMA table_info(trials)")}:
        con.execute("ALTER TABLE trials ADD COLUMN experiment TEXT NOT NULL DEFAULT ''")
    for s in ("rug", "ru", "unc", "random", "roundrobin"):
        for noise in (1.0, 1.5):
            for seed in (1, 2, 3):
                store_constructed(con, TrialConfig(strategy=s, noise=noise, seed=seed, sweep="paper"), 4 + seed, "noise")
    for s, means in SENS.items():
        for thr, m in zip((0.5, 1.0, 1.5, 2.0, 2.5, 3.0), means):
            for seed, o in enumerate(OFFSETS, 1):
                store_constructed(con, TrialConfig(strategy="rug", threshold_cm=thr, seed=seed, sweep="paper"), m + o,
                       "sensitivity", strategy=s)
    store_constructed(con, TrialConfig(strategy="ru", noise=1.5, seed=9, sweep="paper"), 0, "noise", status="failed",
           error="no answer from gaze for event 12 within 20 s")
    con.close()
