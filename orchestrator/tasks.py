"""The orchestrator's part of each task, found by the task's name: which arm service a trial of
it runs, whether its measures have a table and a report section of their own, how a finished
trial and a sweep's experiment are printed.

`task_hooks(name)` gives a task's `TaskHooks`; its `task` is the task object of the robot
description floor (robots/tasks/registry.py: SMDP, start, arms, landmarks). Code of the
orchestrator that behaves differently per task asks these instead of comparing the task's name.
Pick & place's measures are the trials row's (objects placed, orchestrator/measures/scoring.py);
Johansson's are its own table's (orchestrator/measures/johansson.py) and its report section is
orchestrator/report/johansson.py.
"""
from __future__ import annotations

import json
import statistics
from dataclasses import dataclass
from typing import Callable

from robots.tasks.registry import Task, task_named


@dataclass(frozen=True)
class TaskHooks:
    task: Task
    arm_service: Callable[[], type]        # the arm's service class (imported when a trial builds it)
    own_measures: bool                     # its measures are stored in a table of their own (results/store.py)
    own_section: bool                      # its trials are reported in a section of their own, not as experiments
    print_result: Callable                 # (summary, clock, open_db) -> None: `gazelab trial`'s lines
    experiment_lines: Callable | None      # (con, sweep name, experiment, failed) -> lines; None: objects placed per cell
    conformance: bool                      # the conformance suite's scripted services play it (orchestrator/conformance/)


def _pickplace_arm():
    from services.arm.service import ArmService
    return ArmService


def _johansson_arm():
    from services.arm.johansson_service import JohanssonArmService
    return JohanssonArmService


def _rewards_arm():
    from services.arm.rewards_service import RewardsArmService
    return RewardsArmService


def _print_pickplace(s: dict, clock: str, open_db) -> None:
    print(f"  objects placed {s['objects_placed']} in {s['sim_time_s']:.0f} s "
          f"{'of real time' if clock == 'wall' else 'simulated'} "
          f"({s['wall_s']:.2f} s wall), fixations {s['fixations']}")
    for arm in ("left", "right"):
        print(f"  {arm} arm: {s['actions'][arm]} actions, {s['failures'][arm]} failed")


def _print_rewards(s: dict, clock: str, open_db) -> None:
    """A rewards trial (Sec. 6): pick & place's lines, then its fixations and placements per kind
    and the reward collected (orchestrator/measures/rewards.py, from the stored event log)."""
    _print_pickplace(s, clock, open_db)
    from orchestrator.measures.rewards import measures
    con = open_db()
    try:
        rows = con.execute("SELECT source, kind, data FROM events WHERE trial_id=? ORDER BY seq",
                           (s["trial_id"],)).fetchall()
    finally:
        con.close()
    m = measures([{"source": src, "kind": kind, "data": json.loads(data)} for src, kind, data in rows])
    for k in ("HRLU", "LRHU"):
        print(f"  {k}: {m['fixations'][k]} fixations ({m['share'][k]:.0%} of all fixations), "
              f"{m['placed'][k]} placed")
    print(f"  reward collected {m['reward']:g}")


def _print_johansson(s: dict, clock: str, open_db) -> None:
    """A Johansson trial's measures as stored (Sec. 5.2; the `johansson` table)."""
    con = open_db()
    try:
        row = con.execute("SELECT sequence, sequence_raw, distance, distance_raw, fixations, duration_s, completed, "
                          "phases FROM johansson WHERE trial_id=?", (s["trial_id"],)).fetchone()
    finally:
        con.close()
    seq, raw, dist, dist_raw, fixations, duration, completed, phases = row
    done = "task done" if completed else f"task NOT done within the {s['sim_time_s']:.0f} s limit"
    print(f"  {done}: duration {duration:.1f} s simulated ({s['wall_s']:.2f} s wall), fixations {fixations}, "
          f"{s['actions']['right']} actions ({s['failures']['right']} failed)")
    print(f"  fixation sequence {seq or '-'}  (raw {raw or '-'})")
    print(f"  Levenshtein distance to the human gbotos: {dist} merged, {dist_raw} raw")
    for name, (t0, t1) in json.loads(phases).items():
        print(f"  phase {name:15s} {t0:7.2f} - {t1:7.2f} s")


def johansson_table(con, sweep_name: str, exp, failed: int = 0) -> list[str]:
    """Johansson's task per strategy: trials measured, tasks done, median fixations, median task
    duration of the tasks done, mean Levenshtein distance to gbotos (the johansson table)."""
    have = {r[1] for r in con.execute("PRAGMA table_info(johansson)")}
    head = f"experiment {exp.name} (Johansson's task, Sec. 5.2)" + (f"; {failed} failed" if failed else "")
    if not have:
        return [head, "no Johansson measures in the store (no johansson table)"]
    rows = con.execute("SELECT t.strategy, j.fixations, j.duration_s, j.completed, j.distance FROM trials t "
                       "JOIN johansson j USING (trial_id) WHERE t.sweep=? AND t.experiment=? AND t.status='completed'",
                       (sweep_name, exp.name)).fetchall()
    lines = [head, f"{'strategy':<12}{'trials':>8}{'task done':>11}{'med. fix.':>11}{'med. dur. s':>13}{'mean dist.':>12}"]
    for s in exp.strategies:
        r = [x for x in rows if x[0] == s]
        done = [x[2] for x in r if x[3] and x[2] is not None]
        lines.append(f"{s:<12}{len(r):>8}{len(done):>11}"
                     + (f"{statistics.median(x[1] for x in r):>11g}" if r else f"{'-':>11}")
                     + (f"{statistics.median(done):>13.1f}" if done else f"{'-':>13}")
                     + (f"{sum(x[4] for x in r) / len(r):>12.2f}" if r else f"{'-':>12}"))
    return lines


HOOKS: dict[str, TaskHooks] = {
    "pickplace": TaskHooks(task_named("pickplace"), _pickplace_arm, own_measures=False, own_section=False,
                           print_result=_print_pickplace, experiment_lines=None, conformance=True),
    "johansson": TaskHooks(task_named("johansson"), _johansson_arm, own_measures=True, own_section=True,
                           print_result=_print_johansson, experiment_lines=johansson_table, conformance=False),
    "rewards": TaskHooks(task_named("rewards"), _rewards_arm, own_measures=False, own_section=True,
                         print_result=_print_rewards, experiment_lines=None, conformance=False),
}


def task_hooks(name: str | None) -> TaskHooks:
    """The orchestrator's hooks of the task of this name ("" or None: the default task)."""
    return HOOKS[task_named(name).name]


def plays_conformance(name) -> bool:
    """Whether the conformance suite can play the task of this name (False for a name no task has)."""
    hooks = HOOKS.get(name)
    return hooks is not None and hooks.conformance


def rewards_section(name) -> bool:
    """Whether a stored trial of the task of this name is reported in the rewards task's section
    (orchestrator/report/rewards.py), not Johansson's."""
    return name == "rewards"


def own_section(name) -> bool:
    """Whether a stored trial of the task of this name is reported in its task's own section."""
    hooks = HOOKS.get(name)
    return hooks is not None and hooks.own_section
