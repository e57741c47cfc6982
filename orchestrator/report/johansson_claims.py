"""The paper's claims about Johansson's task (Sec. 5.2, 5.3) as data, and their verdicts on measured trials.

The pattern of orchestrator.report.claims: a `Claim` names where the paper says it, its words, how it
is tested, and a predicate of the measured trials (one row per trial: strategy, sequence,
distance, fixations, task duration, completed, phases, fixation_log; orchestrator.report.johansson.
frame) that returns a `claims.Verdict` -- holds, does not hold, not significant, no data -- with
the same rules: a claim of several comparisons holds only if every one goes its way at its level
(p = the largest), does not hold if one goes the other way at p < .05 (p = the smallest of those).

What the tests measure (docs/choices.md, "Johansson's task"):
* the human order of gaze and actions: in a trial that finished the task, each of g, b, t, s has
  its highest fixation probability in the phase whose action is directed at it (reach, load &
  lift, target switch, replace & unload); a strategy "reproduces" it when more than half of its
  finished trials do (two-sided binomial test against 1/2), one "does not" when fewer than half;
* the human sequence order: the order in which a trial's fixations first reach the five
  landmarks is that of gbotos (g, b, o, t, s), in more than half of the trials (binomial);
* distances: two-tailed unpaired Student t-tests of the Levenshtein distances, one per pair;
* fixations and task durations: two-sided Mann-Whitney U tests (the paper gives medians), the
  direction by the common-language effect (P(a < b) - 1/2); a trial that did not finish the task
  counts as taking its whole limit (a lower bound, so it ranks last);
* against the humans' medians (16 fixations, 7.8 s): the one-sample Wilcoxon signed-rank test.
No threshold here is set from the measured data.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Callable

import numpy as np
import pandas as pd
from scipy import stats as sps

from orchestrator.report import stats
from orchestrator.report.claims import ALPHA, FAILS, HOLDS, NAMES, NO_DATA, NOT_SIGNIFICANT, Verdict, _combine, _p, fmt_p

HUMAN_ORDER = "gbots"          # the order in which "gbotos" first visits the five landmarks
LANDMARK_LETTERS = "gbots"
HUMAN_MEDIAN_FIXATIONS = 16    # Sec. 5.2: humans, median fixations per trial ...
HUMAN_MEDIAN_DURATION_S = 7.8  # ... and median task duration
# which landmark each action phase's closing contact is directed to (Fig. 7a: grasp contact at
# the end of reach, target contact at the end of target switch, release on the support)
CONTACT_LANDMARK = {"reach": "g", "target_switch": "t", "replace_unload": "s"}
# the phase in which the human sequence gbotos fixates each landmark once (the obstacle twice, so
# it is left out): the grasp site for the reach, the tip for the lift, the target for the switch,
# the support for the replace (Sec. 5, Johansson et al. 2001: gaze leads each action to its landmark)
HUMAN_PHASE = {"g": "reach", "b": "load_lift", "t": "target_switch", "s": "replace_unload"}
TASK_PHASES = ("reach", "load_lift", "target_switch", "replace_unload")
MODELS, BASELINES = ("rug", "ru"), ("unc", "random", "roundrobin")


@dataclass(frozen=True)
class Claim:
    section: str
    text: str
    test: str
    evaluate: Callable[[pd.DataFrame], Verdict]


def _name(s):
    return NAMES.get(s, s)


def first_visits(sequence: str, letters: str = LANDMARK_LETTERS) -> str:
    """The landmarks in the order of their first fixation: 'ggboobts' -> 'gbots'."""
    out = ""
    for c in sequence or "":
        if c in letters and c not in out:
            out += c
    return out


def in_human_order(sequence: str) -> bool:
    return first_visits(sequence) == HUMAN_ORDER


def gaze_leads(phases: dict, fixation_log: list) -> bool | None:
    """Every contact of Fig. 7a (grasp, target, release) comes after its landmark was fixated in
    the phase it closes; None if the trial lacks one of those phases."""
    for phase, letter in CONTACT_LANDMARK.items():
        span = (phases or {}).get(phase)
        if not span:
            return None
        start, end = span
        if not any(lm == letter and t0 < end and t1 > start for t0, t1, lm in fixation_log or []):
            return False
    return True


def phase_ordering(phases: dict, fixation_log: list) -> bool | None:
    """Gaze and actions in the human order: each of g, b, t, s has its highest fixation probability
    (the share of the phase's time spent fixating it) in its phase of HUMAN_PHASE, strictly above
    the other task phases (reset is not one); None if the trial did not finish the four."""
    phases = phases or {}
    if not all(k in phases for k in TASK_PHASES):
        return None
    for letter, want in HUMAN_PHASE.items():
        prob = {}
        for k in TASK_PHASES:
            a, b = phases[k]
            covered = sum(max(0.0, min(t1, b) - max(t0, a)) for t0, t1, lm in fixation_log or [] if lm == letter)
            prob[k] = covered / (b - a) if b > a else 0.0
        if not prob[want] > max(v for k, v in prob.items() if k != want):
            return False
    return True


def _verdict(comps, alpha, what) -> Verdict:
    """claims._combine, with the comparisons named also when the claim holds."""
    v = _combine(comps, alpha, what)
    if v.verdict == HOLDS:
        return Verdict(HOLDS, v.p, v.detail + ": " + "; ".join(lbl for lbl, _, _ in comps))
    return v


def _missing(d: pd.DataFrame, strategies, n=2) -> Verdict | None:
    gone = [_name(s) for s in strategies if s not in set(d.strategy)]
    if gone:
        return Verdict(NO_DATA, None, "not in the store: " + ", ".join(gone))
    small = [_name(s) for s in strategies if (d.strategy == s).sum() < n]
    if small:
        return Verdict(NO_DATA, None, f"fewer than {n} measured trials: " + ", ".join(small))
    return None


def durations(d: pd.DataFrame) -> pd.Series:
    """Task durations, a trial that did not finish the task at its limit (a lower bound)."""
    return pd.Series(np.where(d.completed.astype(bool) & d.duration_s.notna(), d.duration_s.astype(float),
                              d.limit_s.astype(float)), index=d.index)


def _share_test(d, strategies, predicate, majority: bool, what: str) -> Verdict:
    """The share of each strategy's trials for which predicate(row) is true, against 1/2
    (two-sided binomial test); majority=True claims it is above 1/2, False below."""
    miss = _missing(d, strategies)
    if miss:
        return miss
    comps = []
    for s in strategies:
        g = d[d.strategy == s]
        hits = [predicate(r) for r in g.itertuples()]
        hits = [h for h in hits if h is not None]
        if len(hits) < 2:
            return Verdict(NO_DATA, None, f"{_name(s)}: fewer than 2 trials with the phases the test needs")
        k, n = int(sum(hits)), len(hits)
        p = sps.binomtest(k, n, 0.5).pvalue
        eff = (k / n - 0.5) * (1 if majority else -1)
        comps.append((f"{_name(s)} {k}/{n} (p={fmt_p(p)})", eff, p))
    return _verdict(comps, ALPHA, what)


def human_order(strategies, majority: bool) -> Callable[[pd.DataFrame], Verdict]:
    """More (majority) or fewer than half of each strategy's trials first fixate the landmarks in the human order."""
    return lambda d: _share_test(d, strategies, lambda r: in_human_order(r.sequence), majority,
                                 "in the human order in " + ("most" if majority else "few") + " trials at p<0.05")


def ordering(strategies, majority: bool) -> Callable[[pd.DataFrame], Verdict]:
    """More (majority) or fewer than half of each strategy's finished trials have gaze and actions in the human order."""
    return lambda d: _share_test(d, strategies, lambda r: phase_ordering(r.phases, r.fixation_log), majority,
                                 "in the human order of gaze and actions in " + ("most" if majority else "few")
                                 + " finished trials at p<0.05")


def leads(strategies) -> Callable[[pd.DataFrame], Verdict]:
    return lambda d: _share_test(d, strategies, lambda r: gaze_leads(r.phases, r.fixation_log), True,
                                 "gaze before contact in most trials at p<0.05")


def _mwu(a, b):
    """(P(a < b) - 1/2, two-sided p) of the Mann-Whitney U test."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = sps.mannwhitneyu(a, b, alternative="two-sided")
    return 0.5 - float(r.statistic) / (len(a) * len(b)), float(r.pvalue)


def lower(measure: str, winners, others) -> Callable[[pd.DataFrame], Verdict]:
    """Each winner's `measure` is lower than each other's: distance by t-test (mean), fixations
    and duration by Mann-Whitney (median)."""
    def evaluate(d):
        miss = _missing(d, [*winners, *others])
        if miss:
            return miss
        comps = []
        for w in winners:
            for o in others:
                a, b = _values(d, w, measure), _values(d, o, measure)
                if measure == "distance":
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore")
                        r = sps.ttest_ind(a, b)
                    eff, p = float(b.mean() - a.mean()), float(r.pvalue)
                    label = f"{_name(w)} {a.mean():.2f} vs {_name(o)} {b.mean():.2f} (p={fmt_p(p)})"
                else:
                    eff, p = _mwu(a, b)
                    f = "{:.1f} s" if measure == "duration" else "{:g}"
                    label = (f"{_name(w)} {f.format(np.median(a))} vs {_name(o)} {f.format(np.median(b))} "
                             f"(p={fmt_p(p)})")
                comps.append((label, eff if np.isfinite(eff) else 0.0, p))
        return _verdict(comps, ALPHA, "lower at p<0.05")
    return evaluate


def _values(d, s, measure) -> np.ndarray:
    g = d[d.strategy == s]
    if measure == "duration":
        return durations(g).to_numpy(float)
    return g[measure].to_numpy(float)


def same(a: str, b: str, measures=("distance", "fixations", "duration")) -> Callable[[pd.DataFrame], Verdict]:
    """a and b do not differ significantly (p >= .05) in any of the measures."""
    def evaluate(d):
        miss = _missing(d, [a, b])
        if miss:
            return miss
        parts, ps = [], []
        for m in measures:
            x, y = _values(d, a, m), _values(d, b, m)
            if m == "distance":
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    p = _p(sps.ttest_ind(x, y).pvalue)
            else:
                p = _p(_mwu(x, y)[1])
            parts.append(f"{m} p={fmt_p(p)}")
            ps.append(p)
        ga, gb = (d[d.strategy == s].drop_duplicates("seed").set_index("seed") for s in (a, b))
        both = ga.index.intersection(gb.index)
        ident = int((ga.loc[both, "sequence"] == gb.loc[both, "sequence"]).sum()) if len(both) else 0
        detail = ", ".join(parts) + f"; identical sequences on {ident} of {len(both)} shared seeds"
        sig = [p for p in ps if p < ALPHA]
        if sig:
            return Verdict(FAILS, min(sig), "significant: " + detail)
        return Verdict(HOLDS, min(ps), "no difference significant at p<0.05 (p = the smallest): " + detail)
    return evaluate


def against_humans(measure: str, strategies, direction: int, human: float) -> Callable[[pd.DataFrame], Verdict]:
    """Each strategy's `measure` differs from the humans' median in `direction` (+1 above, -1
    below): one-sample Wilcoxon signed-rank test of the values minus the humans' median."""
    def evaluate(d):
        miss = _missing(d, strategies)
        if miss:
            return miss
        comps = []
        for s in strategies:
            x = _values(d, s, measure) - human
            med = float(np.median(x))
            if np.all(x == 0):
                p = 1.0
            else:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    p = float(sps.wilcoxon(x).pvalue)
            comps.append((f"{_name(s)} median {med + human:.3g} vs {human:g} (p={fmt_p(p)})", direction * med, p))
        return _verdict(comps, ALPHA, ("above" if direction > 0 else "below") + " the humans' at p<0.05")
    return evaluate


def anova_claim(alpha: float = 1e-4) -> Callable[[pd.DataFrame], Verdict]:
    def evaluate(d):
        miss = _missing(d, [*MODELS, *BASELINES])
        if miss:
            return miss
        t = stats.anova_one_way(d, "distance")
        p = _p(t.loc["strategy", "p"])
        detail = f"F={t.loc['strategy', 'F']:.2f}, p={fmt_p(p)}"
        return Verdict(HOLDS, p, detail) if p < alpha else Verdict(NOT_SIGNIFICANT, p, detail + f" (not < {alpha:g})")
    return evaluate


def landmark_share(strategy: str, letter: str, below: float) -> Callable[[pd.DataFrame], Verdict]:
    """The strategy's per-trial share of fixations on `letter` is below `below` (one-sample t-test)."""
    def evaluate(d):
        miss = _missing(d, [strategy])
        if miss:
            return miss
        g = d[(d.strategy == strategy) & (d.sequence_raw.str.len() > 0)]
        if len(g) < 2:
            return Verdict(NO_DATA, None, f"fewer than 2 trials of {_name(strategy)} with fixations")
        share = g.sequence_raw.map(lambda q: q.count(letter) / len(q)).to_numpy(float)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            p = float(sps.ttest_1samp(share, below).pvalue) if share.std() > 0 else (0.0 if share[0] != below else 1.0)
        same = "" if share.std() > 0 else f", the same in all {len(share)} trials (no variance: p taken as 0)"
        return _verdict([(f"{_name(strategy)} mean share {share.mean():.2f} vs {below:.2f} (p={fmt_p(p)}){same}",
                          below - share.mean(), p)], ALPHA, f"below {below:.2f} at p<0.05")
    return evaluate


def uniform(strategy: str) -> Callable[[pd.DataFrame], Verdict]:
    """The strategy's fixations, pooled, do not depart from uniform over the five landmarks
    (chi-square goodness of fit, p >= .05)."""
    def evaluate(d):
        miss = _missing(d, [strategy])
        if miss:
            return miss
        raw = "".join(d[d.strategy == strategy].sequence_raw)
        counts = np.array([raw.count(c) for c in LANDMARK_LETTERS], float)
        if counts.sum() < 5 * len(LANDMARK_LETTERS):
            return Verdict(NO_DATA, None, f"{int(counts.sum())} fixations: fewer than 5 per landmark expected")
        p = float(sps.chisquare(counts).pvalue)
        detail = ", ".join(f"{c} {int(n)}" for c, n in zip(LANDMARK_LETTERS, counts)) + f" (chi-square p={fmt_p(p)})"
        return Verdict(HOLDS, p, detail) if p >= ALPHA else Verdict(FAILS, p, "not uniform: " + detail)
    return evaluate


_MW = "two-sided Mann-Whitney U per pair (6 pairs), all must hold (IUT: p = max)"
CLAIMS: tuple[Claim, ...] = (
    Claim("5.2", "RUG and RU produce the same relative ordering of gaze and actions as the human data",
          "share of finished trials in which g, b, t, s are each fixated most (share of the phase's time) in reach, "
          "load & lift, target switch, replace & unload respectively > 1/2, two-sided binomial test, both strategies",
          ordering(MODELS, True)),
    Claim("5.2", "The rest of the gaze schemes (Unc, Random, Round Robin) do not reproduce the human data",
          "the same share < 1/2, two-sided binomial test, each", ordering(BASELINES, False)),
    Claim("5.2", "RUG and RU fixate the landmarks in the human order gbotos",
          "share of trials whose fixations first reach the landmarks in the order g, b, o, t, s (as gbotos) > 1/2, "
          "two-sided binomial test, both strategies", human_order(MODELS, True)),
    Claim("5.2", "Levenshtein distance to gbotos close to zero for RUG and RU: lower than Unc, Random, Round Robin",
          "two-tailed unpaired t-test per pair (6 pairs), IUT", lower("distance", MODELS, BASELINES)),
    Claim("5.2", "The differences in Levenshtein distance are statistically significant at p < .0001 (one-way ANOVA)",
          "statsmodels ols + anova_lm, distance ~ strategy, the five strategies", anova_claim()),
    Claim("5.2", "RUG and RU make fewer fixations per trial (medians 8, 8.5) than Unc, Random, Round Robin (22, 24, 23.5)",
          _MW, lower("fixations", MODELS, BASELINES)),
    Claim("5.2", "RUG and RU finish the task sooner (medians 42.7, 42.5 s) than Unc, Random, Round Robin (59.5, 59.1, 50 s)",
          _MW + "; a trial not finished counts as its whole limit", lower("duration", MODELS, BASELINES)),
    Claim("5.3", "RUG and RU necessarily behave the same in this task (one arm: no gaze allocation problem)",
          "no significant difference (p >= .05) in distance (t-test), fixations, duration (Mann-Whitney)",
          same("rug", "ru")),
    Claim("5.3", "The grasping contact occurs after the grasp site has been fixated, and the same for the rest of "
                 "the events (RUG, RU)",
          "share of trials fixating g during reach, t during target switch, s during replace & unload > 1/2, "
          "binomial test", leads(MODELS)),
    Claim("5.3", "The robot performs fewer fixations per trial than the humans (RUG/RU median 8 vs 16)",
          "one-sample Wilcoxon signed-rank test against 16, RUG and RU",
          against_humans("fixations", MODELS, -1, HUMAN_MEDIAN_FIXATIONS)),
    Claim("5.3", "The robot is slower than the humans (median task duration 42.6 s vs 7.8 s)",
          "one-sample Wilcoxon signed-rank test against 7.8 s, RUG and RU",
          against_humans("duration", MODELS, +1, HUMAN_MEDIAN_DURATION_S)),
    Claim("5.3", "Unc: the probability of fixating the obstacle is small",
          "Unc's per-trial share of fixations on o below 1/5 (uniform), one-sample t-test", landmark_share("unc", "o", 0.2)),
    Claim("5.3", "Random: the likelihood of fixating some landmark has almost uniform probability",
          "chi-square goodness of fit of Random's fixations over g, b, o, t, s to uniform, p >= .05", uniform("random")),
)


def evaluate(claim: Claim, d: pd.DataFrame | None) -> Verdict:
    """The claim's verdict on the measured Johansson trials (None or empty: no data)."""
    if d is None or d.empty:
        return Verdict(NO_DATA, None, "no measured Johansson trials in the store")
    return claim.evaluate(d)


__all__ = ["CLAIMS", "Claim", "evaluate", "first_visits", "in_human_order", "gaze_leads", "durations",
           "HOLDS", "FAILS", "NOT_SIGNIFICANT", "NO_DATA"]
