"""`gazelab report` and `gazelab analyze`: the paper's figures, statistics and claims, and the
mechanism figures, of stored trials (orchestrator/report/)."""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from orchestrator.cli.args import fmt, selection_args


def register(sub) -> None:
    rp = sub.add_parser("report", formatter_class=fmt, help="the paper's figures, statistics and claims for stored trials",
                        description="Write report.html (self-contained) and report.md with PNG figures: per experiment "
                                    "the Fig. 4b/5b/6b panels, means and 95% CIs, the two-way ANOVA, RUG's t-tests, "
                                    "the mechanism figures and the verdicts on the paper's claims (Sec. 4); for trials of "
                                    "Johansson's task (gazelab sweep johansson) its own section: the fixation "
                                    "probabilities over the action phases (Fig. 8b-f), the Levenshtein distances "
                                    "(Fig. 8g), the one-way ANOVA, medians beside the paper's and the claims of "
                                    "Sec. 5.2-5.3; for trials of the rewards task (gazelab sweep rewards, Sec. 6) its own "
                                    "section: the shares of fixations on HRLU and LRHU objects per strategy with 95% "
                                    "CIs, Welch's t-test of RU against RUG, the reward collected and the verdict on "
                                    "the paper's prediction.")
    selection_args(rp)
    rp.add_argument("--out", required=True, help="folder for report.html, report.md and the figures")
    an = sub.add_parser("analyze", formatter_class=fmt, help="mechanism figures of stored trials, per strategy",
                        description="For stored trials grouped by strategy: fresh looks at reach/grasp targets, "
                                    "P(success), real success rates, idle arm time, fixations on containers and repeated, "
                                    "gaze allocation between arms; then per condition and strategy the calibration of "
                                    "P(success) (Eq. 2) against realised success: reliability bins, ECE, and its causes.")
    selection_args(an)
    an.add_argument("--where", default=None, help="an SQL condition on table trials, e.g. \"threshold_cm = 1.0\"")
    an.add_argument("--json", action="store_true", help="print the figures as JSON")
    rp.set_defaults(run=cmd_report)
    an.set_defaults(run=cmd_analyze)


def cmd_analyze(args) -> int:
    from orchestrator.report import analyze, calibration
    from orchestrator.report.claims import NAMES
    from orchestrator.report.selection import (SelectionError, calibrations, connect_ro, load_events, mechanisms,
                                               select_trials)

    con = connect_ro(args.db)
    try:
        trials = select_trials(con, args.sweep, args.where)
        n_failed = int((trials.status != "completed").sum())
        if n_failed == len(trials):
            raise SelectionError(f"all {len(trials)} selected trials failed; nothing to analyse")
        events = load_events(con, trials[trials.status == "completed"].trial_id)
        figs = mechanisms(con, trials, events)
        cal, causes = calibrations(trials, events)
    finally:
        con.close()
    if args.json:
        print(json.dumps({"db": args.db, "sweep": args.sweep, "where": args.where,
                          "trials": len(trials) - n_failed, "failed": n_failed, "strategies": figs,
                          "calibration": {c: {s: calibration.to_json(r) for s, r in g.items()} for c, g in cal.items()},
                          "calibration_causes": causes},
                         indent=2, sort_keys=True))
        return 0
    print(f"{len(trials) - n_failed} completed trials from {args.db}"
          + (f", sweep {args.sweep}" if args.sweep else "") + (f", where {args.where}" if args.where else "")
          + (f" ({n_failed} failed, not used)" if n_failed else ""))
    rows = analyze.format_table(figs)
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    for r in rows:
        print(r[0].ljust(widths[0]) + "".join(c.rjust(w + 2) for c, w in zip(r[1:], widths[1:])))
    print("\n".join(calibration.text_lines(cal, NAMES, causes)))
    return 0


def cmd_report(args) -> int:
    from orchestrator.report import document as report
    from orchestrator.tasks import own_section, rewards_section
    from orchestrator.report.selection import (SelectionError, calibrations, connect_ro, load_events, load_johansson,
                                               mechanisms, select_trials)

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise SelectionError(f"--out {args.out} is a file; give a folder for report.html, report.md and the figures")
    con = connect_ro(args.db)
    try:
        trials = select_trials(con, args.sweep)
        rew = trials.task.map(rewards_section).astype(bool)      # orchestrator/tasks.py: the rewards task
        joh = trials.task.map(own_section).astype(bool) & ~rew   # Johansson's task
        johansson = load_johansson(con, trials) if joh.any() else None
        rewards = None
        if rew.any():
            from orchestrator.report import rewards as rewards_report
            rt = trials[rew]
            rewards = rewards_report.frame(rt, load_events(con, rt[rt.status == "completed"].trial_id))
        exps = report.experiments(trials[~joh & ~rew]) if (~joh & ~rew).any() else []
        for e in exps:
            events = load_events(con, e.trials[e.trials.status == "completed"].trial_id)
            e.mechanisms = mechanisms(con, e.trials, events)
            cal, causes = calibrations(e.trials, events, lambda r, e=e: f"{e.axis} {r.value}")
            keys = [f"{e.axis} {v}" for v in e.values if f"{e.axis} {v}" in cal]
            e.calibration = {k: cal[k] for k in keys}
            e.calibration_causes = {k: causes[k] for k in keys}
        from orchestrator.report import pictures
        from orchestrator.report.document import strategy_order
        pp = ~joh & ~rew                     # the pictures are of pick & place's default condition
        pics = pictures.blocks(con, trials[pp], strategy_order(trials[pp].strategy.unique())) if pp.any() else []
    finally:
        con.close()
    done = int((trials.status == "completed").sum())
    created = sorted(trials.created.dropna())
    header = {"db": args.db, "sweep": args.sweep or "all sweeps (" + ", ".join(sorted({s or "''" for s in trials.sweep})) + ")",
              "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "trials": len(trials), "completed": done,
              "failed": len(trials) - done, "interfered": int(trials.interference.fillna("").astype(bool).sum()),
              "stored_from": created[0] if created else "-",
              "stored_to": created[-1] if created else "-"}
    try:
        written = report.write(report.build(exps, header, johansson, rewards, pictures=pics), out)
    except OSError as e:
        raise SelectionError(f"--out {args.out}: cannot write the report ({e.strerror})") from None
    print(f"report of {len(trials)} trials ({done} completed) in {len(exps)} experiment(s)"
          + (f" and Johansson's task ({len(johansson.trials)} trials)" if johansson is not None else "")
          + (f" and the rewards task ({len(rewards.trials)} trials)" if rewards is not None else "") + ": "
          f"{written[0]} (self-contained), {written[1]} with {len(written) - 2} PNG figure(s)", file=sys.stdout)
    return 0
