"""`gazelab bridge ros2`: a trial's traffic as ROS 2 topics in rmw_zenoh's wire format (docs/ros2.md).

A verb rather than a driver kind: the bridge replaces nothing in a trial. It is one more process
on the router, an observer with its own login that reads what it republishes (bridges/ros2/bridge.py),
so any trial, on any driver, local cluster or pool, can be watched from ROS 2 without changing it.
A driver kind would be the other direction, a ROS 2 robot in the sim's role (docs/ros2.md says
what that needs; it is not built).
"""
from __future__ import annotations

import argparse
import json
import os
import re
import signal
import sys

from orchestrator.cli.args import DEFAULT_SECRETS, endpoint, fmt, ranged, worker_id
from protocol.errors import UsageError

MAX_DOMAIN_ID = 232          # ROS 2's domain ids (its DDS ports allow 0-232); rmw_zenoh keys any


def namespace(text: str) -> str:
    if not re.fullmatch(r"/?[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*", text) or "__" in text:
        raise argparse.ArgumentTypeError(f"{text!r} is not a ROS 2 namespace (tokens of letters, digits and '_', "
                                         "none starting with a digit, joined by '/')")
    return text.strip("/")


def register(sub) -> None:
    b = sub.add_parser("bridge", formatter_class=fmt, help="republish trials to another middleware (ROS 2)",
                       description="Join gazelab's router as an observer and republish a trial's camera frames, "
                                   "fixation targets, beliefs (particle clouds) and arm actions as ROS 2 topics in "
                                   "rmw_zenoh's wire format: a ROS 2 Jazzy system on rmw_zenoh then sees them "
                                   "(ros2 topic list, ros2 topic echo, RViz). docs/ros2.md has the topics and how "
                                   "to connect.")
    b.add_argument("middleware", choices=("ros2",), help="the other side's wire format")
    b.add_argument("--connect", type=endpoint, default="tcp/127.0.0.1:7447", help="gazelab's router")
    b.add_argument("--secrets", default=DEFAULT_SECRETS,
                   help="folder of gazelab's router's secrets (0700): logs in with bridge.cred, a login that may read "
                        "a trial's events, beliefs, commands and summary and publish nothing (docs/security.md)")
    b.add_argument("--insecure", action="store_true", help="gazelab's router asks no credentials")
    b.add_argument("--ros-connect", type=endpoint, default=None,
                   help="the ROS 2 system's Zenoh router (rmw_zenohd, e.g. tcp/127.0.0.1:7447 on its host); omitted: "
                        "publish on gazelab's router itself (only with --insecure: with logins, no ROS 2 node may read there)")
    env_domain = os.environ.get("ROS_DOMAIN_ID", "")
    b.add_argument("--domain", type=ranged(int, 0, MAX_DOMAIN_ID), default=env_domain if env_domain.isdigit() else "0",
                   help="ROS_DOMAIN_ID of the ROS 2 side (the default is $ROS_DOMAIN_ID's when set)")
    b.add_argument("--namespace", type=namespace, default="gazelab",
                   help="ROS 2 namespace of the bridge's node and topics: /NS/bridge, /NS/<trial>/...")
    b.add_argument("--trial", type=worker_id, default=None,
                   help="bridge only this trial and exit after its summary (unset: every trial, until Ctrl-C)")
    b.add_argument("--json", action="store_true", help="print what was received and published as JSON at the end")
    b.set_defaults(run=cmd_bridge)


def cmd_bridge(args) -> int:
    if args.ros_connect is None and not args.insecure:
        raise UsageError("gazelab's router asks for logins and lets no ROS 2 node read it: give --ros-connect "
                         "ENDPOINT (the ROS 2 side's router), or --insecure for a router without logins (docs/ros2.md)")
    try:
        from bridges.ros2.bridge import Ros2Bridge
    except ImportError as e:
        raise UsageError(f"the ROS 2 bridge needs its extra packages ({e.name} is missing): "
                         "pip install 'gazelab[ros2]' (rosbags, xxhash)") from None
    import zenoh

    from orchestrator.run.security import client_auth
    from services.runtime.bus import zenoh_config

    auth = None if args.insecure else client_auth(os.path.expanduser(args.secrets), "bridge")
    stop = {"now": False}

    def on_signal(signum, frame):
        stop["now"] = True
    before = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGTERM, signal.SIGHUP, signal.SIGINT)}
    try:
        with zenoh.open(zenoh_config(connect=args.connect, mode="client", auth=auth)) as g_session:
            ros_session = zenoh.open(zenoh_config(connect=args.ros_connect, mode="client")) if args.ros_connect \
                else g_session
            try:
                bridge = Ros2Bridge(g_session, ros_session, domain_id=args.domain, namespace=args.namespace,
                                    trial=args.trial or "*")
                print(f"gazelab bridge: ROS 2 node {bridge.namespace}/bridge on domain {args.domain}, bridging "
                      f"{'trial ' + args.trial if args.trial else 'every trial'} from {args.connect}"
                      f"{' to ' + args.ros_connect if args.ros_connect else ''}", file=sys.stderr, flush=True)
                try:
                    bridge.run(stop=lambda: stop["now"])
                finally:
                    bridge.close()
            finally:
                if ros_session is not g_session:
                    ros_session.close()
    finally:
        for sig, handler in before.items():
            signal.signal(sig, handler)
    stats = bridge.stats()
    if args.json:
        print(json.dumps(stats, sort_keys=True))
    else:
        print(f"gazelab bridge: received {sum(stats['received'].values())}, published {sum(stats['published'].values())}, "
              f"rejected {stats['rejected']}", file=sys.stderr)
    return 0
