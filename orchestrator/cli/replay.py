"""`gazelab replay`: pictures of one stored trial, as the paper's Fig. 1(c-f) draws one
(orchestrator/report/replay.py)."""
from __future__ import annotations

from pathlib import Path

from orchestrator.cli.args import fmt
from protocol.errors import UsageError


def register(sub) -> None:
    p = sub.add_parser("replay", formatter_class=fmt, help="draw a stored trial from above: a PNG of one moment, a GIF or MP4 of a span",
                       description="Draw a stored trial as the paper's Fig. 1(c-f): the table from above with each "
                                   "landmark's particle cloud (thinned, as stored after each fixation), its 2-sigma "
                                   "ellipse and its true position (faint), the field of view of the last fixation "
                                   "and the next one chosen (x), each arm's hand and action, the scores the gaze "
                                   "logged for its choice (each arm's best candidate) and a time line of fixations "
                                   "and actions. A .png draws one moment (--at); a .gif or .mp4 one picture per "
                                   "fixation from --from to --to.")
    p.add_argument("trial_id", help="the stored trial (gazelab results list)")
    p.add_argument("--out", required=True, help="FILE.png, FILE.gif or FILE.mp4")
    p.add_argument("--at", type=float, default=None,
                   help="PNG: the sim time (s) to draw; the state after the last fixation that ended by then "
                        "(default: the last fixation by the middle of the trial)")
    p.add_argument("--from", dest="t_from", type=float, default=None, help="GIF/MP4: first sim time (s; default 0)")
    p.add_argument("--to", dest="t_to", type=float, default=None, help="GIF/MP4: last sim time (s; default the trial's end)")
    p.add_argument("--db", default="results.db", help="SQLite results store (opened read-only)")
    p.set_defaults(run=cmd_replay)


def cmd_replay(args) -> int:
    from orchestrator.report import replay
    from orchestrator.report.selection import connect_ro

    out = Path(args.out)
    ext = out.suffix.lower()
    if ext not in replay.FORMATS:
        raise UsageError(f"gazelab replay: --out {args.out}: unknown extension {ext or '(none)'!r}; "
                         "give FILE.png, FILE.gif or FILE.mp4")
    if ext == ".png" and (args.t_from is not None or args.t_to is not None):
        raise UsageError("gazelab replay: --from/--to draw a span: give --out FILE.gif or FILE.mp4 (a .png takes --at)")
    if ext != ".png" and args.at is not None:
        raise UsageError("gazelab replay: --at draws one moment: give --out FILE.png (a .gif or .mp4 takes --from/--to)")
    if out.parent != Path("") and not out.parent.is_dir():
        raise UsageError(f"gazelab replay: --out {args.out}: folder {out.parent} does not exist")
    con = connect_ro(args.db)
    try:
        trial = replay.load(con, args.trial_id)
    finally:
        con.close()
    span = None
    if ext == ".png":
        if args.at is not None:
            replay.check_time(trial, args.at, "--at")
    else:
        lo = 0.0 if args.t_from is None else args.t_from
        hi = trial.end if args.t_to is None else args.t_to
        replay.check_time(trial, lo, "--from")
        replay.check_time(trial, hi, "--to")
        if lo > hi:
            raise replay.ReplayError(f"--from {lo:g} is after --to {hi:g}")
        span = (lo, hi)
    try:
        res = replay.write(trial, out, at=args.at, span=span)
    except OSError as e:
        raise replay.ReplayError(f"--out {args.out}: cannot write it ({e.strerror or e})") from None
    what = f"t = {res['times'][0]:.2f} s" if res["frames"] == 1 else \
        f"{res['frames']} pictures, one per fixation, {res['times'][0]:.2f}-{res['times'][-1]:.2f} s"
    print(f"{res['path']}: trial {trial.trial_id} ({trial.config.get('strategy')}), {what}"
          + ("" if trial.snapshots else "; no clouds stored for this trial (stored before schema 5)"))
    return 0
