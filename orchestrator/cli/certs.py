"""`gazelab certs`: the TLS certificates of the routers that link hosts (orchestrator/run/certs.py)."""
from __future__ import annotations

import argparse

from orchestrator.cli.args import fmt


def host(text: str):
    from orchestrator.run.certs import parse_host
    try:
        return parse_host(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def register(sub) -> None:
    c = sub.add_parser("certs", formatter_class=fmt, help="make the TLS certificates of routers on several hosts",
                       description="Make a certificate authority (OUT/ca.pem, OUT/ca.key, made once and reused) and, "
                                   "signed by it, one router certificate per host (OUT/NAME/: ca.pem, router.pem, "
                                   "router.key) whose subjectAltName is the host's addresses. Copy only OUT/NAME to "
                                   "host NAME and start its router with --tls OUT/NAME; keep ca.key off the hosts. "
                                   "Uses the openssl command. docs/deploy.md, 'Several hosts', way 2.\n"
                                   "  gazelab certs --out certs --host a=10.77.0.1 --host b=10.77.0.2,b.example.org")
    c.add_argument("--out", required=True, help="folder of the authority and the hosts' folders (made 0700)")
    c.add_argument("--host", type=host, action="append", required=True, metavar="NAME=ADDRESS[,ADDRESS...]",
                   help="a router host and the addresses (IP or DNS) other routers reach it at (repeatable)")
    c.set_defaults(run=cmd_certs)


def cmd_certs(args) -> int:
    from orchestrator.run.certs import make_certs
    out = make_certs(args.out, args.host)
    for name, addrs in args.host:
        print(f"{out / name}: router certificate of {name} ({', '.join(addrs)})")
    print(f"{out / 'ca.key'}: the authority's key; keep it off the hosts")
    return 0
