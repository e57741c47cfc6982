"""What several test modules share: the one way a test runs the `gazelab` command in its own
process (`gazelab`, `GAZELAB`), a trial with what differs between two runs of it left out (its
id, wall time, the count of rejected messages), and the verdicts of a report's claims. Fixtures
are in conftest.py; sample messages in samples.py; constructed results stores in stores.py."""
import re
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
GAZELAB = [sys.executable, "-m", "orchestrator.cli"]    # the `gazelab` command, as a child process
IMAGE = "gazelab:latest"          # the container image deploy/build.sh builds (conftest.py, `image`)
BUILD_TIMEOUT_S = 1800


def gazelab(*args, cwd=None, timeout: float = 300, env=None) -> subprocess.CompletedProcess:
    """`gazelab ARGS...` in a process of its own; its exit status and output, as text."""
    return subprocess.run([*GAZELAB, *map(str, args)], capture_output=True, text=True, cwd=cwd, timeout=timeout,
                          env=env)

STRIP = ("trial_id", "wall_s", "rejected", "interference")   # what was rejected: counted, not part of the trial


def comparable(summary: dict, events: list[dict]):
    """(summary, events) without STRIP, also in the end event's data."""
    s = {k: v for k, v in summary.items() if k not in STRIP}
    ev = [dict(e) for e in events]
    for e in ev:
        if e["kind"] == "end":
            e["data"] = {k: v for k, v in e["data"].items() if k not in STRIP}
    return s, ev


def published_payloads(configs) -> list[bytes]:
    """Every payload the local bus carried in local trials of `configs` (each must complete)."""
    from orchestrator.run.trial import run_local
    from services.runtime import bus as busmod
    seen: list[bytes] = []
    original = busmod.LocalBus.publish

    def publish(self, key, payload):
        seen.append(bytes(payload))
        original(self, key, payload)
    busmod.LocalBus.publish = publish
    try:
        for cfg in configs:
            assert run_local(cfg).summary["status"] == "completed"
    finally:
        busmod.LocalBus.publish = original
    return seen


def stored_trials(db) -> int:
    """How many trials a store holds now (0 before it exists), read without a write lock."""
    import os
    import sqlite3
    if not os.path.exists(db):
        return 0
    try:
        con = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=5)
        try:
            return con.execute("SELECT count(*) FROM trials").fetchone()[0]
        finally:
            con.close()
    except sqlite3.OperationalError:
        return 0


def without_trial_id(events: list[dict]) -> list[dict]:
    """An event log with the trial id left out of each record's data: a stored trial against the
    same seed's run in one process (the end record names its trial)."""
    return [{**e, "data": {k: v for k, v in e["data"].items() if k != "trial_id"}} for e in events]


def comparable_result(res):
    """comparable() of a trial result (run_local / run_zenoh)."""
    return comparable(res.summary, res.events)


def verdicts(md: str, section: str) -> dict:
    """claim -> verdict of the report's claims table rows whose section matches regex `section`."""
    out = {}
    for line in md.splitlines():
        cells = [c.strip() for c in line.strip("|").split(" | ")]
        if len(cells) == 6 and re.fullmatch(section, cells[0]):
            out[cells[1]] = cells[3]
    return out
