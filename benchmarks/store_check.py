"""What checking a results store costs when it is opened (orchestrator/results/store.py: PRAGMA
quick_check on every open) on a store of a few thousand trials.

Builds a store of `--trials` trials (default 3000) of one sweep: one real 300 s trial (the
kinematic driver, so it takes seconds) stored again under each seed, every copy with its full
event log, as a sweep writes them. Then times, best of `--repeat`: PRAGMA quick_check alone,
PRAGMA integrity_check (for comparison), open_readonly (what `results list/query/export` and
`report` pay: above 32 MB every table but `events` is checked), open_store (`gazelab trial`),
open_store(full_check=True) (a sweep's start, `--resume` included: the whole file), and prints
the store's size.
Run: .venv/bin/python benchmarks/store_check.py [--trials 3000] [--keep results-big.db]
"""
from __future__ import annotations

import argparse
import os
import sqlite3
import sys
import tempfile
import time
import warnings
from pathlib import Path

warnings.filterwarnings("ignore")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from orchestrator.results.store import open_readonly, open_store, store_trial  # noqa: E402
from orchestrator.run.trial import run_local  # noqa: E402
from protocol.config import TrialConfig  # noqa: E402


def best(f, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        f()
        times.append(time.perf_counter() - t0)
    return min(times)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=3000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--keep", default=None, help="write the store here and keep it")
    a = ap.parse_args()
    cfg = TrialConfig(strategy="rug", seed=1, duration_s=300.0, driver="kinematic", sweep="bench-store")
    res = run_local(cfg)
    print(f"one trial: {len(res.events)} events, status {res.summary['status']}")
    path = Path(a.keep) if a.keep else Path(tempfile.mkdtemp()) / "big.db"
    for f in (path, Path(f"{path}-wal"), Path(f"{path}-shm")):
        f.unlink(missing_ok=True)
    con = open_store(path)
    t0 = time.perf_counter()
    for seed in range(1, a.trials + 1):
        c = TrialConfig(strategy="rug", seed=seed, duration_s=300.0, driver="kinematic", sweep="bench-store")
        store_trial(con, c.to_dict(), {**res.summary, "trial_id": f"t{seed:012d}"}, res.events, "local")
    con.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    con.close()
    print(f"stored {a.trials} trials in {time.perf_counter() - t0:.1f} s; store {os.path.getsize(path) / 1e6:.1f} MB")
    raw = sqlite3.connect(path)
    qc = best(lambda: raw.execute("PRAGMA quick_check(1)").fetchall(), a.repeat)
    ic = best(lambda: raw.execute("PRAGMA integrity_check(1)").fetchall(), a.repeat)
    raw.close()
    ro = best(lambda: open_readonly(path).close(), a.repeat)
    rw = best(lambda: open_store(path).close(), a.repeat)
    full = best(lambda: open_store(path, full_check=True).close(), a.repeat)
    print(f"quick_check {qc:.3f} s, integrity_check {ic:.3f} s (x{ic / qc:.1f}); open_readonly {ro:.3f} s, "
          f"open_store {rw:.3f} s, open_store(full_check) as a sweep's start {full:.3f} s "
          f"(best of {a.repeat}, file in the page cache)")


if __name__ == "__main__":
    main()
