"""The mechanism figures of stored trials: how fixations and the arms' decisions line up.

Pure functions of a trial's event log (the records of table `events`, as `store.trial_events`
returns them); no I/O. `trial_counts` reduces one trial to counts (numerators and
denominators), `pool` adds trials up, `figures` turns pooled counts into shares, so a figure over
many trials weighs every decision (or fixation, or arm-second) alike, whichever trial it is in.

The figures (issue 7 item 5; docs/choices.md "The report and gazelab analyze"):

* fresh look: a reach (moveToObject) or grasp (graspObject) decision whose target landmark was
  in the `seen` list of a fixation that ended at most `forget_after_s` before it (the memory's
  forgetting interval, Sec. 3.4.1: after it, memory widens the landmark's cloud). A fixation
  record's time is when its frame is taken, i.e. when it ends; a decision at that same event
  (logged after it) counts as fresh.
* P(success): the mean of the action record's `p_success` (Q-MDP's success probability of the
  chosen action, Eq. 2) over reach and grasp decisions, fresh and stale apart; only when logged.
* success rates: reach and grasp from their outcome records. Place: a releaseObject decided
  at onContainer succeeds if a world `placed` record for the object the arm holds (the landmark
  of its last successful grasp) follows it before that arm's next grasp decision. Actions cut
  off by the trial's end (no outcome) are not counted.
* arm idle: 1 - (time covered by the arms' actions, clipped at the trial's end) / (2 arms x
  simulated time).
* fixations on containers: landmark id starting with "container-", over all fixations (home and
  search fixations, landmark None, included in the denominator).
* repeated fixations: a fixation on the same landmark as the trial's previous fixation (None is
  never a repeat), over all fixations that have a previous one.
* gaze allocation (only when `decision` records exist): the share of gaze decisions allocated to
  each arm, to none, and the share that were a visual search.
"""
from __future__ import annotations

from collections import Counter
from dataclasses import fields

ARMS = ("left", "right")
REACH, GRASP, RELEASE = "moveToObject", "graspObject", "releaseObject"


def default_forget_after_s() -> float:
    from protocol.config import TrialConfig
    return next(f.default for f in fields(TrialConfig) if f.name == "forget_after_s")


def _forget_after(events: list[dict]) -> float:
    for e in events:
        if e["kind"] == "start" and e["source"] == "trial":
            v = (e["data"].get("config") or {}).get("forget_after_s")
            if v is not None:
                return float(v)
    return default_forget_after_s()


def _sim_end(events: list[dict]) -> float:
    for e in reversed(events):
        if e["kind"] == "end" and e["source"] == "trial":
            v = e["data"].get("sim_time_s")
            if v is not None:
                return float(v)
            return float(e["t"])
    return max((float(e["t"]) for e in events), default=0.0)


def trial_counts(events: list[dict], forget_after_s: float | None = None) -> Counter:
    """One trial's counts. `events` in seq order; `forget_after_s` from the trial's config
    (default: the `trial start` record's config, else TrialConfig's default)."""
    events = sorted(events, key=lambda e: e["seq"])
    forget = _forget_after(events) if forget_after_s is None else float(forget_after_s)
    c: Counter = Counter()
    c["trials"] = 1
    last_seen: dict[str, float] = {}          # landmark -> time of the latest fixation that saw it
    held: dict[str, str | None] = {a: None for a in ARMS}
    open_places: dict[str, str] = {}          # arm -> landmark a release at a container is waiting for
    actions: dict[str, list[dict]] = {a: [] for a in ARMS}
    outcomes: dict[str, list[dict]] = {a: [] for a in ARMS}
    prev_fix = ()                             # () = no fixation yet in this trial
    t_end = _sim_end(events)

    for e in events:
        src, kind, d, t = e["source"], e["kind"], e["data"], float(e["t"])
        if src == "gaze" and kind == "fixation":
            lm = d.get("landmark")
            c["fixations"] += 1
            if isinstance(lm, str) and lm.startswith("container-"):
                c["fix_container"] += 1
            if prev_fix != ():
                c["fix_with_prev"] += 1
                if lm is not None and lm == prev_fix:
                    c["fix_repeat"] += 1
            prev_fix = lm
            for s in d.get("seen") or ():
                last_seen[s] = t
        elif src == "gaze" and kind == "decision":
            c["decisions"] += 1
            alloc = d.get("allocated")
            c[f"alloc_{alloc if alloc in ARMS else 'none'}"] += 1
            if d.get("search"):
                c["decision_search"] += 1
        elif src in ARMS and kind == "action":
            actions[src].append(d)
            a, lm = d.get("action"), d.get("landmark")
            st = d.get("state") or {}
            if st.get("armPosition") == "onObject" and st.get("handStatus") == "empty":
                c["on_object_decisions"] += 1               # the hand is over an object: grasp or not
                c["on_object_grasp"] += int(a == GRASP)
            if a in (REACH, GRASP) and lm is not None and lm == prev_fix:
                c[f"{'reach' if a == REACH else 'grasp'}_fixated"] += 1
            c["arm_busy_s"] += max(0.0, min(t + float(d.get("duration") or 0.0), t_end) - t)
            if a in (REACH, GRASP) and lm is not None:
                name = "reach" if a == REACH else "grasp"
                seen_t = last_seen.get(lm)
                fresh = seen_t is not None and t - seen_t < forget
                c[f"{name}_decisions"] += 1
                c[f"{name}_fresh"] += int(fresh)
                p = d.get("p_success")
                if p is not None:
                    k = "fresh" if fresh else "stale"
                    c[f"p_success_{k}_sum"] += float(p)
                    c[f"p_success_{k}_n"] += 1
            if a == GRASP:
                open_places.pop(src, None)    # a new grasp: an earlier release's object is no longer awaited
            if a == RELEASE and (d.get("state") or {}).get("armPosition") == "onContainer":
                open_places[src] = held[src]
            if a == RELEASE:
                held[src] = None
        elif src in ARMS and kind == "outcome":
            outcomes[src].append(d)
            if d.get("action") == GRASP and d.get("outcome") == "success":
                held[src] = d.get("landmark")
        elif src == "world" and kind == "placed":
            for arm, lm in list(open_places.items()):
                if lm is not None and lm == d.get("landmark"):
                    c[f"place_placed_{arm}"] += 1
                    del open_places[arm]

    # outcome i answers action i of the same arm; an action cut off by the trial's end has none
    for arm in ARMS:
        for act, out in zip(actions[arm], outcomes[arm]):
            a = act.get("action")
            ok = out.get("outcome") == "success"
            if a == REACH:
                c["reach_n"] += 1
                c["reach_ok"] += ok
            elif a == GRASP:
                c["grasp_n"] += 1
                c["grasp_ok"] += ok
            elif a == RELEASE and (act.get("state") or {}).get("armPosition") == "onContainer":
                c["place_n"] += 1
        c["place_ok"] += c.pop(f"place_placed_{arm}", 0)
    c["place_ok"] = min(c["place_ok"], c["place_n"])
    c["sim_s"] += t_end
    return c


def pool(counts) -> Counter:
    """Sum the counts of several trials."""
    total: Counter = Counter()
    for c in counts:
        total.update(c)
    return total


def _share(num, den):
    return None if not den else num / den


# figure name -> (label, kind) in print order; kind "share" prints as a percentage
FIGURES = {
    "trials": ("trials", "count"),
    "reach_fresh": ("reach decisions with a fresh look", "share"),
    "grasp_fresh": ("grasp decisions with a fresh look", "share"),
    "p_success_fresh": ("mean P(success), fresh reach/grasp", "prob"),
    "p_success_stale": ("mean P(success), stale reach/grasp", "prob"),
    "reach_fixated": ("reach decisions whose target was just fixated", "share"),
    "grasp_fixated": ("grasp decisions whose target was just fixated", "share"),
    "on_object_grasp": ("decisions over an object that grasp", "share"),
    "reach_success": ("reach success rate", "share"),
    "grasp_success": ("grasp success rate", "share"),
    "place_success": ("place success rate", "share"),
    "arm_idle": ("arm time idle", "share"),
    "fix_container": ("fixations on containers", "share"),
    "fix_repeat": ("fixations repeating the previous", "share"),
    "alloc_left": ("gaze decisions allocated to left", "share"),
    "alloc_right": ("gaze decisions allocated to right", "share"),
    "alloc_none": ("gaze decisions allocated to none", "share"),
    "search": ("gaze decisions that were a search", "share"),
}


def figures(c: Counter) -> dict:
    """The figures of pooled counts. P(success) and allocation keys are present only when the
    log has them (`p_success` in action records, `decision` records)."""
    f = {
        "trials": int(c["trials"]),
        "reach_fresh": _share(c["reach_fresh"], c["reach_decisions"]),
        "grasp_fresh": _share(c["grasp_fresh"], c["grasp_decisions"]),
        "reach_fixated": _share(c["reach_fixated"], c["reach_decisions"]),
        "grasp_fixated": _share(c["grasp_fixated"], c["grasp_decisions"]),
        "on_object_grasp": _share(c["on_object_grasp"], c["on_object_decisions"]),
        "reach_success": _share(c["reach_ok"], c["reach_n"]),
        "grasp_success": _share(c["grasp_ok"], c["grasp_n"]),
        "place_success": _share(c["place_ok"], c["place_n"]),
        "arm_idle": None if not c["sim_s"] else max(0.0, 1.0 - c["arm_busy_s"] / (len(ARMS) * c["sim_s"])),
        "fix_container": _share(c["fix_container"], c["fixations"]),
        "fix_repeat": _share(c["fix_repeat"], c["fix_with_prev"]),
    }
    if c["p_success_fresh_n"] or c["p_success_stale_n"]:
        f["p_success_fresh"] = _share(c["p_success_fresh_sum"], c["p_success_fresh_n"])
        f["p_success_stale"] = _share(c["p_success_stale_sum"], c["p_success_stale_n"])
    if c["decisions"]:
        for k in ("left", "right", "none"):
            f[f"alloc_{k}"] = c[f"alloc_{k}"] / c["decisions"]
        f["search"] = c["decision_search"] / c["decisions"]
    f["n"] = {"reach_decisions": int(c["reach_decisions"]), "grasp_decisions": int(c["grasp_decisions"]),
              "reach": int(c["reach_n"]), "grasp": int(c["grasp_n"]), "place": int(c["place_n"]),
              "fixations": int(c["fixations"]), "decisions": int(c["decisions"]), "sim_s": float(c["sim_s"])}
    return {k: f[k] for k in [*FIGURES, "n"] if k in f}


def by_strategy(trials) -> dict[str, dict]:
    """`trials`: iterable of (strategy, events, forget_after_s or None). Figures per strategy,
    strategies in first-seen order."""
    counts: dict[str, list] = {}
    for strategy, events, forget in trials:
        counts.setdefault(strategy, []).append(trial_counts(events, forget))
    return {s: figures(pool(cs)) for s, cs in counts.items()}


def format_table(figs: dict[str, dict]) -> list[list[str]]:
    """Rows (figure, one column per strategy) as text, the header first; a figure no strategy
    has is left out."""
    strategies = list(figs)
    rows = [["", *strategies]]
    for key, (label, kind) in FIGURES.items():
        if not any(key in figs[s] for s in strategies):
            continue
        cells = []
        for s in strategies:
            v = figs[s].get(key)
            if v is None:
                cells.append("-")
            elif kind == "count":
                cells.append(str(v))
            elif kind == "prob":
                cells.append(f"{v:.2f}")
            else:
                cells.append(f"{100 * v:.0f}%")
        rows.append([label, *cells])
    return rows
