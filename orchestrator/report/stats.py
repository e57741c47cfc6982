"""The statistics of the paper's experiments (Sec. 4): pure functions of a data frame of trials.

A data frame has one row per completed trial: `strategy`, `value` (the varied variable's label,
e.g. "1.5" cm or "60x40"), `x` (a number that orders the values: the threshold, the noise
factor, the horizontal FoV angle) and `placed` (objects placed). The statistics come from
scipy and statsmodels; this module only selects the data and names the results.

* cell means with t-based 95% confidence intervals (Sec. 4: "error bars ... 95% confidence
  intervals");
* each strategy's proportion of its own best case (the lower graphs of Fig. 4b, 5b, 6b): the
  mean at a value over the strategy's largest mean over values; its robustness = the mean of
  that proportion over the values, and the difference of two strategies' robustness with a
  bootstrap p-value (cells resampled independently, scipy.stats.bootstrap);
* the two-way ANOVA (strategy x value, statsmodels ols + anova_lm, type II sums of squares),
  as Sec. 4.1.1, 4.2.1, 4.3.1 use it;
* the one-way ANOVA of any measure across strategies (statsmodels, as Sec. 5.2 tests the
  Levenshtein distances of Johansson's task);
* two-tailed unpaired (Student's) t-tests of one strategy against another at one value
  (scipy.stats.ttest_ind), as the paper compares RUG with each strategy;
* a monotone trend of a strategy's score over the values: Spearman's rank correlation of
  `placed` with `x` over its trials (scipy.stats.spearmanr).
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy import stats

CONFIDENCE = 0.95
BOOTSTRAP_RESAMPLES = 2000


@dataclass(frozen=True)
class Cell:
    n: int
    mean: float
    sd: float
    ci_low: float
    ci_high: float


def cell(x) -> Cell:
    """Mean and t-based 95% CI of one cell's scores (nan CI for n < 2; a zero-width CI when
    every score is the same)."""
    x = np.asarray(x, dtype=float)
    n = len(x)
    if n == 0:
        return Cell(0, float("nan"), float("nan"), float("nan"), float("nan"))
    m = float(x.mean())
    if n < 2:
        return Cell(1, m, float("nan"), float("nan"), float("nan"))
    sd = float(x.std(ddof=1))
    if sd == 0.0:
        return Cell(n, m, 0.0, m, m)
    lo, hi = stats.t.interval(CONFIDENCE, n - 1, loc=m, scale=stats.sem(x))
    return Cell(n, m, sd, float(lo), float(hi))


def cells(df: pd.DataFrame) -> dict[tuple[str, str], Cell]:
    """(strategy, value) -> Cell, for every pair present in the data."""
    return {(s, v): cell(g["placed"]) for (s, v), g in df.groupby(["strategy", "value"], sort=False)}


def proportion_of_best(df: pd.DataFrame, strategy: str, values: list[str]) -> dict[str, float]:
    """value -> mean at the value / the strategy's largest mean over `values` (Fig. 4b lower
    graph). nan where the strategy has no trials at a value, all nan if it places nothing."""
    means = {v: df.loc[(df.strategy == strategy) & (df.value == v), "placed"].mean() for v in values}
    best = np.nanmax(list(means.values())) if any(np.isfinite(list(means.values()))) else float("nan")
    if not best > 0:
        return {v: float("nan") for v in values}
    return {v: float(m / best) for v, m in means.items()}


def robustness(df: pd.DataFrame, strategy: str, values: list[str]) -> float:
    """The mean over `values` of the strategy's proportion of its best case (1 = as good at
    every value as at its best; nan if it places nothing)."""
    return float(np.mean(list(proportion_of_best(df, strategy, values).values())))


def _robustness_of_means(means):
    """means: (values, ...) -> robustness (...); nan where the best mean is 0."""
    best = means.max(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        r = (means / best).mean(axis=0)
    return np.where(best > 0, r, np.nan)


def robustness_difference(df: pd.DataFrame, a: str, b: str, values: list[str], seed: int = 0,
                          n_resamples: int = BOOTSTRAP_RESAMPLES) -> tuple[float, float]:
    """robustness(a) - robustness(b) and its two-sided bootstrap p-value: the trials of every
    (strategy, value) cell are resampled independently (scipy.stats.bootstrap), and
    p = 2 min(P*(d <= 0), P*(d >= 0)) over the resampled differences d, each P* counted as
    (1 + k) / (1 + B). Needs >= 2 trials per cell (ValueError otherwise)."""
    samples = [df.loc[(df.strategy == s) & (df.value == v), "placed"].to_numpy(float) for s in (a, b) for v in values]
    k = len(values)

    def diff(*xs, axis=-1):
        means = np.stack([np.mean(x, axis=axis) for x in xs])          # (2 k, ...)
        return _robustness_of_means(means[:k]) - _robustness_of_means(means[k:])

    observed = float(diff(*samples))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = stats.bootstrap(samples, diff, vectorized=True, paired=False, n_resamples=n_resamples,
                              method="percentile", rng=np.random.default_rng(seed))
    d = res.bootstrap_distribution
    d = d[np.isfinite(d)]
    if not np.isfinite(observed) or len(d) == 0:
        return observed, float("nan")
    B = len(d)
    p = 2 * min((1 + np.sum(d <= 0)) / (1 + B), (1 + np.sum(d >= 0)) / (1 + B))
    return observed, float(min(1.0, p))


def anova_two_way(df: pd.DataFrame) -> pd.DataFrame:
    """The two-way ANOVA of `placed` with strategy and value as factors and their interaction
    (statsmodels ols + anova_lm, typ=2). Rows strategy, value, strategy x value, residual;
    columns sum_sq, df, F, p; `.attrs["model"]` is the formula fitted.

    The interaction is in the model only if every (strategy, value) cell has trials and some
    cell has two (else its degrees of freedom are not what the design says, or none are left
    for the residual): then the model is additive. With one level of a factor it is the one-way
    ANOVA of the other. Undefined F or p (no residual variance or degrees of freedom) are nan."""
    import statsmodels.formula.api as smf
    from statsmodels.stats.anova import anova_lm

    terms = [t for t, col in (("C(strategy)", "strategy"), ("C(value)", "value")) if df[col].nunique() > 1]
    if not terms:
        raise ValueError("the ANOVA needs at least two strategies or two values")
    n_cells = len(df.groupby(["strategy", "value"]))
    full = len(terms) == 2 and n_cells == df.strategy.nunique() * df.value.nunique() and len(df) > n_cells
    formula = "placed ~ " + (" * " if full else " + ").join(terms)
    names = {"C(strategy)": "strategy", "C(value)": "value", "C(strategy):C(value)": "strategy x value",
             "Residual": "residual"}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        fit = smf.ols(formula, data=df.assign(placed=df.placed.astype(float))).fit()
        if fit.df_resid > 0:
            table = anova_lm(fit, typ=2)
        else:                                     # nothing left to estimate the error with
            table = pd.DataFrame({"sum_sq": np.nan, "df": np.nan, "F": np.nan, "PR(>F)": np.nan},
                                 index=[*(t for t in terms), "Residual"])
            table.loc["Residual", ["sum_sq", "df"]] = [float(fit.ssr), 0.0]
    table = table.rename(index=names, columns={"PR(>F)": "p"})
    if table.loc["residual", "df"] <= 0 or not table.loc["residual", "sum_sq"] > 1e-12:
        table.loc[:, ["F", "p"]] = np.nan
    table = table[["sum_sq", "df", "F", "p"]]
    table.attrs["model"] = formula
    return table


def anova_one_way(df: pd.DataFrame, measure: str, factor: str = "strategy") -> pd.DataFrame:
    """The one-way ANOVA of column `measure` across the levels of `factor` (statsmodels ols +
    anova_lm, typ=2; Sec. 5.2). Rows `factor`, residual; columns sum_sq, df, F, p;
    `.attrs["model"]` is the formula. F and p are nan when there is no residual variance or
    no residual degrees of freedom. ValueError with fewer than two levels."""
    import statsmodels.formula.api as smf
    from statsmodels.stats.anova import anova_lm

    d = df[[factor, measure]].dropna()
    if d[factor].nunique() < 2:
        raise ValueError(f"a one-way ANOVA needs at least two levels of {factor}")
    formula = f"y ~ C({factor})"
    d = pd.DataFrame({factor: d[factor].astype(str), "y": d[measure].astype(float)})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        fit = smf.ols(formula, data=d).fit()
        if fit.df_resid > 0:
            table = anova_lm(fit, typ=2)
        else:
            table = pd.DataFrame({"sum_sq": [np.nan, float(fit.ssr)], "df": [np.nan, 0.0], "F": np.nan,
                                  "PR(>F)": np.nan}, index=[f"C({factor})", "Residual"])
    table = table.rename(index={f"C({factor})": factor, "Residual": "residual"}, columns={"PR(>F)": "p"})
    if table.loc["residual", "df"] <= 0 or not table.loc["residual", "sum_sq"] > 1e-12:
        table.loc[:, ["F", "p"]] = np.nan
    table = table[["sum_sq", "df", "F", "p"]]
    table.attrs["model"] = f"{measure} ~ C({factor})"
    return table


@dataclass(frozen=True)
class TTest:
    a: str
    b: str
    value: str
    n_a: int
    n_b: int
    mean_a: float
    mean_b: float
    t: float
    p: float                   # two-tailed; nan if undefined (n < 2, or both constant and equal)

    @property
    def difference(self) -> float:
        return self.mean_a - self.mean_b


def ttest(df: pd.DataFrame, a: str, b: str, value: str) -> TTest:
    """Two-tailed unpaired Student t-test of strategy a against b at one value."""
    xa = df.loc[(df.strategy == a) & (df.value == value), "placed"].to_numpy(float)
    xb = df.loc[(df.strategy == b) & (df.value == value), "placed"].to_numpy(float)
    t, p = float("nan"), float("nan")
    if len(xa) >= 2 and len(xb) >= 2:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            r = stats.ttest_ind(xa, xb)
        t, p = float(r.statistic), float(r.pvalue)
    return TTest(a, b, value, len(xa), len(xb), float(np.mean(xa)) if len(xa) else float("nan"),
                 float(np.mean(xb)) if len(xb) else float("nan"), t, p)


def ttests_against(df: pd.DataFrame, reference: str, others: list[str], values: list[str]) -> list[TTest]:
    """The reference strategy against each other one at each value (Sec. 4: RUG against each)."""
    return [ttest(df, reference, o, v) for v in values for o in others]


def trend(df: pd.DataFrame, strategy: str) -> tuple[float, float]:
    """Spearman's rho of `placed` with `x` over the strategy's trials, and its two-sided p."""
    g = df[df.strategy == strategy]
    if g.x.nunique() < 2 or g.placed.nunique() < 2:
        return float("nan"), float("nan")
    r = stats.spearmanr(g.x.astype(float), g.placed.astype(float))
    return float(r.statistic), float(r.pvalue)
