"""The paper's claims as data: each predicate on constructed trials whose verdict is known."""
import pandas as pd

from orchestrator.report import claims
from orchestrator.report.claims import FAILS, HOLDS, NO_DATA, NOT_SIGNIFICANT, NOISES, THRESHOLDS

OFFSETS = (-1.0, 0.0, 0.0, 0.0, 1.0)          # five trials per cell, sd 0.71 around the cell's mean


def frame(means: dict, values, x=None, offsets=OFFSETS):
    """means: strategy -> one mean per value (or a number for all)."""
    rows = []
    for s, ms in means.items():
        ms = ms if isinstance(ms, (list, tuple)) else [ms] * len(values)
        for i, (v, m) in enumerate(zip(values, ms)):
            rows += [{"strategy": s, "value": v, "x": float(x[i] if x else v), "placed": m + o} for o in offsets]
    return pd.DataFrame(rows)


def by_text(fragment):
    (c,) = [c for c in claims.CLAIMS if fragment in c.text]
    return c


SENS = {"rug": [8, 8, 8, 8, 6, 6], "unc": [2, 3, 3, 4, 9, 9], "ru": [4, 1, 3, 3, 6, 6],
        "random": 3, "roundrobin": 3}


def test_sensitivity_claims_on_known_data():
    df = frame(SENS, THRESHOLDS)
    v = {frag: claims.evaluate(by_text(frag), df) for frag in (
        "RUG outperforms all other schemes, except", "Unc strategy performs better than RUG", "RU performs better than Unc",
        "At 2.0 cm RUG is not", "RUG differs significantly from RU", "Two-way ANOVA (threshold")}
    assert v["RUG outperforms all other schemes, except"].verdict == HOLDS and v["RUG outperforms all other schemes, except"].p < 1e-4
    assert v["Unc strategy performs better than RUG"].verdict == HOLDS
    ru = v["RU performs better than Unc"]                  # higher at 0.5 cm, significantly lower at 1.0 cm
    assert ru.verdict == FAILS and "Unc at 1" in ru.detail and ru.p < 0.05
    assert v["At 2.0 cm RUG is not"].verdict == FAILS       # 8 vs 4: significant
    assert v["RUG differs significantly from RU"].verdict == NOT_SIGNIFICANT   # equal means
    assert v["RUG differs significantly from RU"].p == 1.0
    assert v["Two-way ANOVA (threshold"].verdict == HOLDS


def test_a_claim_that_is_higher_but_not_significant():
    df = frame({**SENS, "unc": [7.5, 7.5, 3, 4, 9, 9]}, THRESHOLDS, offsets=(-3.0, 0.0, 3.0))
    v = claims.evaluate(by_text("RUG outperforms all other schemes, except"), df)
    assert v.verdict == NOT_SIGNIFICANT and "Unc at 0.5" in v.detail and v.p > 0.05


def test_missing_strategy_value_or_small_cell_is_no_data():
    df = frame({s: m for s, m in SENS.items() if s != "unc"}, THRESHOLDS)
    v = claims.evaluate(by_text("RUG outperforms all other schemes, except"), df)
    assert v.verdict == NO_DATA and "Unc" in v.detail
    df = frame(SENS, THRESHOLDS)
    v = claims.evaluate(by_text("RUG outperforms all other schemes, except"), df[df.value != "1.5"])
    assert v.verdict == NO_DATA and "1.5" in v.detail
    v = claims.evaluate(by_text("RUG outperforms all other schemes, except"), frame(SENS, THRESHOLDS, offsets=(0.0,)))
    assert v.verdict == NO_DATA and "fewer than 2" in v.detail
    assert claims.evaluate(by_text("RUG outperforms all other strategies (at every FoV)"), None).verdict == NO_DATA


def test_the_oracle_takes_no_part():
    df = pd.concat([frame(SENS, THRESHOLDS), frame({"oracle": 20}, THRESHOLDS)])
    assert claims.evaluate(by_text("RUG outperforms all other schemes, except"), df).verdict == HOLDS


def test_robustness_claims():
    # RU flat (robust), RUG falling but highest, others falling steeply
    df = frame({"ru": [6, 6, 6, 6], "rug": [10, 9, 8, 7], "unc": [8, 4, 2, 1], "random": [8, 4, 2, 1],
                "roundrobin": [8, 5, 3, 1]}, NOISES)
    assert claims.evaluate(by_text("RU is the most robust"), df).verdict == HOLDS
    assert claims.evaluate(by_text("followed by RUG"), df).verdict == HOLDS
    df2 = frame({"ru": [8, 4, 2, 1], "rug": [10, 9, 8, 7], "unc": [6, 6, 6, 6], "random": [8, 4, 2, 1],
                 "roundrobin": [8, 5, 3, 1]}, NOISES)
    v = claims.evaluate(by_text("RU is the most robust"), df2)
    assert v.verdict == FAILS and "Unc" in v.detail
    df3 = frame({"ru": 0, "rug": [10, 9, 8, 7], "unc": 2, "random": 2, "roundrobin": 2}, NOISES)
    assert claims.evaluate(by_text("RU is the most robust"), df3).verdict == NO_DATA       # RU has no best case
    df4 = df[df.strategy != "unc"]
    df4 = pd.concat([df4, frame({"unc": 0}, NOISES)])                 # Unc places nothing: left out, named
    v = claims.evaluate(by_text("RU is the most robust"), df4)
    assert v.verdict == HOLDS and "left out" in v.detail and "Unc" in v.detail


def test_trend_claims():
    x = [1.0, 1.5, 2.0, 2.5]
    falling = frame({s: [8, 6, 4, 2] for s in claims.PAPER_STRATEGIES}, NOISES, x=x)
    assert claims.evaluate(by_text("decreases as observation noise"), falling).verdict == HOLDS
    rising_unc = frame({**{s: [8, 6, 4, 2] for s in claims.PAPER_STRATEGIES}, "unc": [2, 4, 6, 8]}, NOISES, x=x)
    assert claims.evaluate(by_text("decreases as observation noise"), rising_unc).verdict == FAILS
    flat_unc = frame({**{s: [8, 6, 4, 2] for s in claims.PAPER_STRATEGIES}, "unc": 0}, NOISES, x=x)
    assert claims.evaluate(by_text("decreases as observation noise"), flat_unc).verdict == NOT_SIGNIFICANT


def test_no_better_claim():
    df = frame({"ru": 3, "random": 3, "roundrobin": 3.2, "rug": 5, "unc": 2}, THRESHOLDS)
    assert claims.evaluate(by_text("no better than Random"), df).verdict == HOLDS
    df = frame({"ru": 6, "random": 3, "roundrobin": 3, "rug": 5, "unc": 2}, THRESHOLDS)
    assert claims.evaluate(by_text("no better than Random"), df).verdict == FAILS


def test_every_claim_names_its_experiment_and_section():
    sections = {"sensitivity": "4.1.1", "noise": "4.2.1", "fov": "4.3.1"}
    assert {c.experiment for c in claims.CLAIMS} == set(sections)
    assert all(c.section == sections[c.experiment] and c.text and c.test for c in claims.CLAIMS)
