"""The measured effect of a trial setting that should not change the science (e.g. the look-ahead
kernel, TrialConfig.lookahead_kernel): objects placed per strategy under each value of the field,
mean and t-based 95% CI (orchestrator/report/stats.py `cell`), Welch's t-test of the two values,
the paired difference over the seeds both ran (the same seed: the same world and random numbers),
how many pairs fixated the same landmarks in the same order throughout and where the first
differing fixation came, and the trials' summed wall time per value.

    python tools/kernel_effect.py --db lk.db [--sweep lookahead-kernel] [--field lookahead_kernel]
"""
from __future__ import annotations

import argparse
import json
import sqlite3
import sys
from pathlib import Path

import numpy as np
from scipy import stats

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from orchestrator.report.stats import cell  # noqa: E402
from protocol.config import TrialConfig  # noqa: E402


def fixations(con, trial_id: str) -> list:
    """The landmark of each fixation of a trial, in order."""
    return [json.loads(d).get("landmark") for (d,) in con.execute(
        "SELECT data FROM events WHERE trial_id=? AND source='gaze' AND kind='fixation' ORDER BY seq", (trial_id,))]


def first_difference(a: list, b: list):
    """The 1-based index of the first fixation in which two sequences differ; None if they are the same."""
    for k, (x, y) in enumerate(zip(a, b)):
        if x != y:
            return k + 1
    return None if len(a) == len(b) else min(len(a), len(b)) + 1


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--db", required=True)
    ap.add_argument("--sweep", default="lookahead-kernel")
    ap.add_argument("--field", default="lookahead_kernel")
    a = ap.parse_args(argv)
    con = sqlite3.connect(f"file:{a.db}?mode=ro", uri=True)
    rows = con.execute("SELECT strategy, seed, status, objects_placed, wall_s, config, trial_id FROM trials "
                       "WHERE sweep=?", (a.sweep,)).fetchall()
    default = TrialConfig.__dataclass_fields__[a.field].default
    data: dict = {}
    failed = 0
    for strategy, seed, status, placed, wall, config, tid in rows:
        if status != "completed":
            failed += 1
            continue
        value = json.loads(config).get(a.field, default)            # left out at its default
        data.setdefault(strategy, {}).setdefault(value, {})[seed] = (placed, wall, tid)
    values = sorted({v for d in data.values() for v in d}, key=lambda v: v != default)
    if len(values) != 2:
        raise SystemExit(f"{a.field}: need two values in sweep {a.sweep!r}, found {values}")
    va, vb = values
    print(f"sweep {a.sweep}: {len(rows)} trials, {failed} not completed; objects placed, mean [95% CI] (n)")
    print(f"{'strategy':<9}{va:>26}{vb:>26}{'Welch t, p':>14}{'paired diff [95% CI]':>36}  same fixations")
    for strategy in sorted(data):
        da, db = data[strategy].get(va, {}), data[strategy].get(vb, {})
        xa, xb = [v[0] for v in da.values()], [v[0] for v in db.values()]
        ca, cb = cell(xa), cell(xb)
        t = stats.ttest_ind(xa, xb, equal_var=False)
        seeds = sorted(set(da) & set(db))
        d = np.array([db[s][0] - da[s][0] for s in seeds], float)
        dc = cell(d)
        same = int(np.sum(d == 0))
        firsts = [first_difference(fixations(con, da[s][2]), fixations(con, db[s][2])) for s in seeds]
        alike = sum(f is None for f in firsts)
        where = sorted(f for f in firsts if f is not None)
        print(f"{strategy:<9}{f'{ca.mean:.2f} [{ca.ci_low:.2f}, {ca.ci_high:.2f}] ({ca.n})':>26}"
              f"{f'{cb.mean:.2f} [{cb.ci_low:.2f}, {cb.ci_high:.2f}] ({cb.n})':>26}"
              f"{f'{t.statistic:.2f}, {t.pvalue:.2f}':>14}"
              f"{f'{dc.mean:+.2f} [{dc.ci_low:+.2f}, {dc.ci_high:+.2f}] ({same}/{len(seeds)} equal)':>36}"
              f"  {alike}/{len(seeds)}" + (f" (else first differs at fixation {', '.join(map(str, where))})" if where else ""))
    for v in values:
        walls = [r[1] for d in data.values() for r in d.get(v, {}).values()]
        print(f"wall time of the {v} trials: {sum(walls):.1f} s in all, median {np.median(walls):.2f} s a trial")
    return 0


if __name__ == "__main__":
    sys.exit(main())
