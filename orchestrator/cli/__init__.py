"""The `gazelab` command line: the only place argparse lives. Every verb has --help; bad input exits
2 with one line.

Each verb is a module of its own here that registers its subparser (`register(sub)`, which sets
`run` to the verb's function): trial, sweep, up, serve (and router), conformance, learn, results,
report (and analyze), replay, protocol, bridge, certs; `args` holds what their parsers share. This module builds the
parser from them and runs the verb: every GazelabError (protocol/errors.py) and Zenoh's own error
become one line and the error's exit code; anything else is a bug and shows its traceback.
"""
from __future__ import annotations

import os
import signal
import sys
import warnings

warnings.filterwarnings("ignore", message=".*libvulkan.*")

from orchestrator.cli import (bridge, certs, conformance, learn, protocol, replay, report, results, serve,  # noqa: E402
                              sweep, tap, trial, up)
from orchestrator.cli.args import Parser, fmt  # noqa: E402
from protocol.errors import GazelabError, UsageError  # noqa: E402

VERBS = (trial, sweep, up, serve, certs, conformance, learn, results, report, replay, protocol, bridge, tap)   # in the order --help lists them
SIGNALLED = ("trial", "sweep", "up")     # verbs whose trial processes are ended on SIGTERM/SIGHUP


class Terminated(Exception):
    """SIGTERM or SIGHUP: unwinds like Ctrl-C, so a trial's processes are ended on the way out."""


def build_parser() -> Parser:
    p = Parser(prog="gazelab", formatter_class=fmt,
               description="Gaze control for manipulation (Nunez-Varela & Wyatt 2013): run trials of a simulated "
                           "two-armed robot whose one gaze chooses where to look, store them, learn its models.")
    sub = p.add_subparsers(dest="verb", required=True, parser_class=Parser)
    for verb in VERBS:
        verb.register(sub)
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
    except UsageError as e:             # argparse's own, and the checks made while parsing
        print(str(e), file=sys.stderr)
        return e.exit_code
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


def _is_zenoh_error(e: BaseException) -> bool:
    """Whether `e` is Zenoh's own error (zenoh.ZError: a bad or busy endpoint). Zenoh is imported
    only by the verbs that open a session, and an error of its can only come from one of those."""
    zenoh = sys.modules.get("zenoh")
    return zenoh is not None and isinstance(e, zenoh.ZError)


def _run(args) -> int:
    if args.verb in SIGNALLED:
        # SIGTERM and SIGHUP unwind like SIGINT: a trial's router and workers are ended on the way
        # out (serve and router set their own handlers: they stop their loop, close the session)
        for sig in (signal.SIGTERM, signal.SIGHUP):
            signal.signal(sig, _on_terminate)
    try:
        return args.run(args)
    except GazelabError as e:
        print(f"gazelab {args.verb}: {e}", file=sys.stderr)
        return e.exit_code
    except Exception as e:     # noqa: BLE001 - only Zenoh's own errors (a bad or busy endpoint) are the user's
        if not _is_zenoh_error(e):
            raise
        where = (f"--listen {args.listen}" if args.verb == "router" else f"--router {args.router}"
                 if getattr(args, "router", None) else f"--connect {getattr(args, 'connect', '')}")
        msg = str(e).split(" at /")[0].replace("\n", " ")
        print(f"gazelab {args.verb}: Zenoh cannot open {where}: {msg}", file=sys.stderr)
        return 2
