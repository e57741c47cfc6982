"""The report's pictures of a trial (`gazelab report`): one per strategy, drawn by `gazelab replay`
(orchestrator/report/replay.py), of a representative trial at the default condition.

The default condition is the paper's (Sec. 4: threshold 1 cm, noise 1, FoV 60 x 40, no visual
search) on the pick & place task. Among a strategy's completed trials there, the one shown is the
one whose objects placed is the median (the lower median of an even count), ties to the lowest seed
then trial id, taken among the trials with an event log, and among those that have their clouds stored if any do (a store from before
schema 5 has none: its pictures show no clouds and say so). The moment drawn is `replay.default_at`:
the last fixation that ended by the middle of the trial.
"""
from __future__ import annotations

import json

import numpy as np
import pandas as pd

from orchestrator.report.claims import NAMES

DEFAULT = {"threshold_cm": 1.0, "noise": 1.0, "fov_h": 60.0, "fov_v": 40.0}


def at_default(trials: pd.DataFrame) -> pd.DataFrame:
    """The completed pick & place trials at the default condition, visual search off."""
    from robots.tasks.registry import DEFAULT as PICK_PLACE, task_named
    t = trials[(trials.status == "completed").to_numpy() & np.array([task_named(x) is PICK_PLACE for x in trials.task], dtype=bool)]
    for k, v in DEFAULT.items():
        t = t[(t[k].astype(float) - v).abs() < 1e-9]
    return t[np.array([json.loads(c).get("visual_search", "off") == "off" for c in t.config], dtype=bool)]


def representative(group: pd.DataFrame, with_clouds: set[str]) -> pd.Series:
    """The trial of median objects placed (lower median), ties to the lowest seed, then trial id;
    among those with stored clouds when any has them."""
    g = group[group.trial_id.isin(with_clouds)] if group.trial_id.isin(with_clouds).any() else group
    g = g.assign(placed=g.objects_placed.astype(float)).sort_values(["placed", "seed", "trial_id"])
    return g.iloc[(len(g) - 1) // 2]


def blocks(con, trials: pd.DataFrame, strategies: list[str]) -> list:
    """The report's section: a heading, what was chosen and how, and one figure per strategy."""
    from orchestrator.report import replay

    t = at_default(trials)
    head = [("h", 2, "Pictures of a trial (Fig. 1c-f)")]
    if not len(t):
        return head + [("p", "No completed pick & place trial at the default condition (threshold 1 cm, noise 1, "
                             "FoV 60x40, no visual search) in this selection: no pictures.")]
    ids = list(t.trial_id)
    logged = set()                              # the trials with a fixation in their event log: drawable
    for i in range(0, len(ids), 500):
        chunk = ids[i:i + 500]
        logged |= {r[0] for r in con.execute(f"SELECT DISTINCT trial_id FROM events WHERE kind='fixation' AND trial_id "
                                             f"IN ({','.join('?' * len(chunk))})", chunk)}
    t = t[t.trial_id.isin(logged)]
    if not len(t):
        return head + [("p", "The completed trials at the default condition have no event log stored: no pictures.")]
    have = set()
    if con.execute("SELECT 1 FROM sqlite_master WHERE type='table' AND name='snapshots'").fetchone():
        have = {r[0] for r in con.execute("SELECT DISTINCT trial_id FROM snapshots")}
    out = head + [("p", "One stored trial per strategy at the default condition (threshold 1 cm, noise 1, FoV 60x40, "
                        "no visual search), the one with the median objects placed among that strategy's trials (the "
                        "lower median of an even count; ties to the lowest seed), drawn by `gazelab replay` at the "
                        "last fixation that ended by the middle of the trial. The table from above: each landmark's "
                        "particle cloud after that look (32 particles kept of each) with its 2-sigma ellipse and its "
                        "true position (faint circle), the part of the table in view, the next fixation chosen (x), "
                        "each hand and its action; right, each arm's best candidate and the score the gaze logged "
                        "for it; below, 60 s of fixations and actions. `gazelab replay TRIAL --out FILE.gif` makes "
                        "the trial's film.")]
    for s in strategies:
        g = t[t.strategy == s]
        if not len(g):
            continue
        r = representative(g, have)
        trial = replay.load(con, r.trial_id)
        at = replay.default_at(trial)
        fig, _ = replay.draw(trial, trial.timeline.at(at))
        note = "" if r.trial_id in have else "; no clouds stored for it (stored before schema 5)"
        out.append(("fig", f"replay-{s}.png", replay.png(fig),
                    f"{NAMES.get(s, s)}: trial {r.trial_id} (seed {r.seed}, {int(r.objects_placed)} placed, the median "
                    f"of {len(g)} trial{'s' if len(g) != 1 else ''}) at t = {at:.2f} s{note}"))
    return out
