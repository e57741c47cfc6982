"""The `gazelab` command line. Every verb has --help; bad input exits 2 with one line."""
from __future__ import annotations

import argparse
import os
import re
import signal
import sys
import warnings

warnings.filterwarnings("ignore", message=".*libvulkan.*")


class UsageError(Exception):
    """Bad input from the user: printed as one line, exit status 2."""


class Terminated(Exception):
    """SIGTERM or SIGHUP: unwinds like Ctrl-C, so a trial's processes are ended on the way out."""


MIN_LEASE_MS, MAX_LEASE_MS = 500, 600_000   # below 500 ms a busy process on a shared core can miss its keep-alives
ENDPOINT = re.compile(r"^(tcp|udp|tls|quic|ws)/(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9.-]+):(\d{1,5})$")


def endpoint(text: str) -> str:
    """A Zenoh locator such as tcp/127.0.0.1:7447 (argparse type)."""
    m = ENDPOINT.match(text)
    if not m or not 0 < int(m.group(3)) < 65536:
        raise argparse.ArgumentTypeError(f"{text!r} is not an endpoint like tcp/127.0.0.1:7447 (protocol/host:port)")
    return text


def ranged(kind, lo, hi, what=""):
    """An argparse type: a finite number of `kind` in [lo, hi]."""
    def parse(text):
        try:
            x = kind(text)
        except (TypeError, ValueError):
            raise argparse.ArgumentTypeError(f"invalid {kind.__name__} value: {text!r}") from None
        if not (lo <= x <= hi):        # also false for nan
            raise argparse.ArgumentTypeError(f"{text} is outside [{lo}, {hi}]{what}")
        return x
    parse.__name__ = kind.__name__
    return parse


def worker_id(text: str) -> str:
    if not re.fullmatch(r"[A-Za-z0-9_.-]{1,200}", text):
        raise argparse.ArgumentTypeError(f"{text!r} may only hold letters, digits, '_', '.', '-'")
    return text


SEED = ranged(int, 0, 2 ** 63 - 1, " (seeds are in [0, 2^63))")
DEFAULT_SECRETS = os.environ.get("GAZELAB_SECRETS", os.path.join("~", ".gazelab", "secrets"))


class Parser(argparse.ArgumentParser):
    def error(self, message):
        raise UsageError(f"{self.prog}: {message} (see {self.prog} --help)")


def _fmt(prog):
    return argparse.ArgumentDefaultsHelpFormatter(prog, max_help_position=32)


def _selection_args(p):
    """--db and --sweep of the verbs that read stored trials (report, analyze)."""
    p.add_argument("--db", default="results.db", help="SQLite results store (opened read-only)")
    p.add_argument("--sweep", default=None, help="only this sweep's trials (None: every stored trial)")


def _pool_args(p):
    p.add_argument("--retries", type=ranged(int, 0, 100), default=2,
                   help="zenoh: times a trial lost to its workers (a worker killed, frozen past its lease, cut "
                        "off) is run again on others; each loss is stored in table attempts")


def build_parser() -> Parser:
    p = Parser(prog="gazelab", formatter_class=_fmt,
               description="Gaze control for manipulation (Nunez-Varela & Wyatt 2013): run trials of a simulated "
                           "two-armed robot whose one gaze chooses where to look, store them, learn its models.")
    sub = p.add_subparsers(dest="verb", required=True, parser_class=Parser)

    t = sub.add_parser("trial", formatter_class=_fmt, help="run one trial and store it",
                       description="Run one pick & place trial (Sec. 1.2, 3) and store it in the results store.")
    t.add_argument("--task", default="pickplace", help="task: pickplace (Sec. 4, two arms, 5 min) or johansson (Sec. 5, one arm: reach, lift the bar round the obstacle, touch the target, put it back; ends when done or at --duration)")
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
                        "(the readings of the paper kept as switches: docs/choices.md, 'Switches'); repeatable")
    t.add_argument("--transport", choices=("local", "zenoh"), default="local",
                   help="local: all services in this process; zenoh: each its own process via a router")
    t.add_argument("--driver", default="sapien",
                   help="the robot's driver, by its registered name (entry point group gazelab.drivers; "
                        "gazelab's own: sapien)")
    t.add_argument("--clock", choices=("sim", "wall"), default="sim",
                   help="sim: discrete-event simulated time, deterministic (sweeps); wall: real time, services "
                        "answer as they can and fixations and actions take the time they really take "
                        "(a --duration of 300 takes 5 minutes)")
    t.add_argument("--db", default="results.db", help="SQLite results store")
    t.add_argument("--json", action="store_true", help="print the summary as JSON")

    s = sub.add_parser("sweep", formatter_class=_fmt, help="run the experiments of Sec. 4 (or a sweep file) as a sweep",
                       description="Run a sweep of trials on parallel worker processes, storing each trial as it "
                                   "ends, and print mean objects placed per strategy and value. Named sweeps: "
                                   "sensitivity (threshold 0.5-3.0 cm, Sec. 4.1), noise (1.0-2.5, Sec. 4.2), fov "
                                   "(60x40 to 25x20 with visual search, Sec. 4.3), paper (all three), quick (3 trials "
                                   "per strategy at the default condition); every strategy plus the oracle bound, "
                                   "15 trials of 300 s. johansson: Johansson's task (Sec. 5.2), the five strategies of "
                                   "the paper, 20 trials of at most 300 s each at 1.0 cm, noise 1.0, FoV 60x40. robustness: sensitivity "
                                   "and noise once per setting of the unknowns (camera noise x1 / x0.4, forgetting_clock, "
                                   "discount_unit; a variant camera's models are learnt first into .models/). Or a sweep "
                                   "file NAME.toml (README: sweep files).")
    s.add_argument("name", nargs="?", default="quick", help="sensitivity | noise | fov | paper | quick | ablation | johansson | robustness | FILE.toml")
    s.add_argument("--trials", type=ranged(int, 1, 10_000), default=argparse.SUPPRESS,
                   help="trials per strategy and value (default 15; quick 3, ablation 10, johansson 20, robustness 8)")
    s.add_argument("--duration", type=float, default=argparse.SUPPRESS,
                   help="simulated seconds per trial (default 300, Sec. 1.2; johansson 300)")
    s.add_argument("--workers", type=ranged(int, 1, 256), default=argparse.SUPPRESS,
                   help="trials run at once (default: one per core; --transport zenoh: two per core, each trial a set of "
                        "six workers in the local pool, as memory allows; with --router: as many as the pool has "
                        "workers for)")
    s.add_argument("--transport", choices=("local", "zenoh"), default="local",
                   help="local: each trial's services in one worker process; zenoh: each service its own process, "
                        "the trials formed from a pool of workers (its own on loopback, or --router's)")
    s.add_argument("--db", default="results.db", help="SQLite results store")
    s.add_argument("--resume", action="store_true",
                   help="finish a sweep already in the store: run only its trials not stored yet")
    s.add_argument("--seed-base", type=SEED, default=argparse.SUPPRESS, help="trial i of every cell has seed SEED_BASE + i (default 1)")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    _pool_args(s)
    s.add_argument("--router", type=endpoint, default=None,
                   help="zenoh: use the workers joined to this router (`gazelab serve KIND --connect ENDPOINT`) instead "
                        "of a local pool; waits while no full set of six is idle")
    s.add_argument("--secrets", default=DEFAULT_SECRETS, help="with --router: folder of the router's secrets; the sweep "
                   "logs in with orchestrator.cred (docs/security.md)")
    s.add_argument("--insecure", action="store_true", help="with --router: a router that asks no credentials")

    u = sub.add_parser("up", formatter_class=_fmt, help="router, local worker pool and sweeps on this machine",
                       description="The embedded default on one machine: start a Zenoh router on loopback and a "
                                   "pool of worker processes (six per trial at once: sim, perception, memory, two "
                                   "arms, gaze; --workers sets of them, default two per core as memory allows: a "
                                   "trial alone leaves a core idle a fifth of the time), run the sweeps on "
                                   "it one after the other, storing each trial as it ends, and say where the "
                                   "results are. The pool ends with the command. Same as `gazelab sweep NAME "
                                   "--transport zenoh` for each NAME, on one pool.")
    u.add_argument("sweeps", nargs="*", default=argparse.SUPPRESS, metavar="SWEEP", help="sweeps to run (default: quick): "
                   "sensitivity | noise | fov | paper | quick | ablation | FILE.toml")
    u.add_argument("--trials", type=ranged(int, 1, 10_000), default=argparse.SUPPRESS, help="trials per strategy and value (default 15; quick 3)")
    u.add_argument("--duration", type=float, default=argparse.SUPPRESS, help="simulated seconds per trial (default 300, Sec. 1.2)")
    u.add_argument("--seed-base", type=SEED, default=argparse.SUPPRESS, help="trial i of every cell has seed SEED_BASE + i (default 1)")
    u.add_argument("--workers", type=ranged(int, 1, 256), default=argparse.SUPPRESS,
                   help="trials at once: sets of six worker processes in the pool (default: two per core, at most "
                        "what half the available memory holds at 450 MB a set)")
    u.add_argument("--db", default="results.db", help="SQLite results store")
    u.add_argument("--resume", action="store_true", help="finish sweeps already in the store")
    u.add_argument("--quiet", action="store_true", help="no progress bar")
    _pool_args(u)

    sv = sub.add_parser("serve", formatter_class=_fmt, help="run one long-lived worker joined to a router",
                        description="A worker process: declares its liveliness and serves trials as assigned.")
    sv.add_argument("kind", choices=("sim", "perception", "memory", "arm", "gaze"), help="service kind")
    sv.add_argument("--connect", type=endpoint, default="tcp/127.0.0.1:7447", help="router endpoint")
    sv.add_argument("--id", type=worker_id, default=None, help="worker id: letters, digits, _ . - (default: kind-host-pid)")
    sv.add_argument("--lease-ms", type=ranged(int, MIN_LEASE_MS, MAX_LEASE_MS), default=1000,
                    help=f"Zenoh lease, in [{MIN_LEASE_MS}, {MAX_LEASE_MS}] ms: how soon a frozen worker is seen gone "
                         "(and its trial run again elsewhere); longer across a slow network (docs/deploy.md)")
    sv.add_argument("--cpu", type=int, default=None, help="run on this CPU only, as a batch task (the local cluster puts a trial's processes on one core)")
    sv.add_argument("--parent", type=int, default=None, help="exit once process PARENT is no longer this one's parent (the local cluster sets it)")
    sv.add_argument("--secrets", default=DEFAULT_SECRETS, help="folder of the router's secrets (0700): this worker logs in with its kind's KIND.cred (docs/security.md)")
    sv.add_argument("--insecure", action="store_true", help="join a router that asks no credentials (benchmarks; never on a shared host)")

    r = sub.add_parser("router", formatter_class=_fmt, help="run a Zenoh router",
                       description="A Zenoh router (the same Zenoh runtime in router mode).")
    r.add_argument("--listen", type=endpoint, default="tcp/127.0.0.1:7447", help="endpoint to listen on")
    r.add_argument("--connect", type=endpoint, action="append", default=[], metavar="ENDPOINT",
                   help="another router to link to (repeatable): workers and sweeps on either then reach each other; "
                        "only with --insecure, as Zenoh's access rules cannot follow a link between routers (docs/deploy.md)")
    r.add_argument("--cpu", type=int, default=None, help="run on this CPU only")
    r.add_argument("--parent", type=int, default=None, help="exit once process PARENT is no longer this one's parent")
    r.add_argument("--secrets", default=DEFAULT_SECRETS, help="folder (0700) of the users' secrets and the router's dictionary; made if missing (docs/security.md)")
    r.add_argument("--insecure", action="store_true", help="ask no credentials and check no access rules (benchmarks; never on a shared host)")

    cf = sub.add_parser("conformance", formatter_class=_fmt, help="check a robot driver against the protocol",
                        description="Start a driver and play the services' side of the protocol against it "
                                    "(PROTOCOL.md): the assignment, the start, commands for each arm and the gaze, "
                                    "bad commands it must reject, and the end. Three short trials: one per arm timing "
                                    "(arm_decisions after_fixation and on_action_end), and one whose answers stop, "
                                    "which the driver must fail within its response timeout. Prints each check as PASS or "
                                    "FAIL with the reason; exits 1 if any fails. docs/robot-driver.md explains the checks.")
    cf.add_argument("--driver", default="kinematic",
                    help="a registered driver's name (sapien, kinematic), run in this process (or with --process as "
                         "`gazelab serve sim`), or a COMMAND that starts an external driver joining a router: "
                         "{router} and {secrets} in it are filled in (also in $GAZELAB_ROUTER, $GAZELAB_SECRETS)")
    cf.add_argument("--process", action="store_true", help="run a registered driver as its own process over Zenoh")
    cf.add_argument("--clock", choices=("sim", "wall"), default="sim",
                    help="sim: the discrete-event clock; wall: real time (each trial then takes --duration seconds)")
    cf.add_argument("--duration", type=ranged(float, 10.0, 900.0), default=40.0, help="trial seconds per trial, in [10, 900]")
    cf.add_argument("--seed", type=SEED, default=1, help="trial seed")
    cf.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="any other trial setting (as `gazelab trial --set`), e.g. --set threshold_cm=2")
    cf.add_argument("--timeout", type=ranged(float, 1.0, 3600.0), default=60.0,
                    help="wall seconds to wait for an external driver to join, and for any message")

    le = sub.add_parser("learn", formatter_class=_fmt, help="the offline learning phase",
                        description="Learn the artefacts of the offline phase: the arms' Q-table (Sec. 3.3), the "
                                    "observation model (Sec. 3.4.1) or the visual search's probabilities "
                                    "(Sec. 4.3, Eq. 9). Writes a versioned file.")
    le.add_argument("what", choices=("qtable", "om", "search"), help="what to learn")
    le.add_argument("--task", default="pickplace", help="task (qtable): pickplace or johansson")
    le.add_argument("--out", default=None, help="output file (default: the shipped artefact's name in the cwd)")
    le.add_argument("--seed", type=SEED, default=0, help="seed, in [0, 2^63)")
    le.add_argument("--robot", default="", help="the shipped robot description to learn for (default gazebot); "
                                                "the model records its sha256")
    le.add_argument("--episodes", type=int, default=None, help="Q-learning episodes (qtable), in [1, 10^7]")
    le.add_argument("--trials", type=ranged(int, 1, 1000), default=None, help="simulated trials per FoV (search; default 4)")
    le.add_argument("--rule", choices=("sequential-clear", "uniform-start"), default="sequential-clear",
                    help="qtable: the learning episodes (docs/choices.md); uniform-start is the ablation's alternative")
    le.add_argument("--discount-unit", choices=("second", "decision"), default="second",
                    help="qtable: Eq. (1)'s gamma^k with k the action's duration in s, or gamma per decision (docs/choices.md)")
    le.add_argument("--range-mode", choices=("support_plane", "belief"), default="support_plane",
                    help="perception's range estimate the OM is learnt through (om)")

    rs = sub.add_parser("results", formatter_class=_fmt, help="query or export the results store",
                        description="List, show, query (read-only SQL) or export (CSV/Parquet) stored trials. The "
                                    "store is opened read-only, so this is safe while a sweep writes.")
    rs.add_argument("action", choices=("list", "show", "query", "export", "serve", "fetch"),
                    help="list | show ID | query SQL | export | serve (answer gazelab/@results/** on a router) | fetch KEY")
    rs.add_argument("arg", nargs="?", default=None, help="trial id (show), SQL (query) or a gazelab/@results/ key (fetch)")
    rs.add_argument("--connect", type=endpoint, default="tcp/127.0.0.1:7447", help="serve/fetch: router endpoint")
    rs.add_argument("--secrets", default=DEFAULT_SECRETS, help="serve/fetch: folder of the router's secrets; logs in "
                    "with orchestrator.cred, the one login allowed these keys (docs/security.md)")
    rs.add_argument("--insecure", action="store_true", help="serve/fetch: a router that asks no credentials")
    rs.add_argument("--timeout", type=ranged(float, 0.1, 600), default=5.0, help="fetch: seconds to wait for the reply")
    rs.add_argument("--db", default="results.db", help="SQLite results store")
    rs.add_argument("--format", choices=("csv", "parquet"), default="csv", help="export: file format")
    rs.add_argument("--events", action="store_true", help="export: also the event logs, to OUT's stem + .events")
    rs.add_argument("--out", default=None, help="export: the trials file (e.g. trials.csv)")
    rs.add_argument("--sweep", default=None, help="list/export: only this sweep's trials")

    rp = sub.add_parser("report", formatter_class=_fmt, help="the paper's figures, statistics and claims for stored trials",
                        description="Write report.html (self-contained) and report.md with PNG figures: per experiment "
                                    "the Fig. 4b/5b/6b panels, means and 95% CIs, the two-way ANOVA, RUG's t-tests, "
                                    "the mechanism figures and the verdicts on the paper's claims (Sec. 4); for trials of "
                                    "Johansson's task (gazelab sweep johansson) its own section: the fixation "
                                    "probabilities over the action phases (Fig. 8b-f), the Levenshtein distances "
                                    "(Fig. 8g), the one-way ANOVA, medians beside the paper's and the claims of "
                                    "Sec. 5.2-5.3.")
    _selection_args(rp)
    rp.add_argument("--out", required=True, help="folder for report.html, report.md and the figures")

    an = sub.add_parser("analyze", formatter_class=_fmt, help="mechanism figures of stored trials, per strategy",
                        description="For stored trials grouped by strategy: fresh looks at reach/grasp targets, "
                                    "P(success), real success rates, idle arm time, fixations on containers and repeated, "
                                    "gaze allocation between arms; then per condition and strategy the calibration of "
                                    "P(success) (Eq. 2) against realised success: reliability bins, ECE, and its causes.")
    _selection_args(an)
    an.add_argument("--where", default=None, help="an SQL condition on table trials, e.g. \"threshold_cm = 1.0\"")
    an.add_argument("--json", action="store_true", help="print the figures as JSON")

    pr = sub.add_parser("protocol", formatter_class=argparse.RawDescriptionHelpFormatter,
                        help="the wire protocol as data: JSON Schema, PROTOCOL.md's field tables",
                        description="The message schemas of protocol/schema.py, for a driver written in another "
                                    "language (docs/robot-driver.md).\n\n"
                                    "  schema  JSON Schema (draft 2020-12) of every message, or of the MESSAGE types named,\n"
                                    "          for a message in JSON-able form (msgpack decoded, numpy arrays as nested\n"
                                    "          lists). Printed, or --out FILE (one document), or --out DIR/ (one\n"
                                    "          <type>.schema.json per message and protocol.schema.json).\n"
                                    "  tables  the markdown field tables; --write puts them into protocol/PROTOCOL.md\n"
                                    "          between its markers, --check exits 1 if the file differs.\n\n"
                                    "examples:\n"
                                    "  gazelab protocol schema --out schemas/\n"
                                    "  gazelab protocol schema event arm_command gaze_command > driver.schema.json\n"
                                    "  gazelab protocol tables --write")
    pr.add_argument("action", choices=("schema", "tables"), help="schema | tables")
    pr.add_argument("messages", nargs="*", metavar="MESSAGE",
                    help="schema: message types (default: all of control, assign, ..., results)")
    pr.add_argument("--out", default=None, help="schema: a FILE, or a DIR/ for one file per message (default: print)")
    pr.add_argument("--write", action="store_true", help="tables: rewrite the tables in PROTOCOL.md")
    pr.add_argument("--check", action="store_true", help="tables: exit 1 if PROTOCOL.md's tables are not what the schemas give")
    pr.add_argument("--file", default=None, help="tables: the markdown file (default: protocol/PROTOCOL.md)")
    return p


def _on_terminate(signum, frame):
    for sig in (signal.SIGTERM, signal.SIGHUP, signal.SIGINT):     # once: the unwinding is not interrupted
        signal.signal(sig, signal.SIG_IGN)
    raise Terminated(signal.Signals(signum).name)


def main(argv=None) -> int:
    try:
        args = build_parser().parse_args(argv)
        rc = _run(args)
        sys.stdout.flush()           # a closed pipe shows here, inside the handlers below
        return rc
    except UsageError as e:
        print(str(e), file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("gazelab: interrupted", file=sys.stderr)
        return 130
    except Terminated as e:
        print(f"gazelab: terminated by {e}", file=sys.stderr)
        return 143
    except BrokenPipeError:
        # the reader went away (`gazelab results show ID | head`): end quietly
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0


def pin_cpu(cpu: int):
    """Keep this process (and the threads it will start) on one CPU, as a batch task.

    The processes of a trial pass one message along at a time; on a shared core, SCHED_BATCH
    keeps a woken receiver from preempting the sender while it finishes its handler, which
    saves a switch per hop (measured: 2700 -> 560 preemptions per 300 s trial, docs/results.md)."""
    allowed = sorted(os.sched_getaffinity(0))
    if cpu not in allowed:
        raise UsageError(f"--cpu {cpu} is not one of the CPUs this process may use ({', '.join(map(str, allowed))})")
    os.sched_setaffinity(0, {cpu})
    try:
        os.sched_setscheduler(0, os.SCHED_BATCH, os.sched_param(0))
    except (AttributeError, OSError):      # not Linux, or a sandbox that forbids it: pinned only
        pass


def _run(args) -> int:
    from protocol.config import ConfigError
    from orchestrator.security import SecurityError
    from orchestrator.store import StoreError

    if args.verb in ("trial", "sweep", "up"):
        # SIGTERM and SIGHUP unwind like SIGINT: a trial's router and workers are ended on the way
        # out (serve and router set their own handlers: they stop their loop, close the session)
        for sig in (signal.SIGTERM, signal.SIGHUP):
            signal.signal(sig, _on_terminate)
    try:
        if args.verb == "trial":
            from orchestrator.commands import cmd_trial
            return cmd_trial(args)
        if args.verb == "sweep":
            from orchestrator.commands import cmd_sweep
            return cmd_sweep(args)
        if args.verb == "protocol":
            from protocol.document import cmd_protocol
            if args.action == "tables" and args.messages:
                raise UsageError("tables takes no MESSAGE (see gazelab protocol --help)")
            if args.action == "schema" and (args.write or args.check or args.file):
                raise UsageError("--write, --check and --file are for tables, not schema (see gazelab protocol --help)")
            return cmd_protocol(args)
        if args.verb == "up":
            from orchestrator.commands import cmd_up
            return cmd_up(args)
        if args.verb in ("serve", "router") and args.cpu is not None:
            pin_cpu(args.cpu)
        if args.verb == "serve":
            from orchestrator.security import client_auth
            from orchestrator.worker import serve
            auth = None if args.insecure else client_auth(os.path.expanduser(args.secrets), args.kind)
            return serve(args.kind, args.connect, args.id, args.lease_ms, parent=args.parent, auth=auth)
        if args.verb == "router":
            from orchestrator.security import make_secrets, router_auth
            from orchestrator.worker import run_router
            if args.connect and not args.insecure:
                raise UsageError("--connect links routers that check no logins: add --insecure, on a "
                                 "network only you can reach (docs/deploy.md, 'Several hosts', says why)")
            auth = None if args.insecure else router_auth(make_secrets(os.path.expanduser(args.secrets)))
            return run_router(args.listen, parent=args.parent, auth=auth, connect=args.connect)
        if args.verb == "conformance":
            from orchestrator.commands import cmd_conformance
            return cmd_conformance(args)
        if args.verb == "learn":
            from orchestrator.commands import cmd_learn
            return cmd_learn(args)
        if args.verb in ("report", "analyze"):
            from orchestrator.report_cmd import cmd_analyze, cmd_report
            return (cmd_report if args.verb == "report" else cmd_analyze)(args)
        if args.verb == "results":
            from orchestrator.commands import cmd_results
            return cmd_results(args)
    except (ConfigError, StoreError, UsageError, SecurityError) as e:
        print(f"gazelab {args.verb}: {e}", file=sys.stderr)
        return 2
    except Exception as e:     # noqa: BLE001 - only Zenoh's own errors (a bad or busy endpoint) are the user's
        if type(e).__name__ != "ZError":
            raise
        where = (f"--listen {args.listen}" if args.verb == "router" else f"--router {args.router}"
                 if getattr(args, "router", None) else f"--connect {getattr(args, 'connect', '')}")
        msg = str(e).split(" at /")[0].replace("\n", " ")
        print(f"gazelab {args.verb}: Zenoh cannot open {where}: {msg}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
