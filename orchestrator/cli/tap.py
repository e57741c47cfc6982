"""`gazelab tap`: record a router's trials message by message, or check a recording against the
protocol's schemas (orchestrator/run/tap.py; docs/security.md, 'The tap')."""
from __future__ import annotations

import signal
import time

from orchestrator.cli.args import DEFAULT_SECRETS, endpoint, fmt, ranged
from protocol.errors import UsageError


def register(sub) -> None:
    tp = sub.add_parser("tap", formatter_class=fmt, help="record a trial's whole traffic to a file, or check a recording",
                        description="Log in to a router as user `tap` (DIR/tap.cred: the router's access rules let it "
                                    "read every key and token and publish nothing) and write every message, the `@` "
                                    "keys included (@control, @ready, @errors, the workers' assignments, their "
                                    "liveliness tokens), to FILE: JSON lines, one record a message (n, time, key, type, "
                                    "decoded payload). Ends at Ctrl-C, after --duration, or with --trial once that "
                                    "trial's summary has come. `--check FILE` validates every record against the "
                                    "exported schemas (`gazelab protocol schema`) and names each bad record's field; "
                                    "exit 1 if any is bad.\n\nexamples:\n"
                                    "  gazelab tap --connect tcp/127.0.0.1:7447 --secrets ~/.gazelab/secrets --out wire.jsonl\n"
                                    "  gazelab trial --transport zenoh --tap wire.jsonl      # a trial on its own cluster, tapped\n"
                                    "  gazelab tap --check wire.jsonl")
    tp.add_argument("--out", default=None, metavar="FILE", help="the recording to write (JSON lines)")
    tp.add_argument("--check", default=None, metavar="FILE", help="validate a recording instead of making one")
    tp.add_argument("--connect", type=endpoint, default="tcp/127.0.0.1:7447", help="router endpoint")
    tp.add_argument("--secrets", default=DEFAULT_SECRETS, help="folder of the router's secrets: the tap logs in with tap.cred")
    tp.add_argument("--trial", default=None, help="record only this trial (its keys and its assignments), and end "
                                                  "when its summary has come")
    tp.add_argument("--duration", type=ranged(float, 0.1, 86400.0), default=None, help="stop after this many seconds")
    tp.set_defaults(run=cmd_tap)


def cmd_tap(args) -> int:
    from orchestrator.run import tap

    if (args.out is None) == (args.check is None):
        raise UsageError("give either --out FILE (record) or --check FILE (validate a recording)")
    if args.check is not None:
        counts, problems = tap.check(args.check)
        for p in problems[:50]:
            print(f"FAIL  {p}")
        if len(problems) > 50:
            print(f"... and {len(problems) - 50} more")
        total = sum(counts.values())
        print(f"{args.check}: {total} records ({', '.join(f'{k} {v}' for k, v in sorted(counts.items()))}); "
              f"{len(problems)} invalid")
        return 1 if problems else 0
    if args.trial is not None:
        from protocol import keys
        try:
            keys.trial(args.trial)
        except ValueError as e:
            raise UsageError(f"--trial: {e}") from None
    import zenoh
    stop = {"now": False}
    signal.signal(signal.SIGTERM, lambda *a: stop.update(now=True))
    t0 = time.monotonic()
    with zenoh.open(tap.tap_session_config(args.connect, args.secrets)) as session:
        with tap.Tap(session, args.out, trial=args.trial) as rec:
            print(f"tapping {args.connect} as user tap -> {args.out} (Ctrl-C ends)", flush=True)
            try:
                while not stop["now"]:
                    if args.duration is not None and time.monotonic() - t0 > args.duration:
                        break
                    if args.trial is not None and rec.counts.get("summary"):
                        time.sleep(0.5)          # what follows the summary: the release, the tokens going
                        break
                    time.sleep(0.1)
            except KeyboardInterrupt:
                pass
            counts = rec.counts
    print(f"{args.out}: {sum(counts.values())} records ({', '.join(f'{k} {v}' for k, v in sorted(counts.items()))})")
    return 0
