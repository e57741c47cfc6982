"""The report's statistics against values computed independently in the test (by hand, with numpy)."""
import numpy as np
import pandas as pd
import pytest
from scipy import stats as sps

from orchestrator.report import stats


def frame(cells: dict, offsets=(-1.0, 0.0, 0.0, 0.0, 1.0)):
    rows = [{"strategy": s, "value": v, "x": float(v), "placed": m + o}
            for (s, v), m in cells.items() for o in offsets]
    return pd.DataFrame(rows)


def balanced_two_way():
    """3 strategies x 2 values x 3 replicates, with interaction: a small balanced design."""
    data = {("a", "1"): [4, 5, 6], ("a", "2"): [6, 8, 7], ("b", "1"): [7, 9, 8],
            ("b", "2"): [3, 4, 2], ("c", "1"): [1, 3, 2], ("c", "2"): [5, 5, 8]}
    return pd.DataFrame([{"strategy": s, "value": v, "x": float(v), "placed": float(y)}
                         for (s, v), ys in data.items() for y in ys]), data


def test_two_way_anova_equals_sums_of_squares_by_hand():
    df, data = balanced_two_way()
    y = np.array([data[(s, v)] for s in "abc" for v in "12"], dtype=float).reshape(3, 2, 3)   # (strategy, value, rep)
    a, b, n = y.shape
    grand = y.mean()
    ma, mb, mab = y.mean(axis=(1, 2)), y.mean(axis=(0, 2)), y.mean(axis=2)
    ss_a = b * n * np.sum((ma - grand) ** 2)
    ss_b = a * n * np.sum((mb - grand) ** 2)
    ss_ab = n * np.sum((mab - ma[:, None] - mb[None, :] + grand) ** 2)
    ss_e = np.sum((y - mab[..., None]) ** 2)
    df_e = a * b * (n - 1)
    f_a = (ss_a / (a - 1)) / (ss_e / df_e)
    f_ab = (ss_ab / ((a - 1) * (b - 1))) / (ss_e / df_e)

    t = stats.anova_two_way(df)
    assert t.loc["strategy", "sum_sq"] == pytest.approx(ss_a)
    assert t.loc["value", "sum_sq"] == pytest.approx(ss_b)
    assert t.loc["strategy x value", "sum_sq"] == pytest.approx(ss_ab)
    assert t.loc["residual", "sum_sq"] == pytest.approx(ss_e)
    assert t.loc["residual", "df"] == df_e and t.loc["strategy", "df"] == a - 1
    assert t.loc["strategy", "F"] == pytest.approx(f_a)
    assert t.loc["strategy x value", "F"] == pytest.approx(f_ab)
    assert t.loc["strategy", "p"] == pytest.approx(sps.f.sf(f_a, a - 1, df_e))
    # worked on paper: strategy means 6, 5.5, 4, grand mean 5.1667; every cell but one has SS 2
    assert ss_a == pytest.approx(13.0) and ss_e == pytest.approx(16.0)


def test_anova_with_one_value_is_the_one_way_anova():
    df = frame({("a", "1"): 3, ("b", "1"): 5, ("c", "1"): 4})
    t = stats.anova_two_way(df)
    groups = [g.placed.to_numpy() for _, g in df.groupby("strategy")]
    assert list(t.index) == ["strategy", "residual"]
    assert t.loc["strategy", "p"] == pytest.approx(sps.f_oneway(*groups).pvalue)


def test_student_t_test_equals_the_formula_by_hand():
    df = pd.DataFrame({"strategy": ["rug"] * 5 + ["unc"] * 4, "value": "1", "x": 1.0,
                       "placed": [9.0, 7, 8, 10, 6, 5, 6, 4, 7]})
    xa, xb = np.array([9.0, 7, 8, 10, 6]), np.array([5.0, 6, 4, 7])
    na, nb = len(xa), len(xb)
    sp2 = ((na - 1) * xa.var(ddof=1) + (nb - 1) * xb.var(ddof=1)) / (na + nb - 2)       # pooled variance
    t_hand = (xa.mean() - xb.mean()) / np.sqrt(sp2 * (1 / na + 1 / nb))
    p_hand = 2 * sps.t.sf(abs(t_hand), na + nb - 2)
    r = stats.ttest(df, "rug", "unc", "1")
    assert r.t == pytest.approx(t_hand) and r.p == pytest.approx(p_hand)
    assert r.t == pytest.approx(2.5459, abs=1e-4)          # 2.5 / sqrt(15/7 * 0.45)
    assert r.difference == pytest.approx(2.5) and (r.n_a, r.n_b) == (5, 4)


def test_t_test_needs_two_trials_per_side():
    df = frame({("rug", "1"): 3}, offsets=(0.0,))
    df = pd.concat([df, frame({("unc", "1"): 1})])
    assert np.isnan(stats.ttest(df, "rug", "unc", "1").p)


def test_confidence_interval_is_t_based():
    x = np.array([2.0, 4, 4, 5, 9])
    c = stats.cell(x)
    half = sps.t.ppf(0.975, 4) * x.std(ddof=1) / np.sqrt(5)
    assert (c.n, c.mean) == (5, 4.8)
    assert c.ci_low == pytest.approx(4.8 - half) and c.ci_high == pytest.approx(4.8 + half)
    assert half == pytest.approx(2.776445 * 2.588436 / 2.236068, rel=1e-5)
    assert stats.cell([3.0, 3.0]).ci_low == 3.0 and np.isnan(stats.cell([3.0]).ci_low)


def test_proportion_of_best_and_robustness():
    df = frame({("rug", "1"): 8, ("rug", "2"): 4, ("rug", "3"): 6, ("unc", "1"): 0, ("unc", "2"): 0, ("unc", "3"): 0},
               offsets=(0.0, 0.0))
    assert stats.proportion_of_best(df, "rug", ["1", "2", "3"]) == {"1": 1.0, "2": 0.5, "3": 0.75}
    assert stats.robustness(df, "rug", ["1", "2", "3"]) == pytest.approx(0.75)
    assert np.isnan(stats.robustness(df, "unc", ["1", "2", "3"]))      # no best case


def test_robustness_difference_bootstrap_separates_flat_from_falling():
    flat = {("rr", v): 4 for v in "123"}
    falling = {("rug", "1"): 9, ("rug", "2"): 5, ("rug", "3"): 2}
    df = frame({**flat, **falling})
    d, p = stats.robustness_difference(df, "rr", "rug", ["1", "2", "3"])
    assert d == pytest.approx(1.0 - (1 + 5 / 9 + 2 / 9) / 3)
    assert p < 0.01
    same = frame({**flat, **{("rr2", v): 4 for v in "123"}})
    d, p = stats.robustness_difference(same, "rr", "rr2", ["1", "2", "3"])
    assert d == 0.0 and p > 0.5
    assert stats.robustness_difference(df, "rr", "rug", ["1", "2", "3"], seed=0) == \
        stats.robustness_difference(df, "rr", "rug", ["1", "2", "3"], seed=0)      # seeded


def test_trend_is_spearman_over_trials():
    df = frame({("rug", "1"): 1, ("rug", "2"): 3, ("rug", "3"): 5})
    rho, p = stats.trend(df, "rug")
    assert rho == pytest.approx(sps.spearmanr(df.x, df.placed).statistic) and rho > 0.8 and p < 0.01
    assert np.isnan(stats.trend(frame({("unc", "1"): 0, ("unc", "2"): 0}, offsets=(0.0, 0.0)), "unc")[0])


def test_unreplicated_two_way_anova_is_additive_and_equals_the_hand_computation():
    y = np.array([[4.0, 7, 5], [6, 9, 9], [2, 4, 3]])              # (strategy, value), one trial each
    df = pd.DataFrame([{"strategy": "abc"[i], "value": "123"[j], "x": float(j), "placed": y[i, j]}
                       for i in range(3) for j in range(3)])
    grand = y.mean()
    ss_a = 3 * np.sum((y.mean(axis=1) - grand) ** 2)
    ss_b = 3 * np.sum((y.mean(axis=0) - grand) ** 2)
    ss_e = np.sum((y - grand) ** 2) - ss_a - ss_b
    t = stats.anova_two_way(df)
    assert "*" not in t.attrs["model"] and "strategy x value" not in t.index
    assert t.loc["strategy", "sum_sq"] == pytest.approx(ss_a) and t.loc["value", "sum_sq"] == pytest.approx(ss_b)
    assert t.loc["residual", "sum_sq"] == pytest.approx(ss_e) and t.loc["residual", "df"] == 4
    assert t.loc["value", "F"] == pytest.approx((ss_b / 2) / (ss_e / 4))


def test_anova_with_an_empty_cell_leaves_out_the_interaction():
    df, _ = balanced_two_way()
    t = stats.anova_two_way(df[~((df.strategy == "c") & (df.value == "2"))])
    assert list(t.index) == ["strategy", "value", "residual"] and t.loc["residual", "df"] == 15 - 4
