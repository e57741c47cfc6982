"""The paper's claims of Sec. 4.1.1, 4.2.1 and 4.3.1 as data, and their verdicts on measured trials.

A `Claim` names its experiment, the paper's words, how it is tested, and a predicate: a
function of the experiment's data frame (orchestrator.report.stats) that returns a `Verdict`:

* holds           -- every comparison goes the claimed way and is significant at the claim's level;
* does not hold   -- some comparison goes the other way and is significant (p < .05);
* not significant -- neither;
* no data         -- a strategy or value the claim names is not in the store, or a cell has < 2 trials.

A claim made of several comparisons ("RUG outperforms all others at 0.5-2.0 cm") holds only if
every one does: its p-value is the largest of theirs (the intersection-union test). When it
does not hold, the p-value is the smallest among the comparisons that contradict it. Claims of
"no significant difference" hold when p >= .05 and do not hold otherwise. The oracle is not a
strategy of the paper and takes part in no claim.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import pandas as pd

from orchestrator.report import stats

HOLDS, FAILS, NOT_SIGNIFICANT, NO_DATA = "holds", "does not hold", "not significant", "no data"
ALPHA = 0.05
PAPER_STRATEGIES = ("unc", "ru", "rug", "random", "roundrobin")
NAMES = {"unc": "Unc", "ru": "RU", "rug": "RUG", "random": "Random", "roundrobin": "Round Robin", "oracle": "Oracle"}

# the paper's grids (Sec. 4.1.1, 4.2.1, 4.3) as value labels
THRESHOLDS = ("0.5", "1", "1.5", "2", "2.5", "3")
NOISES = ("1", "1.5", "2", "2.5")
FOVS = ("60x40", "50x35", "40x30", "35x25", "25x20")


@dataclass(frozen=True)
class Verdict:
    verdict: str
    p: float | None
    detail: str


@dataclass(frozen=True)
class Claim:
    experiment: str            # sensitivity | noise | fov
    section: str               # where the paper says it
    text: str                  # the paper's words (quoted or closely paraphrased)
    test: str                  # how it is measured
    evaluate: Callable[[pd.DataFrame], Verdict]


def _name(s):
    return NAMES.get(s, s)


def _missing(df: pd.DataFrame, strategies, values) -> Verdict | None:
    gone = [_name(s) for s in strategies if s not in set(df.strategy)]
    gone += [v for v in values if v not in set(df.value)]
    if gone:
        return Verdict(NO_DATA, None, "not in the store: " + ", ".join(gone))
    small = [f"{_name(s)} at {v}" for s in strategies for v in values
             if ((df.strategy == s) & (df.value == v)).sum() < 2]
    if small:
        return Verdict(NO_DATA, None, "fewer than 2 trials: " + ", ".join(small[:4]) + (" ..." if len(small) > 4 else ""))
    return None


def _p(p):
    return 1.0 if p is None or not np.isfinite(p) else float(p)


def _listing(labels, most=4):
    labels = list(labels)
    more = f" and {len(labels) - most} more" if len(labels) > most else ""
    return ", ".join(labels[:most]) + more


def _combine(comparisons, alpha, what):
    """comparisons: (label, signed effect in the claimed direction, p). The IUT verdict."""
    against = [(lbl, p) for lbl, eff, p in comparisons if eff < 0 and _p(p) < ALPHA]
    if against:
        p = min(p for _, p in against)
        return Verdict(FAILS, p, f"significantly the other way: {_listing(l for l, _ in against)}")
    weak = [lbl for lbl, eff, p in comparisons if not (eff > 0 and _p(p) < alpha)]
    p = max(_p(p) for _, _, p in comparisons)
    if weak:
        return Verdict(NOT_SIGNIFICANT, p, f"not {what} ({len(weak)} of {len(comparisons)}): {_listing(weak)}")
    return Verdict(HOLDS, p, f"all {len(comparisons)} comparison(s) {what}")


def outperforms(a: str, others, values, alpha: float = ALPHA) -> Callable[[pd.DataFrame], Verdict]:
    """a's mean is higher than each other's at each value, by a two-tailed t-test at `alpha`."""
    def evaluate(df):
        miss = _missing(df, [a, *others], values)
        if miss:
            return miss
        comps = []
        for t in stats.ttests_against(df, a, list(others), list(values)):
            comps.append((f"{_name(t.b)} at {t.value} ({t.mean_a:.2f} vs {t.mean_b:.2f}, p={fmt_p(t.p)})",
                          t.difference, t.p))
        return _combine(comps, alpha, f"higher at p<{alpha:g}")
    return evaluate


def differs(a: str, others, values, alpha: float) -> Callable[[pd.DataFrame], Verdict]:
    """a differs from each other at each value (either way), two-tailed t-test at `alpha`."""
    def evaluate(df):
        miss = _missing(df, [a, *others], values)
        if miss:
            return miss
        comps = [(f"{_name(t.b)} at {t.value} (p={fmt_p(t.p)})", abs(t.difference) if t.difference else 0.0, t.p)
                 for t in stats.ttests_against(df, a, list(others), list(values))]
        return _combine(comps, alpha, f"different at p<{alpha:g}")
    return evaluate


def no_difference(a: str, others, values) -> Callable[[pd.DataFrame], Verdict]:
    """a does not differ significantly (p >= .05) from any other at any value."""
    def evaluate(df):
        miss = _missing(df, [a, *others], values)
        if miss:
            return miss
        ts = stats.ttests_against(df, a, list(others), list(values))
        sig = [t for t in ts if _p(t.p) < ALPHA]
        if sig:
            return Verdict(FAILS, min(t.p for t in sig),
                           "significant: " + _listing(f"{_name(t.b)} at {t.value} (p={fmt_p(t.p)})" for t in sig))
        return Verdict(HOLDS, min(_p(t.p) for t in ts), f"no difference significant at p<{ALPHA:g} (p = the smallest)")
    return evaluate


def no_better(a: str, others, values) -> Callable[[pd.DataFrame], Verdict]:
    """'In general no better': a's strategy effect in the two-way ANOVA of a and one other
    (strategy x value, all values) is not significantly in a's favour, for each other. The
    p-value is that of the comparison most against the claim (a higher, smallest p)."""
    def evaluate(df):
        miss = _missing(df, [a, *others], values)
        if miss:
            return miss
        higher, lines = [], []
        for o in others:
            d = df[df.strategy.isin([a, o]) & df.value.isin(values)]
            p = _p(stats.anova_two_way(d).loc["strategy", "p"])
            diff = d[d.strategy == a].placed.mean() - d[d.strategy == o].placed.mean()
            lines.append(f"{_name(o)} ({diff:+.2f}, p={fmt_p(p)})")
            if diff > 0:
                higher.append(p)
        if higher and min(higher) < ALPHA:
            return Verdict(FAILS, min(higher), "significantly better than: " + ", ".join(lines))
        return Verdict(HOLDS, min(higher) if higher else None, f"{_name(a)} minus each: " + ", ".join(lines))
    return evaluate


def declines(direction: int, values) -> Callable[[pd.DataFrame], Verdict]:
    """Every paper strategy's score moves with x in `direction` (+1: falls as x falls), by
    Spearman's rank correlation over its trials at `values`."""
    def evaluate(df):
        miss = _missing(df, PAPER_STRATEGIES, values)
        if miss:
            return miss
        d = df[df.value.isin(values)]
        comps = []
        for s in PAPER_STRATEGIES:
            rho, p = stats.trend(d, s)
            comps.append((f"{_name(s)} (rho={rho:+.2f}, p={fmt_p(p)})", direction * (0 if np.isnan(rho) else rho), p))
        return _combine(comps, ALPHA, "trending the claimed way at p<0.05")
    return evaluate


def most_robust(winners, others, values) -> Callable[[pd.DataFrame], Verdict]:
    """Each winner's robustness (mean proportion of its best case over `values`) exceeds each
    other's; p from the bootstrap of the difference (orchestrator.report.stats.robustness_difference).
    A strategy placing nothing at any value has no best case: no data if it is a winner, else
    it is left out of the comparisons (and named)."""
    def evaluate(df):
        miss = _missing(df, [*winners, *others], values)
        if miss:
            return miss
        r = {s: stats.robustness(df, s, list(values)) for s in (*winners, *others)}
        flat = [s for s, v in r.items() if not np.isfinite(v)]
        if any(w in flat for w in winners) or all(o in flat for o in others):
            return Verdict(NO_DATA, None, f"places nothing at any value, no best case: {', '.join(map(_name, flat))}")
        comps = []
        for w in winners:
            for o in others:
                if o not in flat:
                    diff, p = stats.robustness_difference(df, w, o, list(values))
                    comps.append((f"{_name(w)} {r[w]:.2f} vs {_name(o)} {r[o]:.2f} (p={fmt_p(p)})", diff, p))
        v = _combine(comps, ALPHA, "more robust at p<0.05")
        if flat:
            v = Verdict(v.verdict, v.p, v.detail + f"; left out, placing nothing at any value: {', '.join(map(_name, flat))}")
        return v
    return evaluate


def anova_both(values, alpha: float = 1e-4) -> Callable[[pd.DataFrame], Verdict]:
    """The two-way ANOVA (paper strategies x values): both main effects significant at alpha."""
    def evaluate(df):
        miss = _missing(df, PAPER_STRATEGIES, values)
        if miss:
            return miss
        d = df[df.strategy.isin(PAPER_STRATEGIES) & df.value.isin(values)]
        t = stats.anova_two_way(d)
        ps = {f: _p(t.loc[f, "p"]) for f in ("strategy", "value")}
        detail = f"strategy p={fmt_p(ps['strategy'])}, value p={fmt_p(ps['value'])}"
        if max(ps.values()) < alpha:
            return Verdict(HOLDS, max(ps.values()), detail)
        return Verdict(NOT_SIGNIFICANT, max(ps.values()), detail + f" (not both < {alpha:g})")
    return evaluate


def fmt_p(p) -> str:
    if p is None or not np.isfinite(p):
        return "-"
    if p < 1e-4:
        return f"{p:.1e}"
    return f"{p:.4f}" if p < 0.01 else f"{p:.3f}"


_OTHERS = ("unc", "ru", "random", "roundrobin")
_RUG_OTHERS = [s for s in PAPER_STRATEGIES if s != "rug"]
_BELOW_RU = ("unc", "random", "roundrobin")
_T = "two-tailed unpaired t-test per value, all must hold (IUT: p = max)"
_R = "robustness = mean over values of mean/best mean; bootstrap of the difference (cells resampled)"

CLAIMS: tuple[Claim, ...] = (
    # -- Sec. 4.1.1: reach/grasp sensitivity ------------------------------------------------
    Claim("sensitivity", "4.1.1", "The task performance of all gaze strategies drops as the threshold gets smaller",
          "Spearman rho of placed with threshold > 0 for every strategy, p<.05", declines(+1, THRESHOLDS)),
    Claim("sensitivity", "4.1.1", "RUG outperforms all other schemes, except at 2.5 and 3.0 cm (i.e. at 0.5-2.0 cm)",
          _T + ", p<.05", outperforms("rug", _RUG_OTHERS, THRESHOLDS[:4])),
    Claim("sensitivity", "4.1.1", "At 2.5 and 3.0 cm the Unc strategy performs better than RUG",
          _T + ", p<.05", outperforms("unc", ["rug"], THRESHOLDS[4:])),
    Claim("sensitivity", "4.1.1", "RU performs better than Unc at 0.5 and 1.0 cm",
          _T + ", p<.05", outperforms("ru", ["unc"], THRESHOLDS[:2])),
    Claim("sensitivity", "4.1.1", "In general RU is no better than Random and Round Robin",
          "two-way ANOVA of RU and each (strategy x threshold): RU's strategy effect not significantly positive",
          no_better("ru", ["random", "roundrobin"], THRESHOLDS)),
    Claim("sensitivity", "4.1.1", "RUG is the most robust to changes in the threshold (proportion of best case)",
          _R, most_robust(["rug"], _RUG_OTHERS, THRESHOLDS)),
    Claim("sensitivity", "4.1.1", "Two-way ANOVA (threshold x strategy): both factors significant at p < .0001",
          "statsmodels ols + anova_lm typ 2, the five strategies", anova_both(THRESHOLDS)),
    Claim("sensitivity", "4.1.1", "RUG vs each strategy at 0.5, 1.0, 1.5 cm: differences significant at p < .0001",
          _T + ", either direction, p<.0001", differs("rug", _RUG_OTHERS, THRESHOLDS[:3], 1e-4)),
    Claim("sensitivity", "4.1.1", "At 2.0 cm RUG is not statistically significant against Unc",
          "two-tailed unpaired t-test, p >= .05", no_difference("rug", ["unc"], THRESHOLDS[3:4])),
    Claim("sensitivity", "4.1.1", "At 2.5 and 3.0 cm RUG differs significantly from RU (p < .002)",
          _T + ", either direction, p<.002", differs("rug", ["ru"], THRESHOLDS[4:], 0.002)),
    Claim("sensitivity", "4.1.1", "At 2.5 and 3.0 cm RUG differs from no strategy but RU",
          "two-tailed unpaired t-tests, all p >= .05", no_difference("rug", _BELOW_RU, THRESHOLDS[4:])),
    # -- Sec. 4.2.1: observation noise ------------------------------------------------------
    Claim("noise", "4.2.1", "The task performance of all gaze schemes decreases as observation noise accrues",
          "Spearman rho of placed with the noise factor < 0 for every strategy, p<.05", declines(-1, NOISES)),
    Claim("noise", "4.2.1", "RUG outperforms all other schemes (at every noise factor)",
          _T + ", p<.05", outperforms("rug", _RUG_OTHERS, NOISES)),
    Claim("noise", "4.2.1", "The second best is RU (above Unc, Random, Round Robin at every noise factor)",
          _T + ", p<.05", outperforms("ru", _BELOW_RU, NOISES)),
    Claim("noise", "4.2.1", "RU is the most robust to changes in observation noise",
          _R, most_robust(["ru"], [s for s in PAPER_STRATEGIES if s != "ru"], NOISES)),
    Claim("noise", "4.2.1", "... followed by RUG (more robust than Unc, Random, Round Robin)",
          _R, most_robust(["rug"], _BELOW_RU, NOISES)),
    Claim("noise", "4.2.1", "Two-way ANOVA (noise x strategy): both factors significant at p < .0001",
          "statsmodels ols + anova_lm typ 2, the five strategies", anova_both(NOISES)),
    Claim("noise", "4.2.1", "RUG vs each strategy: all differences significant at p < .0001",
          _T + ", either direction, p<.0001", differs("rug", _RUG_OTHERS, NOISES, 1e-4)),
    # -- Sec. 4.3.1: field of view ----------------------------------------------------------
    Claim("fov", "4.3.1", "Task performance drops for all gaze schemes as the FoV narrows",
          "Spearman rho of placed with the horizontal FoV > 0 for every strategy, p<.05", declines(+1, FOVS)),
    Claim("fov", "4.3.1", "RUG outperforms all other strategies (at every FoV)",
          _T + ", p<.05", outperforms("rug", _RUG_OTHERS, FOVS)),
    Claim("fov", "4.3.1", "The second best is RU (above Unc, Random, Round Robin at every FoV)",
          _T + ", p<.05", outperforms("ru", _BELOW_RU, FOVS)),
    Claim("fov", "4.3.1", "Round Robin and RUG are the most robust to changes in the FoV",
          _R, most_robust(["roundrobin", "rug"], ["unc", "ru", "random"], FOVS)),
    Claim("fov", "4.3.1", "Two-way ANOVA (FoV x strategy): both factors significant at p < .0001",
          "statsmodels ols + anova_lm typ 2, the five strategies", anova_both(FOVS)),
    Claim("fov", "4.3.1", "RUG vs each strategy: all differences significant at p < .0001",
          _T + ", either direction, p<.0001", differs("rug", _RUG_OTHERS, FOVS, 1e-4)),
)


def claims_for(experiment: str) -> list[Claim]:
    return [c for c in CLAIMS if c.experiment == experiment]


def evaluate(claim: Claim, df: pd.DataFrame | None) -> Verdict:
    """The claim's verdict on an experiment's trials (None: the experiment is not in the store)."""
    if df is None or df.empty:
        return Verdict(NO_DATA, None, f"no {claim.experiment} experiment in the store")
    return claim.evaluate(df[df.strategy != "oracle"])
