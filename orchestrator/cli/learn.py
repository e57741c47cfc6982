"""`gazelab learn qtable|om|search`: the offline learning phase (Sec. 3.3, 3.4.1, 4.3)."""
from __future__ import annotations

import os
import sys
import time
from pathlib import Path

from orchestrator.cli.args import SEED, fmt, ranged
from protocol.config import DEFAULT_TASK
from protocol.errors import ConfigError


def register(sub) -> None:
    le = sub.add_parser("learn", formatter_class=fmt, help="the offline learning phase",
                        description="Learn the artefacts of the offline phase: the arms' Q-table (Sec. 3.3), the "
                                    "observation model (Sec. 3.4.1) or the visual search's probabilities "
                                    "(Sec. 4.3, Eq. 9). Writes a versioned file.")
    le.add_argument("what", choices=("qtable", "om", "search"), help="what to learn")
    le.add_argument("--task", default=DEFAULT_TASK, help="task (qtable): pickplace, johansson or rewards")
    le.add_argument("--out", default=None, help="output file (default: for --robot another than gazebot, the model "
                                                "cache, $GAZELAB_HOME/models/<sha16>/ (else ~/.cache/gazelab/models), "
                                                "where trials of that robot look; for gazebot the shipped artefact's "
                                                "name in the cwd)")
    le.add_argument("--seed", type=SEED, default=0, help="seed, in [0, 2^63)")
    le.add_argument("--robot", default="", metavar="NAME|PATH",
                    help="the robot description to learn for: a shipped or registered (gazelab.robots) name, or the "
                         "path of a .toml file (default gazebot); the model records its sha256")
    le.add_argument("--episodes", type=int, default=None, help="Q-learning episodes (qtable), in [1, 10^7]")
    le.add_argument("--trials", type=ranged(int, 1, 1000), default=None, help="simulated trials per FoV (search; default 4)")
    le.add_argument("--rule", choices=("sequential-clear", "uniform-start"), default="sequential-clear",
                    help="qtable: the learning episodes (docs/choices.md); uniform-start is the ablation's alternative")
    le.add_argument("--discount-unit", choices=("second", "decision"), default="second",
                    help="qtable: Eq. (1)'s gamma^k with k the action's duration in s, or gamma per decision (docs/choices.md)")
    le.add_argument("--range-mode", choices=("support_plane", "belief"), default="support_plane",
                    help="perception's range estimate the OM is learnt through (om)")
    le.set_defaults(run=cmd_learn)


def cmd_learn(args) -> int:
    from tqdm import tqdm

    from robots.description import DescriptionError, robot_named
    from robots.tasks.registry import TASKS as QTABLE_TASKS    # the tasks `learn qtable` knows
    from services.models import cached_path, is_gazebot

    if args.episodes is not None and not 1 <= args.episodes <= 10 ** 7:
        raise ConfigError(f"--episodes must be in [1, 10^7], got {args.episodes}")
    if args.what == "qtable" and args.task not in QTABLE_TASKS:
        raise ConfigError(f"unknown task {args.task!r}; choose one of: {', '.join(QTABLE_TASKS)}")
    if (args.what == "qtable" and not QTABLE_TASKS[args.task].learning_variants
            and getattr(args, "rule", "sequential-clear") != "sequential-clear"):
        raise ConfigError("--rule is for pickplace: johansson has one learning-episode rule")
    if args.out is not None:                  # checked before the learning runs, not after
        out = Path(args.out)
        if out.is_dir():
            raise ConfigError(f"--out {out} is a directory; give a file name")
        if not out.parent.is_dir():
            raise ConfigError(f"--out {out}: folder {out.parent} does not exist")
        if not os.access(out.parent, os.W_OK):
            raise ConfigError(f"--out {out}: folder {out.parent} is not writable")
    try:
        robot = robot_named(args.robot)
    except DescriptionError as e:
        raise ConfigError(str(e)) from None

    def default_out(shipped: Path) -> Path:
        """The model cache for a robot other than gazebot (where its trials look), else the cwd."""
        if is_gazebot(args.robot):
            return Path(shipped.name)
        path = cached_path(shipped, robot)
        path.parent.mkdir(parents=True, exist_ok=True)
        return path
    bar = None

    def progress(done, total):
        nonlocal bar
        if bar is None:
            bar = tqdm(total=total, desc=f"learn {args.what}", file=sys.stderr)
        bar.total = total         # the Q-learner's total shrinks to the episodes run once its policy is stable
        bar.n = done
        bar.refresh()

    t0 = time.perf_counter()
    if args.what == "om":
        from services.perception.learn import learn_om
        from services.perception.observation_model import shipped_path
        from services.perception.triangulation import PerceptionParams
        om = learn_om(robot, PerceptionParams.of(robot, range_mode=args.range_mode), seed=args.seed, progress=progress)
        out = Path(args.out) if args.out else default_out(shipped_path(args.range_mode))
        om.save(out)
        what = f"observation model: {om.n_bins} densities"
    elif args.what == "search":
        from orchestrator.run.search_trials import learn_search_in_sim
        from services.gaze.learn_search import TRIALS_PER_FOV
        from services.gaze.search import DEFAULT_PATH
        if args.trials is not None and args.trials < 1:
            raise ConfigError("--trials must be >= 1")
        model = learn_search_in_sim(robot, seed=args.seed, trials=args.trials or TRIALS_PER_FOV, progress=progress)
        out = Path(args.out) if args.out else default_out(DEFAULT_PATH)
        model.save(out)
        what = f"visual search model: P(obj_new | vm) and P(obj_seeing | p_vs) for {len(model.fovs)} FoVs"
    else:
        from services.arm.qlearning import learn_qtable
        kw = {} if args.episodes is None else {"episodes": args.episodes}
        if args.episodes is not None and args.episodes < 1:
            raise ConfigError("--episodes must be >= 1")
        from services.arm.qlearning import qtable_path
        rule = getattr(args, "rule", "sequential-clear")
        unit = getattr(args, "discount_unit", "second")
        if unit != "second" and not QTABLE_TASKS[args.task].learning_variants:
            raise ConfigError("--discount-unit is for --task pickplace")
        q = learn_qtable(robot, seed=args.seed, progress=progress, task=args.task, rule=rule, discount_unit=unit, **kw)
        out = Path(args.out) if args.out else default_out(qtable_path(args.task, rule, unit))
        q.save(out)
        what = f"Q-table: {q.q.shape[0]} states x {q.q.shape[1]} actions"
    if bar is not None:
        bar.close()
    print(f"wrote {out} ({what}) in {time.perf_counter() - t0:.1f} s")
    return 0
