"""`gazelab conformance`: a robot driver checked against the protocol (docs/robot-driver.md)."""
from __future__ import annotations

import os
import shutil

from orchestrator.cli.args import SEED, fmt, parse_settings, ranged
from orchestrator.tasks import plays_conformance as plays
from protocol.config import DEFAULT_TASK
from protocol.errors import ConfigError


EXTERNAL_ASSIGNS = "kinematic"      # what an external command's assignments name in config.driver, unless --set driver=


def register(sub) -> None:
    cf = sub.add_parser("conformance", formatter_class=fmt, help="check a robot driver against the protocol",
                        description="Start a driver and play the services' side of the protocol against it "
                                    "(PROTOCOL.md): the assignment, the start, commands for each arm and the gaze, "
                                    "bad commands it must reject, and the end. Three short trials: one per arm timing "
                                    "(arm_decisions after_fixation and on_action_end), and one whose answers stop, "
                                    "which the driver must fail within its response timeout. Prints each check as PASS or "
                                    "FAIL with the reason; exits 1 if any fails. docs/robot-driver.md explains the checks.")
    cf.add_argument("--driver", default="kinematic",
                    help="a registered driver's name (gazelab's own: sapien, kinematic, ros2), run in this process (or with --process as "
                         "`gazelab serve sim`), or a COMMAND that starts an external driver joining a router: "
                         "{router} and {secrets} in it are filled in (also in $GAZELAB_ROUTER, $GAZELAB_SECRETS); "
                         "its assignments name driver=kinematic in config.driver unless --set driver=NAME")
    cf.add_argument("--process", action="store_true", help="run a registered driver as its own process over Zenoh")
    cf.add_argument("--clock", choices=("sim", "wall"), default="sim",
                    help="sim: the discrete-event clock; wall: real time (each trial then takes --duration seconds)")
    cf.add_argument("--duration", type=ranged(float, 10.0, 900.0), default=40.0, help="trial seconds per trial, in [10, 900]")
    cf.add_argument("--seed", type=SEED, default=1, help="trial seed")
    cf.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="any other trial setting (as `gazelab trial --set`), e.g. --set threshold_cm=2")
    cf.add_argument("--timeout", type=ranged(float, 1.0, 3600.0), default=60.0,
                    help="wall seconds to wait for an external driver to join, and for any message")
    cf.add_argument("--tap", default=None, metavar="FILE",
                    help="over Zenoh (--process or a command): record every message on the router to FILE, as "
                         "`gazelab tap` does (the bad ones the suite sends included; `gazelab tap --check FILE`)")
    cf.set_defaults(run=cmd_conformance)


def cmd_conformance(args) -> int:
    """`gazelab conformance`: the checks of orchestrator/conformance/harness.py, one line each."""
    from orchestrator.conformance import harness as conformance
    from orchestrator.conformance.checks import Check
    from orchestrator.run.installed import check_installed
    from protocol.config import TrialConfig
    from robots.registry import driver_names

    DRIVERS = driver_names()

    name = args.driver.strip()
    if not name:
        raise ConfigError("--driver needs a driver name or a command")
    registered = name in DRIVERS
    if not registered and " " not in name and not os.path.exists(name) and not shutil.which(name):
        raise ConfigError(f"--driver {name!r} is neither a registered driver ({', '.join(DRIVERS)}) nor a command "
                          f"found on PATH")
    if args.tap is not None and registered and not args.process:
        raise ConfigError("--tap records a router's traffic: give --process (or an external command)")
    if args.process and not registered:
        raise ConfigError("--process runs a registered driver as its own process; a command always is one")
    settings = parse_settings(args.set)
    if args.clock == "wall" and args.duration < 20:
        raise ConfigError(f"--duration {args.duration:g} is too short on the wall clock: a scripted pick & place "
                          "takes 10 to 20 real seconds; give --duration 20 or more")
    if not plays(settings.get("task", DEFAULT_TASK)):
        raise ConfigError("the conformance suite plays the pick & place task (its scripted services know no other)")
    if settings.get("frames", "detections") != "detections":
        raise ConfigError("the conformance suite reads detection frames; image frames are checked against them by "
                          "the test suite (tests/drivers/test_frames.py)")
    config = check_installed(TrialConfig(**{"seed": args.seed, "duration_s": args.duration, "clock": args.clock,
                                            "driver": EXTERNAL_ASSIGNS, **settings,
                                            **({"driver": name} if registered else {})}))
    where = ("in this process" if registered and not args.process else
             "as `gazelab serve sim` over Zenoh" if registered else "over Zenoh")
    print(f"conformance of driver {name!r} ({where}, {config.clock} clock): 3 trials of {config.duration_s:g} s (seed {config.seed}): arm_decisions after_fixation, on_action_end, and one left unanswered", flush=True)
    if not registered:
        # an external driver is assigned a config like any sim worker; its `driver` field is what
        # gazelab's own `serve sim` would build, and the command may read or ignore it
        print(f"the assignments name driver={config.driver} in config.driver "
              f"({'given by --set driver' if 'driver' in settings else 'the default'}; change it with "
              f"--set driver=NAME): the command {name!r} is the driver under test whatever that field says", flush=True)
    try:
        if registered and not args.process:
            checks = conformance.run_local(config)
        else:
            checks = conformance.run_zenoh(config, None if registered else name, timeout_s=args.timeout, tap=args.tap)
    except RuntimeError as e:
        checks = [Check("the driver joins the router", False, str(e))]
    for c in checks:
        print(f"{'PASS' if c.ok else 'FAIL'}  {c.name}{'' if c.ok and not c.reason else ': ' + c.reason}")
    n_bad = sum(not c.ok for c in checks)
    print(f"{len(checks) - n_bad} passed, {n_bad} failed")
    return 1 if n_bad else 0
