"""The report's section on the rewards task (the paper's Sec. 6): the experiment that tells RU from RUG.

Sec. 6: "Possible experiments to distinguish RU and RUG rely on presenting targets where target
rewards vary, and high reward targets have low positional uncertainty (HRLU) and low reward targets
high uncertainty (LRHU). In this case, RU will favour the HRLU targets and RUG the LRHU targets."

Per strategy, from each trial's event log (orchestrator/measures/rewards.py): the shares of its
fixations on HRLU and on LRHU objects, the HRLU share of its fixations on objects, the objects of
each kind placed and the reward collected, each as a mean with its t-based 95% interval over trials.

The test of RU against RUG: Welch's two-sided t-test on the per-trial HRLU share of the fixations
on objects. The trial is the unit (the fixations of one trial depend on each other, so a test on
pooled fixation counts, a chi-square, would count one trial's habits as many independent looks);
a share is a mean over about a hundred fixations, near normal across trials; and the two
strategies' spreads need not be equal, which Welch's test does not assume. Unpaired: the seed gives
both strategies the same first objects, but their trials part at the first different fixation.

The verdict on the prediction: "holds" if RU's HRLU share of object fixations is above 1/2 and RUG's
below (each 95% interval clear of 1/2: the table offers both kinds in equal numbers,
robots/tabletop_world.py RewardsSpawn) and RU's exceeds RUG's at p < .05; "in part" if only the
difference goes the predicted way at p < .05; "does not hold" if the difference goes the other way at
p < .05, or RU's share is below 1/2 and RUG's above; "not significant" otherwise.
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy import stats as sps

from orchestrator.measures.rewards import measures
from orchestrator.report import stats
from orchestrator.report.claims import NAMES
from orchestrator.report.figures import COLOURS, png

PREDICTION = "RU will favour the HRLU targets and RUG the LRHU targets (Sec. 6)"
ALPHA = 0.05


@dataclass
class Rewards:
    trials: pd.DataFrame       # the selected rewards trials (any status)
    data: pd.DataFrame         # one row per completed trial with its measures

    @property
    def strategies(self) -> list[str]:
        order = list(NAMES)
        return sorted(self.data.strategy.unique(), key=lambda s: (order.index(s) if s in order else 99, s))


def frame(trials: pd.DataFrame, events: dict[str, list[dict]]) -> Rewards:
    """The measures of each completed trial (trials: the store's rows; events: trial id -> its log)."""
    rows = []
    for r in trials[trials.status == "completed"].itertuples():
        m = measures(events.get(r.trial_id, []))
        rows.append({"trial_id": r.trial_id, "strategy": r.strategy, "seed": r.seed,
                     "fixations": m["fixations_total"], "fix_hrlu": m["fixations"]["HRLU"],
                     "fix_lrhu": m["fixations"]["LRHU"], "share_hrlu": m["share"]["HRLU"],
                     "share_lrhu": m["share"]["LRHU"], "hrlu_of_objects": m["hrlu_share_of_objects"],
                     "placed_hrlu": m["placed"]["HRLU"], "placed_lrhu": m["placed"]["LRHU"], "reward": m["reward"]})
    cols = ["trial_id", "strategy", "seed", "fixations", "fix_hrlu", "fix_lrhu", "share_hrlu", "share_lrhu",
            "hrlu_of_objects", "placed_hrlu", "placed_lrhu", "reward"]
    return Rewards(trials, pd.DataFrame(rows, columns=cols))


@dataclass(frozen=True)
class Welch:
    measure: str
    n_ru: int
    n_rug: int
    mean_ru: float
    mean_rug: float
    t: float
    df: float
    p: float                    # two-sided; nan when undefined


def welch(d: pd.DataFrame, measure: str, a: str = "ru", b: str = "rug") -> Welch:
    """Welch's two-sided t-test of strategy a against b on a per-trial measure (NaN trials left out)."""
    xa = d.loc[d.strategy == a, measure].dropna().to_numpy(float)
    xb = d.loc[d.strategy == b, measure].dropna().to_numpy(float)
    t = df = p = float("nan")
    if len(xa) >= 2 and len(xb) >= 2:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            r = sps.ttest_ind(xa, xb, equal_var=False)
        t, p = float(r.statistic), float(r.pvalue)
        va, vb = xa.var(ddof=1) / len(xa), xb.var(ddof=1) / len(xb)
        df = float((va + vb) ** 2 / (va ** 2 / (len(xa) - 1) + vb ** 2 / (len(xb) - 1))) if va + vb > 0 else float("nan")
    return Welch(measure, len(xa), len(xb), float(xa.mean()) if len(xa) else float("nan"),
                 float(xb.mean()) if len(xb) else float("nan"), t, df, p)


def verdict(ru: stats.Cell, rug: stats.Cell, test: Welch) -> tuple[str, str]:
    """(verdict, reason) on the prediction, from the HRLU share of object fixations (module docstring)."""
    if ru.n < 2 or rug.n < 2 or math.isnan(test.p):
        return "no data", "RU and RUG need at least 2 completed trials each with fixations on objects"
    ru_hr = ru.ci_low > 0.5
    rug_lr = rug.ci_high < 0.5
    predicted = test.mean_ru > test.mean_rug and test.p < ALPHA
    against = test.mean_ru < test.mean_rug and test.p < ALPHA
    where = (f"RU {ru.mean:.3f} [{ru.ci_low:.3f}, {ru.ci_high:.3f}], RUG {rug.mean:.3f} [{rug.ci_low:.3f}, "
             f"{rug.ci_high:.3f}]; Welch t = {test.t:.2f}, df = {test.df:.1f}, p = {test.p:.3g}")
    if predicted and ru_hr and rug_lr:
        return "holds", f"RU favours HRLU and RUG LRHU, and RU's share exceeds RUG's: {where}"
    if against or (ru.ci_high < 0.5 and rug.ci_low > 0.5):
        return "does not hold", f"the difference goes the other way: {where}"
    if predicted:
        side = ("RU favours HRLU" if ru_hr else "RU does not favour HRLU") + ", " + \
               ("RUG favours LRHU" if rug_lr else "RUG does not favour LRHU")
        return "in part", f"RU looks at HRLU more than RUG does, but {side}: {where}"
    return "not significant", f"no difference at p < {ALPHA:g} and no preference of both: {where}"


def _ci(c: stats.Cell, fmt: str = "{:.3f}") -> str:
    if c.n == 0:
        return "-"
    if math.isnan(c.ci_low):
        return fmt.format(c.mean) + f" (n={c.n})"
    return f"{fmt.format(c.mean)} [{fmt.format(c.ci_low)}, {fmt.format(c.ci_high)}]"


def shares_figure(rd: Rewards) -> bytes:
    """The share of fixations on HRLU and on LRHU objects per strategy, with 95% intervals."""
    from matplotlib.figure import Figure

    strategies = rd.strategies
    fig = Figure(figsize=(7.0, 3.4))
    ax = fig.subplots()
    x = np.arange(len(strategies))
    for off, col, label, hatch in ((-0.2, "share_hrlu", "HRLU", None), (0.2, "share_lrhu", "LRHU", "//")):
        cs = [stats.cell(rd.data.loc[rd.data.strategy == s, col]) for s in strategies]
        m = np.array([c.mean for c in cs])
        err = np.array([[c.mean - c.ci_low, c.ci_high - c.mean] for c in cs]).T
        ax.bar(x + off, m, 0.38, yerr=np.nan_to_num(err), capsize=3, label=label, hatch=hatch,
               color=[COLOURS.get(s, "0.5") for s in strategies], edgecolor="black", alpha=0.9 if hatch is None else 0.5)
    ax.set_xticks(x, [NAMES.get(s, s) for s in strategies])
    ax.set_ylabel("share of fixations")
    ax.set_title("Fixations on HRLU (plain) and LRHU (hatched) objects, mean and 95% CI")
    ax.legend(loc="upper right")
    ax.set_ylim(0, 1)
    return png(fig)


def section(rd: Rewards, slug: str = "rewards") -> list:
    """The report's blocks for the selection's rewards trials."""
    from robots.tasks.rewards import rewards_layout
    t, d = rd.trials, rd.data
    lay = rewards_layout()
    kinds = "; ".join(f"{k.label}: reward {k.reward:g}, x {k.spawn_x[0]:g}-{k.spawn_x[1]:g} m, |y| {k.spawn_y[0]:g}-"
                      f"{k.spawn_y[1]:g} m" for k in lay.kinds.values())
    conds = []
    for name, col, unit in (("threshold", "threshold_cm", " cm"), ("noise", "noise", ""), ("duration", "duration_s", " s")):
        if col in t:
            conds.append(f"{name} {', '.join(f'{v:g}' for v in sorted(t[col].astype(float).unique()))}{unit}")
    if "fov_h" in t:
        conds.append("FoV " + ", ".join(sorted({f"{h:g}x{v:g}" for h, v in zip(t.fov_h, t.fov_v)})))
    doc: list = [("h", 2, "The rewards task: the experiment that tells RU from RUG (Sec. 6)"),
                 ("p", f"Prediction: \"{PREDICTION}\". {len(t)} rewards trials: {len(d)} completed, "
                       f"{int((t.status != 'completed').sum())} failed (listed below, not used). Conditions: "
                       f"{'; '.join(conds)}. Objects ({kinds}); the spawner keeps both kinds in equal numbers "
                       "(within one) on the table (robots/tasks/rewards.toml, docs/choices.md 'The rewards task'). "
                       "A fixation is on the object its record in the event log names.")]
    bad = t[t.status != "completed"]
    if len(bad):
        rows = [["trial", "strategy", "seed", "status", "error"]]
        rows += [[r.trial_id, NAMES.get(r.strategy, r.strategy), str(r.seed), r.status, (r.error or "")[:160]]
                 for r in bad.itertuples()]
        doc += [("h", 3, f"Failed rewards trials ({len(bad)})"), ("table", rows)]
    if not len(d):
        return doc + [("p", "No completed rewards trial: nothing to measure.")]
    doc.append(("fig", f"fig-{slug}-shares.png", shares_figure(rd),
                "Share of each strategy's fixations on HRLU and on LRHU objects (the rest went to the containers "
                "or the home fixation), mean over trials and t-based 95% CI."))
    rows = [["strategy", "trials", "fixations", "on HRLU", "on LRHU", "HRLU / (HRLU + LRHU)", "placed HRLU",
             "placed LRHU", "reward collected"]]
    for s in rd.strategies:
        g = d[d.strategy == s]
        rows.append([NAMES.get(s, s), str(len(g)), f"{g.fixations.mean():.1f}",
                     _ci(stats.cell(g.share_hrlu)), _ci(stats.cell(g.share_lrhu)),
                     _ci(stats.cell(g.hrlu_of_objects.dropna())),
                     _ci(stats.cell(g.placed_hrlu), "{:.1f}"), _ci(stats.cell(g.placed_lrhu), "{:.1f}"),
                     _ci(stats.cell(g.reward), "{:.1f}")])
    doc += [("h", 3, "Fixations, placements and reward per trial"),
            ("p", "Mean per trial [t-based 95% CI]. 'on HRLU' / 'on LRHU': share of all the trial's fixations; "
                  "HRLU / (HRLU + LRHU): the HRLU share of its fixations on objects, the measure the prediction "
                  "is tested on (1/2: no preference). Reward collected: the sum of the placed objects' rewards."),
            ("table", rows)]
    ru = stats.cell(d.loc[d.strategy == "ru", "hrlu_of_objects"].dropna())
    rug = stats.cell(d.loc[d.strategy == "rug", "hrlu_of_objects"].dropna())
    tests = [welch(d, "hrlu_of_objects"), welch(d, "share_hrlu"), welch(d, "share_lrhu"), welch(d, "reward")]
    labels = {"hrlu_of_objects": "HRLU / (HRLU + LRHU)", "share_hrlu": "share on HRLU", "share_lrhu": "share on LRHU",
              "reward": "reward collected"}
    rows = [["measure", "RU mean (n)", "RUG mean (n)", "RU - RUG", "Welch t", "df", "p (two-sided)"]]
    for w in tests:
        rows.append([labels[w.measure], f"{w.mean_ru:.3f} ({w.n_ru})", f"{w.mean_rug:.3f} ({w.n_rug})",
                     f"{w.mean_ru - w.mean_rug:+.3f}", f"{w.t:.2f}", f"{w.df:.1f}", f"{w.p:.3g}"])
    v, why = verdict(ru, rug, tests[0])
    doc += [("h", 3, "RU against RUG"),
            ("p", "Welch's two-sided t-test on per-trial measures: the trial is the unit (one trial's fixations are "
                  "not independent looks, so pooled counts would overstate the evidence), a per-trial share is a mean "
                  "of about a hundred fixations, and the two strategies' spreads need not be equal. Unpaired: a seed "
                  "gives both the same first objects, but their trials part at the first different fixation. The "
                  "first row is the test of the prediction; the others describe it."),
            ("table", rows),
            ("h", 3, "Verdict on the prediction"),
            ("table", [["prediction", "verdict", "why"], [PREDICTION, v, why]]),
            ("p", "holds = RU's HRLU share of object fixations above 1/2 and RUG's below (95% CIs clear of 1/2) and "
                  "RU's above RUG's at p < .05; in part = only the difference goes the predicted way at p < .05; does "
                  "not hold = the difference goes the other way at p < .05, or RU's share is below 1/2 and RUG's "
                  "above; not significant = otherwise.")]
    return doc
