"""The measures of Johansson's task (Sec. 5.2, Fig. 7a, 8): pure functions of one trial's event log.

Owns the fixation sequence over the landmark letters g, b, o, t, s, its Levenshtein (edit)
distance to the human sequence "gbotos", and the action phases (reach, load & lift, target
switch, replace & unload, reset) with their start and end in sim time. No I/O: the records are
the event log's dicts {"seq", "t", "source", "kind", "data"} (robots/sapien_sim/driver.py).

Fixation sequence: the landmark of every gaze fixation record, in seq order, as its letter
(`smdp.LANDMARKS`: grasp_site g, bar_tip b, obstacle o, target t, support s); fixations of
anything else (a visual search, None) leave no letter. `raw` keeps every fixation; `merged`
collapses consecutive repeats (ggbo -> gbo): the human sequence of Sec. 5.2 lists the landmarks
in the order gaze visits them, not how many fixations each got (docs/choices.md).

Action phases (Fig. 7a), from the task arm's action and outcome records; each boundary is the
first record of its kind after the previous boundary:
* reach: the first moveToBar action (its start) -> the graspBar outcome that succeeds (contact).
* load & lift: the grasp -> the first successful move with the bar that ends off onBar (lift-off).
* target switch: lift-off -> the successful moveToTarget outcome with the bar (tip on the switch).
* replace & unload: the touch -> the successful releaseBar outcome on the support (let go).
* reset: the release -> the trial's end (`end`, else the log's last record).
A phase whose start is never reached is None, and so are the phases after it.
"""
from __future__ import annotations

from dataclasses import dataclass

from rapidfuzz.distance import Levenshtein

from robots.tasks.smdp import LANDMARKS

HUMAN_SEQUENCE = "gbotos"     # Sec. 5.2: grasp site, bar tip, obstacle, target, obstacle, support
PHASES = ("reach", "load & lift", "target switch", "replace & unload", "reset")
ARM = "right"                 # Sec. 5.1: one arm, S_right.arm
MOVES = ("moveToTarget", "moveToPos1", "moveToPos2", "moveToPos3", "moveToPos4", "moveToPos5", "moveToPos6",
         "moveToBar")


def levenshtein(a: str, b: str) -> int:
    """The edit distance (insertions, deletions, substitutions; Levenshtein 1966) between two strings."""
    return int(Levenshtein.distance(a, b))


def merge_repeats(seq: str) -> str:
    """Consecutive repeats collapsed to one letter: 'ggbooto' -> 'gboto'."""
    return "".join(c for i, c in enumerate(seq) if i == 0 or c != seq[i - 1])


@dataclass(frozen=True)
class FixationSequence:
    raw: str          # one letter per fixation of a landmark, in order
    merged: str       # consecutive repeats merged

    @property
    def distance(self) -> int:
        """Levenshtein distance of the merged sequence to the human "gbotos" (Sec. 5.2)."""
        return levenshtein(self.merged, HUMAN_SEQUENCE)

    @property
    def raw_distance(self) -> int:
        """The same for the raw sequence, every fixation kept."""
        return levenshtein(self.raw, HUMAN_SEQUENCE)


def _ordered(events: list[dict]) -> list[dict]:
    return sorted(events, key=lambda e: (e.get("seq", 0), float(e.get("t", 0.0))))


def fixation_sequence(events: list[dict], letters: dict[str, str] = LANDMARKS) -> FixationSequence:
    """The trial's fixation sequence over g, b, o, t, s (module docstring)."""
    raw = "".join(letters[lm] for e in _ordered(events)
                  if e.get("source") == "gaze" and e.get("kind") == "fixation"
                  and (lm := (e.get("data") or {}).get("landmark")) in letters)
    return FixationSequence(raw, merge_repeats(raw))


def _carrying(d: dict) -> bool:
    return d.get("hand_status") in ("graspingBar", "grasping")


def action_phases(events: list[dict], arm: str = ARM, end: float | None = None) -> dict[str, tuple[float, float] | None]:
    """{phase: (start, end) in sim seconds, or None} of the phases of Fig. 7a (module docstring)."""
    events = _ordered(events)
    if end is None:
        end = max((float(e["t"]) for e in events), default=0.0)
    tests = (
        lambda k, d: k == "action" and d.get("action") == "moveToBar" and not _carrying(d.get("state") or {}),
        lambda k, d: k == "outcome" and d.get("action") == "graspBar" and d.get("outcome") == "success",
        lambda k, d: (k == "outcome" and d.get("action") in MOVES and d.get("outcome") == "success"
                      and _carrying(d) and d.get("arm_position") != "onBar"),
        lambda k, d: (k == "outcome" and d.get("action") == "moveToTarget" and d.get("outcome") == "success"
                      and _carrying(d) and d.get("arm_position") == "onTarget"),
        lambda k, d: (k == "outcome" and d.get("action") == "releaseBar" and d.get("outcome") == "success"
                      and d.get("arm_position") == "onSupport"),
    )
    marks: list[float | None] = []
    for e in events:
        if len(marks) == len(tests):
            break
        if e.get("source") == arm and tests[len(marks)](e.get("kind"), e.get("data") or {}):
            marks.append(float(e["t"]))
    if len(marks) == len(tests):
        marks.append(max(float(end), marks[-1]))
    marks += [None] * (len(PHASES) + 1 - len(marks))
    out: dict[str, tuple[float, float] | None] = {}
    for j, name in enumerate(PHASES):
        start, stop = marks[j], marks[j + 1]
        out[name] = None if start is None or stop is None else (start, stop)
    return out


def fixation_log(events: list[dict], end: float | None = None, letters: dict[str, str] = LANDMARKS) -> list[list]:
    """[t_start, t_end, letter] of every fixation of a landmark: from the frame that lands on it to
    the next frame (the next decision and saccade included: the fixations tile the trial) or `end`."""
    fx = [e for e in _ordered(events) if e.get("source") == "gaze" and e.get("kind") == "fixation"]
    if end is None:
        end = max((float(e["t"]) for e in events), default=0.0)
    out = []
    for i, e in enumerate(fx):
        lm = (e.get("data") or {}).get("landmark")
        if lm in letters:
            t1 = float(fx[i + 1]["t"]) if i + 1 < len(fx) else max(float(end), float(e["t"]))
            out.append([float(e["t"]), t1, letters[lm]])
    return out


# the `johansson` table's phase keys (docs/architecture.md, "Results store")
PHASE_KEYS = {"reach": "reach", "load & lift": "load_lift", "target switch": "target_switch",
              "replace & unload": "replace_unload", "reset": "reset"}


def table_row(trial_id: str, events: list[dict], end: float | None, completed: bool) -> dict:
    """The trial's row of the results store's `johansson` table (TEAM contract): sequences, distances,
    fixations, task duration (the replace's time if completed, else the trial's end: censored),
    phases that were reached, and the fixation log."""
    m = trial_measures(events, end)
    duration = m["task_duration_s"] if completed and m["task_duration_s"] is not None else end
    return {"trial_id": trial_id, "sequence_raw": m["sequence_raw"], "sequence": m["sequence"],
            "distance": m["levenshtein"], "distance_raw": m["levenshtein_raw"], "fixations": m["fixations"],
            "duration_s": None if duration is None else float(duration), "completed": int(bool(completed)),
            "phases": {PHASE_KEYS[k]: v for k, v in m["phases"].items() if v is not None},
            "fixation_log": fixation_log(events, end)}


def trial_measures(events: list[dict], end: float | None = None, arm: str = ARM) -> dict:
    """One trial's Johansson measures (Sec. 5.2): sequence (raw, merged), distances, fixations (of
    the five landmarks: the trial's first look, at the home fixation, is none of them), duration
    (the end of replace & unload: the task done; None if it never was) and phases."""
    seq = fixation_sequence(events)
    phases = action_phases(events, arm, end)
    done = phases["replace & unload"]
    return {"sequence": seq.merged, "sequence_raw": seq.raw, "levenshtein": seq.distance,
            "levenshtein_raw": seq.raw_distance,
            "fixations": len(seq.raw),
            "task_duration_s": None if done is None else done[1],
            "phases": {k: None if v is None else list(v) for k, v in phases.items()}}
