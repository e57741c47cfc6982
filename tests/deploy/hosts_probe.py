"""Run inside a host's network namespace by tests/deploy/test_hosts.py: log in to a router (or try
to) and report, as one JSON line, what it found, heard or was refused.

  hosts_probe.py workers ENDPOINT SECRETS                  the worker tokens the orchestrator's login sees
  hosts_probe.py listen ENDPOINT SECRETS USER KEY SECONDS  what USER hears on KEY for SECONDS
  hosts_probe.py say ENDPOINT SECRETS USER KEY             USER puts its name on KEY, 10 times
  hosts_probe.py join ENDPOINT [SECRETS USER]              "joined" or "refused" (no login without SECRETS)
--tls DIR (any of them): a TLS client showing DIR's router.pem (ca.pem checks the router's)."""
import argparse
import json
import time

import zenoh

from orchestrator.run.certs import tls_config
from orchestrator.run.security import client_auth
from services.runtime.bus import zenoh_config

p = argparse.ArgumentParser()
p.add_argument("what")
p.add_argument("endpoint")
p.add_argument("secrets", nargs="?")
p.add_argument("user", nargs="?")
p.add_argument("key", nargs="?")
p.add_argument("seconds", nargs="?", type=float, default=3.0)
p.add_argument("--tls", default=None)
a = p.parse_args()


def session():
    auth = dict(client_auth(a.secrets, a.user)) if a.user else {}
    if a.tls:
        auth.update(tls_config(a.tls))
    conf = zenoh_config(connect=a.endpoint, mode="client", auth=auth)
    conf.insert_json5("connect/timeout_ms", "3000")
    return zenoh.open(conf)


if a.what == "join":
    try:
        session().close()
        print(json.dumps("joined"))
    except zenoh.ZError:
        print(json.dumps("refused"))
elif a.what == "workers":
    with session() as s:
        print(json.dumps(sorted(str(r.ok.key_expr) for r in s.liveliness().get("gazelab/@workers/**", timeout=3)
                                if r.ok is not None)))
elif a.what == "listen":
    heard = []
    with session() as s:
        sub = s.declare_subscriber(a.key, lambda x: heard.append(x.payload.to_bytes().decode()))
        time.sleep(a.seconds)
        sub.undeclare()
    print(json.dumps(heard))
elif a.what == "say":
    with session() as s:
        time.sleep(1.0)          # the declarations of the listeners reach this router first
        for i in range(10):
            s.put(a.key, f"{a.user}-{i}".encode(), congestion_control=zenoh.CongestionControl.BLOCK)
            time.sleep(0.1)
        time.sleep(0.5)
    print(json.dumps("said"))
