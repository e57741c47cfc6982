"""`gazelab trial`: one trial, run, stored and printed (Sec. 1.2, 3; Sec. 5 for Johansson's task)."""
from __future__ import annotations

import json
import sys

from orchestrator.cli.args import SEED, fmt, parse_settings
from protocol.config import DEFAULT_TASK
from protocol.errors import ConfigError, UsageError


def register(sub) -> None:
    t = sub.add_parser("trial", formatter_class=fmt, help="run one trial and store it",
                       description="Run one pick & place trial (Sec. 1.2, 3) and store it in the results store.")
    t.add_argument("--task", default=DEFAULT_TASK, help="task: pickplace (Sec. 4, two arms, 5 min) or johansson (Sec. 5, one arm: reach, lift the bar round the obstacle, touch the target, put it back; ends when done or at --duration) or rewards (Sec. 6: pick & place with high-reward, low-uncertainty and low-reward, high-uncertainty objects, robots/tasks/rewards.toml)")
    t.add_argument("--strategy", default="roundrobin", help="gaze strategy: unc, ru, rug (Sec. 3.5), random, roundrobin (Sec. 4); oracle: the "
                        "upper bound (not in the paper), memory holds the true positions")
    t.add_argument("--threshold", type=float, default=1.0, help="reach/grasp threshold, cm, in (0, 100] (Sec. 4.1)")
    t.add_argument("--noise", type=float, default=1.0, help="observation-noise factor, in (0, 100] (Sec. 4.2)")
    t.add_argument("--fov", default="60x40", help="field of view HxV, degrees (Sec. 4.3), within the camera's range: 6x4 to 60x40")
    t.add_argument("--seed", type=SEED, default=1, help="trial seed in [0, 2^63): the same seed gives the same trial")
    t.add_argument("--duration", type=float, default=300.0,
                   help="simulated seconds, in [1, 900]: the most the spawner surely serves (docs/choices.md)")
    t.add_argument("--range-mode", choices=("support_plane", "belief"), default="support_plane",
                   help="perception's range to a landmark: where the viewing ray meets its believed height, or "
                        "the distance to its belief mean (Sec. 3.4.1's wording; see docs/choices.md)")
    t.add_argument("--visual-search", choices=("on", "off"), default="off",
                   help="the visual-search perceptual action of Sec. 4.3 (Eq. 9): look for objects not yet in memory")
    t.add_argument("--frames", choices=("detections", "images"), default="detections",
                   help="what the camera sends: detections, the landmarks' pixel centroids projected by the "
                        "simulator; images, RGB pictures SAPIEN renders on the CPU, in which perception finds the "
                        "landmarks with OpenCV (needs Vulkan: deploy/install-lavapipe.sh)")
    t.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                   help="any other trial setting, e.g. --set arm_decisions=on_action_end --set current_value=cached "
                        "(the readings of the paper kept as switches: docs/choices.md, 'Switches'), or --set lookahead_kernel=fused "
                        "(the look-ahead's compiled kernels: the same model, other floating-point bits); repeatable")
    t.add_argument("--transport", choices=("local", "zenoh"), default="local",
                   help="local: all services in this process; zenoh: each its own process via a router")
    t.add_argument("--driver", default="sapien",
                   help="the robot's driver, by its registered name (entry point group gazelab.drivers; "
                        "gazelab's own: sapien, kinematic, ros2 (docs/ros2.md))")
    t.add_argument("--clock", choices=("sim", "wall"), default="sim",
                   help="sim: discrete-event simulated time, deterministic (sweeps); wall: real time, services "
                        "answer as they can and fixations and actions take the time they really take "
                        "(a --duration of 300 takes 5 minutes)")
    t.add_argument("--tap", default=None, metavar="FILE",
                   help="with --transport zenoh: record every message on the trial's router to FILE (JSON lines, "
                        "as `gazelab tap`; check it with `gazelab tap --check FILE`)")
    t.add_argument("--db", default="results.db", help="SQLite results store")
    t.add_argument("--json", action="store_true", help="print the summary as JSON")
    t.set_defaults(run=cmd_trial)


NOT_STORED = 3      # exit status: the trial ran to its end but its row could not be written


def _config(args, **over) -> "TrialConfig":
    from orchestrator.run.installed import check_installed
    from protocol.config import TrialConfig, parse_fov

    kw = dict(task=args.task, strategy=args.strategy, threshold_cm=args.threshold, noise=args.noise,
              fov=parse_fov(args.fov), seed=args.seed, duration_s=args.duration,
              range_mode=getattr(args, "range_mode", "support_plane"),
              visual_search=getattr(args, "visual_search", "off"), frames=getattr(args, "frames", "detections"))
    for name in ("driver", "clock"):            # trial only: a sweep runs the default driver in sim time
        if getattr(args, name, None) is not None:
            kw[name] = getattr(args, name)
    return check_installed(TrialConfig(**{**kw, **parse_settings(getattr(args, "set", None)), **over}))


def cmd_trial(args) -> int:
    from orchestrator.results.store import StoreError, check_writable, open_store, store_trial
    from orchestrator.run.trial import run_trial

    config = _config(args)                     # ConfigError -> exit 2, nothing stored
    from orchestrator.run.trial import models_error
    if (why := models_error(config)) is not None:
        raise ConfigError(why)                 # a model made for another robot: exit 2, what to relearn
    if config.frames == "images" and args.transport == "local":
        from robots.sapien_sim.render import vulkan_problem
        if (problem := vulkan_problem()) is not None:
            raise ConfigError(f"--frames images: {problem}")     # exit 2, nothing run or stored
    check_writable(args.db)                    # StoreError -> exit 2 before any work
    if args.tap is not None and args.transport != "zenoh":
        raise UsageError("--tap records the trial's router: give --transport zenoh")
    res = run_trial(config, args.transport, tap=args.tap)
    s = res.summary
    try:
        con = open_store(args.db)
        try:
            store_trial(con, config.to_dict(), res.summary, res.events, res.transport, snapshots=res.snapshots)
        finally:
            con.close()
    except StoreError as e:
        # the trial is not lost: its summary goes to stdout, the error names it
        print(json.dumps(s, sort_keys=True, default=str))
        print(f"gazelab trial: trial {s['trial_id']} ran ({s['status']}) but is NOT stored in {args.db}: {e}",
              file=sys.stderr)
        return NOT_STORED
    if args.json:
        print(json.dumps(s, sort_keys=True, allow_nan=False))
    else:
        print(f"trial {s['trial_id']}  {s['task']}  strategy={s['strategy']}  seed={s['seed']}  "
              f"threshold={s['threshold_cm']} cm  noise={s['noise']}  fov={s['fov']}  "
              f"visual search {s['visual_search']}  [{res.transport}]")
        if s["status"] != "completed":
            print(f"  {s['status']}: {s['error']}")
        else:                                  # the task's own lines (orchestrator/tasks.py)
            from orchestrator.results.store import open_readonly
            from orchestrator.tasks import task_hooks
            task_hooks(s["task"]).print_result(s, config.clock, lambda: open_readonly(args.db))
        if s.get("rejected"):
            print("  rejected messages: " + ", ".join(f"{k} {v}" for k, v in s["rejected"].items()))
        print(f"  stored in {args.db}")
    return 0 if s["status"] == "completed" else 1
