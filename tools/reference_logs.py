"""The reference trials: a fingerprint of each one's event log, to show that a change of code that
should not change behaviour does not (the same seed gives the same event log, byte for byte).

Runs, through the `gazelab` command (so it does not depend on where the orchestrator's modules
sit), every gaze strategy (unc, ru, rug, random, roundrobin, oracle) on both tasks (pickplace,
johansson), each on the local and on the Zenoh transport and with each driver (sapien,
kinematic; the kinematic driver has the pick & place task only): 6 x 2 x 3 = 36 short trials (--duration, 90 simulated seconds by default, enough
for several reaches). Each trial's event log is exported with `gazelab results export --events`
and reduced to what does not vary between two runs of the same seed (tests/helpers.py's STRIP:
the trial id, the wall time, the count of rejected messages and the interference line, which are dropped from every event
and from the end event's data); its sha256 and that of its summary (same fields dropped) are
written to a JSON file.

    python tools/reference_logs.py --out reference.json      # take the reference
    python tools/reference_logs.py --check reference.json    # compare: exit 1 on any difference

Takes about a minute on two cores (the Zenoh trials start a router and one process per service).
"""
from __future__ import annotations

import argparse
import csv
import hashlib
import itertools
import json
import subprocess
import sys
import tempfile
from pathlib import Path

STRATEGIES = ("unc", "ru", "rug", "random", "roundrobin", "oracle")
TASKS = ("pickplace", "johansson")
TRANSPORTS = ("local", "zenoh")
DRIVERS = ("sapien", "kinematic")
STRIP = ("trial_id", "wall_s", "rejected", "interference")    # as tests/helpers.py: what differs between two runs


def _sha(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def _gazelab() -> str:
    exe = Path(sys.executable).with_name("gazelab")
    return str(exe) if exe.exists() else "gazelab"


def run(duration: float, seed: int) -> dict:
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        db = str(Path(tmp) / "ref.db")
        names = {}
        for task, strategy, transport, driver in itertools.product(TASKS, STRATEGIES, TRANSPORTS, DRIVERS):
            if task == "johansson" and driver == "kinematic":
                continue                           # the kinematic driver has pick & place only
            name = f"{task}/{strategy}/{transport}/{driver}"
            p = subprocess.run([_gazelab(), "trial", "--task", task, "--strategy", strategy,
                                "--transport", transport, "--driver", driver, "--seed", str(seed),
                                "--duration", str(duration), "--db", db, "--json"],
                               capture_output=True, text=True)
            if p.returncode != 0:
                raise SystemExit(f"{name}: exit {p.returncode}: {p.stderr.strip()[-500:]}")
            summary = json.loads(p.stdout.strip().splitlines()[-1])
            names[summary["trial_id"]] = name
            out[name] = {"summary": _sha({k: v for k, v in summary.items() if k not in STRIP})}
            print(name, summary["status"], file=sys.stderr)
        csv_out = str(Path(tmp) / "t.csv")
        subprocess.run([_gazelab(), "results", "export", "--db", db, "--events", "--out", csv_out],
                       check=True, capture_output=True)
        logs: dict[str, list] = {}
        with open(Path(tmp) / "t.events.csv", newline="") as f:
            for row in csv.DictReader(f):
                data = json.loads(row["data"])
                if row["kind"] == "end" and isinstance(data, dict):
                    data = {k: v for k, v in data.items() if k not in STRIP}
                logs.setdefault(row["trial_id"], []).append(
                    [int(row["seq"]), row["t"], row["source"], row["kind"], data])
        for tid, name in names.items():
            ev = sorted(logs.get(tid, []), key=lambda e: e[0])
            out[name]["events"] = _sha(ev)
            out[name]["n_events"] = len(ev)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", help="write the fingerprints to this JSON file")
    ap.add_argument("--check", help="compare with the fingerprints in this JSON file")
    ap.add_argument("--duration", type=float, default=90.0)
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args(argv)
    if a.check:
        ref = json.loads(Path(a.check).read_text())
        got = run(ref["duration"], ref["seed"])
        bad = [n for n in sorted(set(ref["trials"]) | set(got)) if ref["trials"].get(n) != got.get(n)]
        for n in bad:
            print(f"DIFFERS: {n}: {ref['trials'].get(n)} != {got.get(n)}")
        print(f"{len(got) - len(bad)}/{len(ref['trials'])} trials identical")
        return 1 if bad else 0
    got = run(a.duration, a.seed)
    doc = {"duration": a.duration, "seed": a.seed, "trials": got}
    text = json.dumps(doc, indent=1, sort_keys=True)
    if a.out:
        Path(a.out).write_text(text + "\n")
    else:
        print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
