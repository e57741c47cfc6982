"""A trial's score, computed by the orchestrator from the event log (docs/architecture.md, 'Scoring').

Pure: the log's records {"seq", "t", "source", "kind", "data"} in, counts out. The driver only
logs what happened; what counts is decided here, once for every driver:

* objects_placed / objects_fallen: world records `placed` / `fallen` (Sec. 1.2's measure is the
  objects placed in a trial);
* objects_spawned: world records `spawned`;
* fixations: gaze records `fixation` (one per camera frame);
* actions / failures, per arm: the arm's `action` records / its `outcome` records that failed.
"""
from __future__ import annotations

from protocol.messages import ARMS

SCORE_FIELDS = ("objects_placed", "objects_fallen", "objects_spawned", "fixations", "actions", "failures")


def score(events) -> dict:
    """The score of a trial from its event log (any order; each record counted once)."""
    placed = fallen = spawned = fixations = 0
    actions = {a: 0 for a in ARMS}
    failures = {a: 0 for a in ARMS}
    for e in events:
        src, kind = e.get("source"), e.get("kind")
        if src == "world":
            placed += kind == "placed"
            fallen += kind == "fallen"
            spawned += kind == "spawned"
        elif src == "gaze":
            fixations += kind == "fixation"
        elif src in actions:
            if kind == "action":
                actions[src] += 1
            elif kind == "outcome" and (e.get("data") or {}).get("outcome") == "failure":
                failures[src] += 1
    return {"objects_placed": placed, "objects_fallen": fallen, "objects_spawned": spawned,
            "fixations": fixations, "actions": actions, "failures": failures}


def with_score(summary: dict, sc: dict) -> dict:
    """The driver's summary (or its end record) with the score, placed before its times: the
    fields in the order summaries have always had."""
    out = {k: v for k, v in summary.items() if k not in SCORE_FIELDS}
    head = {}
    for k in list(out):
        if k == "sim_time_s":
            break
        head[k] = out.pop(k)
    return {**head, **sc, **out}
