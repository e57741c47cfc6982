"""The rewards task's measures (the paper's Sec. 6): pure functions of one event log.

Which landmark a fixation was on is the gaze's `fixation` record's `landmark` (robots/runtime.py);
an object's kind is read from its id by the task description (robots/tasks/rewards.py). Per trial:
fixations on HRLU and on LRHU objects and their shares of all fixations; the HRLU share of the
fixations on objects (HRLU / (HRLU + LRHU)), the measure the prediction is tested on; objects placed
of each kind (the world's `placed` records); and the reward collected, the sum of the placed
objects' rewards (the task's reward for a placement, robots/tasks/rewards.toml).
"""
from __future__ import annotations

from robots.tasks.rewards import rewards_layout

LABELS = ("HRLU", "LRHU")


def measures(events) -> dict:
    """A rewards trial's measures from its event log (records {"source", "kind", "data", ...})."""
    lay = rewards_layout()
    label = {k.prefix: k.label for k in lay.kinds.values()}
    fix = {k: 0 for k in LABELS}
    placed = {k: 0 for k in LABELS}
    total = 0
    reward = 0.0
    for e in events:
        src, kind, data = e.get("source"), e.get("kind"), e.get("data") or {}
        if src == "gaze" and kind == "fixation":
            total += 1
            k = lay.kind_of(data.get("landmark") or "")
            if k is not None:
                fix[label[k.prefix]] += 1
        elif src == "world" and kind == "placed":
            k = lay.kind_of(data.get("landmark") or "")
            if k is not None:
                placed[label[k.prefix]] += 1
                reward += k.reward
    on_objects = fix["HRLU"] + fix["LRHU"]
    return {"fixations_total": total, "fixations": fix,
            "share": {k: (fix[k] / total if total else 0.0) for k in LABELS},
            "hrlu_share_of_objects": fix["HRLU"] / on_objects if on_objects else float("nan"),
            "placed": placed, "reward": reward}
