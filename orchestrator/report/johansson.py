"""The Johansson section of the report (Sec. 5.2-5.3, Fig. 8b-g): pure, from the stored measures.

Input: one row per stored Johansson trial (`frame`), from the results store's `trials` joined
with its `johansson` row (orchestrator.report.selection.load_johansson; the measures are computed by
orchestrator.measures.johansson when the trial is stored). Output: document blocks of orchestrator.report.document
(headings, paragraphs, tables, figures):

* Fig. 8b-f: per strategy, the probability of fixating each landmark (g, b, o, t, s) across the
  action phases. The time axis is the strategy's own: each phase as long as its median duration
  over the strategy's trials, cut into bins of about BIN_S seconds ("bins of 2 to 3 s in our
  graphs", Fig. 8); a trial's time in a phase is mapped linearly onto the phase's axis, so each
  trial contributes to every phase it reached. A bin's probability of landmark X is the share of
  the bin's time the trials spent fixating X, averaged over the trials that reached the phase
  (saccades and non-landmark fixations are the rest).
* Fig. 8g: mean Levenshtein distance (merged sequence vs "gbotos") with t-based 95% CI.
* the one-way ANOVA of the distance across strategies (Sec. 5.2), medians of fixations and task
  durations beside the paper's, the phases' median durations, and the claims of Sec. 5.2-5.3
  (orchestrator.report.johansson_claims).
"""
from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
import pandas as pd

from orchestrator.report import johansson_claims as jc
from orchestrator.report import stats
from orchestrator.report.claims import NAMES, fmt_p
from orchestrator.report.figures import COLOURS, png
from orchestrator.measures.johansson import HUMAN_SEQUENCE, PHASES

TASK = "johansson"
LETTERS = "gbots"


def of_task(trials: pd.DataFrame) -> pd.DataFrame:
    """The rows of `trials` (a frame with a task column) that are Johansson trials."""
    return trials[trials.task == TASK]

LANDMARK_NAMES = {"g": "grasp site", "b": "bar tip", "o": "obstacle", "t": "target", "s": "support surface"}
LANDMARK_COLOURS = {"g": "tab:red", "b": "tab:orange", "o": "tab:green", "t": "tab:blue", "s": "tab:purple"}
PHASE_KEYS = ("reach", "load_lift", "target_switch", "replace_unload", "reset")   # the stored keys (TEAM contract)
PHASE_NAMES = dict(zip(PHASE_KEYS, PHASES))                                       # reach, load & lift, ...
SHORT_NAMES = {"reach": "reach", "load_lift": "lift", "target_switch": "switch", "replace_unload": "replace",
               "reset": "reset"}
BIN_S = 2.5                   # Fig. 8: bins of 2 to 3 s
SAMPLES_PER_BIN = 25          # time points per bin and trial at which the fixated landmark is read
ORDER = ("rug", "ru", "unc", "random", "roundrobin")                              # Fig. 8b-f
# Sec. 5.2: median fixations per trial and median task duration (s)
PAPER_MEDIANS = {"rug": (8, 42.7), "ru": (8.5, 42.5), "unc": (22, 59.5), "random": (24, 59.1),
                 "roundrobin": (23.5, 50.0)}
HUMANS = (16, 7.8)


def phase_key(name: str) -> str:
    """'load & lift' -> 'load_lift': stored keys in either spelling read the same."""
    return name.replace(" & ", "_").replace(" ", "_")


def _json(v, default):
    if v is None or (isinstance(v, float) and np.isnan(v)):
        return default
    return json.loads(v) if isinstance(v, str) else v


def frame(rows: pd.DataFrame) -> pd.DataFrame:
    """The stored rows (trials columns trial_id, strategy, seed, status, duration_s as limit_s,
    error; johansson columns, NULL where none) as one row per trial with parsed phases
    ({key: (start, end)}) and fixation logs ([(t0, t1, letter)]), and `measured`: the trial ran
    to its end and has its measures."""
    d = rows.copy()
    d["phases"] = [{phase_key(k): tuple(map(float, v)) for k, v in _json(p, {}).items() if v}
                   for p in d.get("phases", pd.Series([None] * len(d), index=d.index))]
    d["fixation_log"] = [[(float(a), float(b), str(c)) for a, b, c in _json(f, [])]
                         for f in d.get("fixation_log", pd.Series([None] * len(d), index=d.index))]
    for col in ("sequence", "sequence_raw"):
        d[col] = d[col].fillna("").astype(str)
    d["completed"] = d.completed.fillna(0).astype(int)
    d["measured"] = (d.status == "completed") & d.distance.notna()
    return d


@dataclass
class Johansson:
    """The selection's Johansson trials: every one (any status) and the measured ones."""
    trials: pd.DataFrame

    @property
    def data(self) -> pd.DataFrame:
        return self.trials[self.trials.measured].reset_index(drop=True)

    @property
    def strategies(self) -> list[str]:
        have = set(self.data.strategy)
        return [s for s in ORDER if s in have] + sorted(have - set(ORDER))


# -- the phase axis and the fixation probabilities (Fig. 8b-f) --------------------------------
def phase_medians(d: pd.DataFrame) -> dict[str, float]:
    """key -> the median duration of the phase over the trials that reached it (phases in order)."""
    out = {}
    for k in PHASE_KEYS:
        spans = [p[k][1] - p[k][0] for p in d.phases if k in p]
        if spans:
            out[k] = float(np.median(spans))
    return out


@dataclass(frozen=True)
class Profile:
    phases: list[str]               # the phase keys on the axis, in order
    bounds: np.ndarray              # (len(phases) + 1,) the axis's phase boundaries, s
    edges: np.ndarray               # (n_bins + 1,) bin edges, s
    phase_of_bin: np.ndarray        # (n_bins,) index into phases
    probability: np.ndarray         # (n_bins, 5) P(fixating g, b, o, t, s), nan where no trial reached the bin
    trials: np.ndarray              # (n_bins,) trials contributing to each bin


def fixation_profile(d: pd.DataFrame, bin_s: float = BIN_S, samples: int = SAMPLES_PER_BIN) -> Profile:
    """The fixation probability per landmark over the phases at their median durations (module docstring)."""
    med = {k: v for k, v in phase_medians(d).items() if v > 0}
    keys = list(med)
    bounds = np.concatenate([[0.0], np.cumsum([med[k] for k in keys])])
    edges, owner = [0.0], []
    for j, k in enumerate(keys):
        n = max(1, int(round(med[k] / bin_s)))
        edges += list(np.linspace(bounds[j], bounds[j + 1], n + 1)[1:])
        owner += [j] * n
    edges, owner = np.array(edges), np.array(owner, dtype=int)
    n_bins = len(owner)
    occupancy, count = np.zeros((n_bins, len(LETTERS))), np.zeros(n_bins)
    # sample points within each bin, as fractions of its phase
    frac = (np.arange(samples) + 0.5) / samples
    for phases, log in zip(d.phases, d.fixation_log):
        starts = np.array([f[0] for f in log]) if log else np.zeros(0)
        ends = np.array([f[1] for f in log]) if log else np.zeros(0)
        letters = np.array([LETTERS.find(f[2]) for f in log], dtype=int) if log else np.zeros(0, int)
        order = np.argsort(starts, kind="stable")
        starts, ends, letters = starts[order], ends[order], letters[order]
        for b in range(n_bins):
            k = keys[owner[b]]
            if k not in phases:
                continue
            p0, p1 = phases[k]
            a0, a1 = bounds[owner[b]], bounds[owner[b] + 1]
            x = edges[b] + frac * (edges[b + 1] - edges[b])                 # axis time
            t = p0 + (x - a0) / (a1 - a0) * (p1 - p0)                      # the trial's time
            if len(starts):
                i = np.searchsorted(starts, t, side="right") - 1
                ic = np.clip(i, 0, None)
                lm = np.where((i >= 0) & (t < ends[ic]), letters[ic], -1)
            else:
                lm = np.full(len(t), -1)
            for j in range(len(LETTERS)):
                occupancy[b, j] += np.mean(lm == j)
            count[b] += 1
    with np.errstate(invalid="ignore", divide="ignore"):
        prob = occupancy / count[:, None]
    return Profile(keys, bounds, edges, owner, prob, count)


# -- figures ------------------------------------------------------------------------------
def profile_figure(jd: Johansson) -> bytes:
    """Fig. 8b-f: one panel per strategy, the fixation probability of each landmark over its phases."""
    from matplotlib.figure import Figure

    strategies = jd.strategies
    fig = Figure(figsize=(8.0, 1.9 * len(strategies) + 0.6))
    axes = np.atleast_1d(fig.subplots(len(strategies), 1))
    d = jd.data
    for ax, s, panel in zip(axes, strategies, "bcdefghij"):
        g = d[d.strategy == s]
        prof = fixation_profile(g)
        if len(prof.edges) < 2:
            ax.text(0.5, 0.5, "no phase reached", ha="center", va="center", transform=ax.transAxes)
        for j, c in enumerate(LETTERS):
            ax.stairs(np.nan_to_num(prof.probability[:, j]), prof.edges, color=LANDMARK_COLOURS[c], lw=1.6,
                      label=f"{c}: {LANDMARK_NAMES[c]}")
        for x in prof.bounds[1:-1]:
            ax.axvline(x, color="0.4", lw=0.8, ls=":")
        for j, k in enumerate(prof.phases):
            share = (prof.bounds[j + 1] - prof.bounds[j]) / prof.bounds[-1]
            if share < 0.04:             # too narrow for a label (the reset, a second or two)
                continue
            narrow = share < 0.12
            ax.text((prof.bounds[j] + prof.bounds[j + 1]) / 2, 1.02, SHORT_NAMES[k] if narrow else PHASE_NAMES[k],
                    ha="center", va="bottom", fontsize=7, transform=ax.get_xaxis_transform())
        ax.set_ylim(0, 1.0)
        ax.set_xlim(0, prof.bounds[-1] if len(prof.bounds) > 1 else 1)
        ax.set_ylabel("P(fixation)", fontsize=8)
        ax.set_title(f"({panel}) {NAMES.get(s, s)}: {len(g)} trials, {sum('reach' in p for p in g.phases)} grasped, "
                     f"{int(g.completed.sum())} replaced the bar", fontsize=9, loc="left", pad=12)
        ax.grid(alpha=0.25)
    axes[-1].set_xlabel("time (s): each phase at its median duration for the strategy")
    axes[0].legend(fontsize=7, ncol=5, loc="upper center", bbox_to_anchor=(0.5, 1.55 if len(axes) > 1 else 1.4))
    fig.tight_layout()
    return png(fig)


def distance_figure(jd: Johansson) -> bytes:
    """Fig. 8g: mean Levenshtein distance to gbotos per strategy, 95% CI."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(5.2, 3.4))
    ax = fig.subplots()
    strategies = jd.strategies
    cs = [stats.cell(jd.data.loc[jd.data.strategy == s, "distance"]) for s in strategies]
    m = np.array([c.mean for c in cs])
    err = np.nan_to_num(np.vstack([m - [c.ci_low for c in cs], [c.ci_high for c in cs] - m]))
    ax.bar(range(len(strategies)), m, yerr=err, capsize=4, color=[COLOURS.get(s, "0.5") for s in strategies])
    ax.set_xticks(range(len(strategies)), [NAMES.get(s, s) for s in strategies])
    ax.set_ylabel(f"Levenshtein distance to {HUMAN_SEQUENCE}")
    ax.set_title("(g) mean and 95% CI per strategy", fontsize=9, loc="left")
    ax.grid(alpha=0.3, axis="y")
    return png(fig)


# -- tables -------------------------------------------------------------------------------
def _median_duration(g: pd.DataFrame) -> str:
    x = jc.durations(g)
    if not len(x):
        return "-"
    med = float(np.median(x))
    limits = g.limit_s.astype(float)
    unfinished = ~(g.completed.astype(bool) & g.duration_s.notna())
    # the median is a lower bound once it falls on a trial that did not finish
    return f">= {med:.1f}" if unfinished.any() and med >= limits[unfinished].min() else f"{med:.1f}"


def _short(seq: str, most: int = 16) -> str:
    return seq if len(seq) <= most else seq[:most] + f"... ({len(seq)})"


def summary_table(jd: Johansson) -> list[list[str]]:
    rows = [["strategy", "trials (task done / measured)", "median fixations (paper)", "median task duration s (paper)",
             "mean distance [95% CI]", "mean raw distance", "gaze-action order (finished)", "first-visit order",
             "most common sequence"]]
    d = jd.data
    for s in jd.strategies:
        g = d[d.strategy == s]
        pf, pd_ = PAPER_MEDIANS.get(s, (None, None))
        c = stats.cell(g.distance)
        ci = f"{c.mean:.2f} [{c.ci_low:.2f}, {c.ci_high:.2f}]" if np.isfinite(c.ci_low) else f"{c.mean:.2f}"
        top = g.sequence.value_counts()
        common = f"{_short(top.index[0]) or '(none)'} ({top.iloc[0]}/{len(g)})" if len(top) else "-"
        order = sum(jc.in_human_order(q) for q in g.sequence)
        po = [jc.phase_ordering(p, f) for p, f in zip(g.phases, g.fixation_log)]
        po = [x for x in po if x is not None]
        rows.append([NAMES.get(s, s), f"{int(g.completed.sum())} / {len(g)}",
                     f"{np.median(g.fixations):g} ({pf:g})" if pf is not None else f"{np.median(g.fixations):g}",
                     f"{_median_duration(g)} ({pd_:g})" if pd_ is not None else _median_duration(g),
                     ci, f"{g.distance_raw.astype(float).mean():.2f}", f"{sum(po)}/{len(po)}", f"{order}/{len(g)}",
                     common])
    rows.append(["humans (Johansson et al. 2001)", "-", f"({HUMANS[0]:g})", f"({HUMANS[1]:g})", "-", "-", "-", "-",
                 f"({HUMAN_SEQUENCE})"])
    return rows


def phase_table(jd: Johansson) -> list[list[str]]:
    rows = [["strategy", *(PHASE_NAMES[k] for k in PHASE_KEYS)]]
    d = jd.data
    for s in jd.strategies:
        g = d[d.strategy == s]
        med = phase_medians(g)
        rows.append([NAMES.get(s, s), *(f"{med[k]:.1f} ({sum(k in p for p in g.phases)})" if k in med else "-"
                                        for k in PHASE_KEYS)])
    return rows


def anova_rows(jd: Johansson) -> list:
    d = jd.data
    if d.strategy.nunique() < 2:
        return [("p", "One-way ANOVA: needs at least two strategies with measured trials.")]
    t = stats.anova_one_way(d, "distance")
    rows = [["source", "sum of squares", "df", "F", "p"]]
    for name, r in t.iterrows():
        rows.append([name, f"{r.sum_sq:.2f}", f"{r.df:g}", "-" if not np.isfinite(r.F) else f"{r.F:.2f}", fmt_p(r.p)])
    return [("p", f"One-way ANOVA of the Levenshtein distance across strategies (Sec. 5.2; statsmodels ols + "
                  f"anova_lm, model {t.attrs['model']}), {d.strategy.nunique()} strategies, {len(d)} trials."),
            ("table", rows)]


def claims_table(d: pd.DataFrame | None) -> list[list[str]]:
    rows = [["section", "claim (paper)", "test", "verdict", "p", "detail"]]
    for c in jc.CLAIMS:
        v = jc.evaluate(c, d)
        rows.append([c.section, c.text, c.test, v.verdict, fmt_p(v.p), v.detail])
    return rows


def section(jd: Johansson, slug: str = "johansson") -> list:
    """The report's blocks for the selection's Johansson trials."""
    t, d = jd.trials, jd.data
    doc: list = [("h", 2, "Johansson's task (Sec. 5.2-5.3, Fig. 8)")]
    limits = sorted(t.limit_s.astype(float).unique())
    cond = [f"{name} {', '.join(f'{v:g}' for v in sorted(t[col].astype(float).unique()))}{unit}"
            for name, col, unit in (("threshold", "threshold_cm", " cm"), ("noise", "noise", ""))
            if col in t] + (["FoV " + ", ".join(sorted({f"{h:g}x{v:g}" for h, v in zip(t.fov_h, t.fov_v)}))]
                            if "fov_h" in t else [])
    doc.append(("p", f"{len(t)} Johansson trials: {len(d)} measured, {int((t.status != 'completed').sum())} failed "
                     f"(listed below, not used), {int((t.measured & (t.completed == 0)).sum())} measured that did not "
                     f"replace the bar within the trial's limit ({', '.join(f'{x:g} s' for x in limits)}). "
                     + (f"Conditions: {'; '.join(cond)} (Sec. 5.2: 1.0 cm, noise 1.0, 60x40). " if cond else "")
                     + "Sequences "
                     f"merge consecutive repeats (ggbo -> gbo) before the distance to {HUMAN_SEQUENCE} is taken; the "
                     "raw distance keeps every fixation (docs/choices.md). A trial that did not finish the task has "
                     "its whole limit as its duration (a lower bound; '>=' marks a median that is one)."))
    bad = t[t.status != "completed"]
    if len(bad):
        rows = [["trial", "strategy", "seed", "status", "error"]]
        rows += [[r.trial_id, NAMES.get(r.strategy, r.strategy), str(r.seed), r.status, (r.error or "")[:160]]
                 for r in bad.itertuples()]
        doc += [("h", 3, f"Failed Johansson trials ({len(bad)})"), ("table", rows)]
    unmeasured = t[(t.status == "completed") & ~t.measured]
    if len(unmeasured):
        doc.append(("p", f"{len(unmeasured)} completed trial(s) have no row in the store's johansson table "
                         "(stored by a gazelab without the Johansson measures); not used."))
    if len(d):
        doc.append(("fig", f"fig-{slug}-fixations.png", profile_figure(jd),
                    "Fig. 8b-f: probability of fixating each landmark across the action phases, per strategy; "
                    f"phases at the strategy's median durations, bins of about {BIN_S:g} s within each phase; "
                    "dotted lines: phase boundaries (the last, unlabelled when narrow, is the reset). A trial contributes to the phases it finished (a reach "
                    "that never grasped is in none)."))
        doc.append(("fig", f"fig-{slug}-distance.png", distance_figure(jd),
                    f"Fig. 8g: Levenshtein distance of the merged fixation sequence to {HUMAN_SEQUENCE}, mean and "
                    "t-based 95% CI per strategy."))
        doc += [("h", 3, "Fixations, task durations and distances, beside the paper's"), ("table", summary_table(jd)),
                ("p", "Paper's values in parentheses (Sec. 5.2). 'gaze-action order': of the trials that finished "
                      "the task, those in which the grasp site, bar tip, target and support are each fixated most "
                      "(share of the phase's time) in reach, load & lift, target switch and replace & unload "
                      "respectively, the phases whose actions are directed at them. 'first-visit order': trials "
                      "whose fixations first reach the landmarks in the order g, b, o, t, s, as gbotos does.")]
        doc += [("h", 3, "Median phase durations (s; trials reaching the phase)"), ("table", phase_table(jd))]
        doc += [("h", 3, "ANOVA")] + anova_rows(jd)
    doc += [("h", 3, "The paper's claims (Sec. 5.2-5.3)"), ("table", claims_table(d if len(d) else None))]
    return doc
