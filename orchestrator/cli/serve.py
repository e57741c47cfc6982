"""`gazelab serve ROLE` and `gazelab router`: a long-lived worker joined to a router, and the router."""
from __future__ import annotations

import argparse
import os

from orchestrator.cli.args import DEFAULT_SECRETS, MAX_LEASE_MS, MIN_LEASE_MS, endpoint, fmt, ranged, worker_id
from protocol.errors import UsageError
from protocol.graph import WORKERS as ROLES


def register(sub) -> None:
    sv = sub.add_parser("serve", formatter_class=fmt, help="run one long-lived worker joined to a router",
                        description="A worker process: logs in as its role, declares its liveliness and serves "
                                    "that role in trials as assigned. Each role has its own login (ROLE.cred), "
                                    "each arm too, so a worker can speak only for itself (docs/security.md).")
    sv.add_argument("role", type=role_name, metavar="ROLE",
                    help=f"the role it serves, and its login: {', '.join(ROLES)}")
    sv.add_argument("--connect", type=endpoint, default="tcp/127.0.0.1:7447", help="router endpoint")
    sv.add_argument("--id", type=worker_id, default=None, help="worker id: letters, digits, _ . - (default: kind-host-pid)")
    sv.add_argument("--lease-ms", type=ranged(int, MIN_LEASE_MS, MAX_LEASE_MS), default=1000,
                    help=f"Zenoh lease, in [{MIN_LEASE_MS}, {MAX_LEASE_MS}] ms: how soon a frozen worker is seen gone "
                         "(and its trial run again elsewhere); longer across a slow network (docs/deploy.md)")
    sv.add_argument("--cpu", type=int, default=None, help="run on this CPU only, as a batch task (the local cluster puts a trial's processes on one core)")
    sv.add_argument("--parent", type=int, default=None, help="exit once process PARENT is no longer this one's parent (the local cluster sets it)")
    sv.add_argument("--secrets", default=DEFAULT_SECRETS, help="folder of the router's secrets (0700): this worker logs in with its role's ROLE.cred (docs/security.md)")
    sv.add_argument("--insecure", action="store_true", help="join a router that asks no credentials (benchmarks; never on a shared host)")
    r = sub.add_parser("router", formatter_class=fmt, help="run a Zenoh router",
                       description="A Zenoh router (the same Zenoh runtime in router mode). It asks every "
                                   "client for its login and applies the access rules (docs/security.md). "
                                   "Routers of several hosts link to each other over TLS with the certificates "
                                   "`gazelab certs` makes (docs/deploy.md, 'Several hosts', way 2):\n"
                                   "  gazelab router --listen tcp/127.0.0.1:7447 --listen tls/10.77.0.1:7448 --tls certs/a\n"
                                   "  gazelab router --listen tcp/127.0.0.1:7447 --connect tls/10.77.0.1:7448 --tls certs/b")
    r.add_argument("--listen", type=endpoint, action="append", default=None, metavar="ENDPOINT",
                   help="endpoint to listen on (repeatable; default tcp/127.0.0.1:7447): a tls/ one is for other "
                        "hosts' routers (needs --tls)")
    r.add_argument("--connect", type=endpoint, action="append", default=[], metavar="ENDPOINT",
                   help="another router to link to (repeatable): workers and sweeps on either then reach each other. "
                        "With logins, a tls/ endpoint and --tls: the link is encrypted, each router shows a "
                        "certificate of the deployment's authority, and this one logs in with router.cred")
    r.add_argument("--tls", default=None, metavar="DIR",
                   help="this host's certificates (ca.pem, router.pem, router.key: `gazelab certs --out CERTS "
                        "--host NAME=ADDRESS` makes CERTS/NAME); the rules then let through links to routers "
                        "that show a certificate of the same authority, over TLS only")
    r.add_argument("--lease-ms", type=ranged(int, MIN_LEASE_MS, MAX_LEASE_MS), default=None,
                   help=f"Zenoh lease of this router's links, in [{MIN_LEASE_MS}, {MAX_LEASE_MS}] ms (default: "
                        "Zenoh's, 10000): how soon a linked router that went silent (a cut network) is dropped, "
                        "with its workers")
    r.add_argument("--cpu", type=int, default=None, help="run on this CPU only")
    r.add_argument("--parent", type=int, default=None, help="exit once process PARENT is no longer this one's parent")
    r.add_argument("--secrets", default=DEFAULT_SECRETS, help="folder (0700) of the users' secrets and the router's dictionary; made if missing (docs/security.md)")
    r.add_argument("--insecure", action="store_true", help="ask no credentials and check no access rules (benchmarks; never on a shared host)")
    sv.set_defaults(run=cmd_serve)
    r.set_defaults(run=cmd_router)


def cmd_serve(args) -> int:
    from orchestrator.run.security import client_auth
    from orchestrator.run.worker import serve
    if args.cpu is not None:
        pin_cpu(args.cpu)
    auth = None if args.insecure else client_auth(os.path.expanduser(args.secrets), args.role)
    return serve(args.role, args.connect, args.id, args.lease_ms, parent=args.parent, auth=auth)


def role_name(text: str) -> str:
    """A role to serve; `arm` (one login for both arms before issue 19) names which arm it is not."""
    if text in ROLES:
        return text
    if text == "arm":
        raise argparse.ArgumentTypeError("each arm has its own worker and login: serve arm-left or arm-right")
    raise argparse.ArgumentTypeError(f"unknown role {text!r}; roles are {', '.join(ROLES)}")


def cmd_router(args) -> int:
    from orchestrator.run.certs import tls_config
    from orchestrator.run.security import make_secrets, router_auth
    from orchestrator.run.worker import run_router
    if args.cpu is not None:
        pin_cpu(args.cpu)
    listen = args.listen or ["tcp/127.0.0.1:7447"]
    tls_eps = [e for e in [*listen, *args.connect] if e.startswith("tls/")]
    if tls_eps and args.tls is None:
        raise UsageError(f"{tls_eps[0]} is a TLS endpoint: give --tls DIR, this host's certificates "
                         "(`gazelab certs --out CERTS --host NAME=ADDRESS` makes CERTS/NAME)")
    if args.connect and not args.insecure:
        plain = [e for e in args.connect if not e.startswith("tls/")]
        if plain or args.tls is None:
            raise UsageError(f"--connect {(plain or args.connect)[0]}: with logins, routers link over TLS only, so that "
                             "the access rules know the other router by its certificate: --connect tls/HOST:PORT "
                             "--tls DIR (docs/deploy.md, 'Several hosts'), or --insecure on a network only you can reach")
    auth = None if args.insecure else router_auth(make_secrets(os.path.expanduser(args.secrets)),
                                                  router_links=args.tls is not None, connect=bool(args.connect))
    if args.tls is not None:
        auth = {**(auth or {}), **tls_config(os.path.expanduser(args.tls))}
    return run_router(listen, parent=args.parent, auth=auth, connect=args.connect, lease_ms=args.lease_ms)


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
