"""Run inside a container on a compose project's network by tests/deploy/test_compose.py: log in (or not) to
the compose router and publish on keys each login may and may not publish; print what was heard
as one JSON line. Arguments: ENDPOINT SECRETS_DIR (a folder with every user's .cred)."""
import json, sys, time
import zenoh
from orchestrator.run.security import client_auth
from services.runtime.bus import zenoh_config

endpoint, secrets = sys.argv[1:3]
P = "gazelab/tprobe"


def login(user, password=None):
    auth = None
    if user is not None:
        auth = client_auth(secrets, user)
        if password is not None:
            auth["transport/auth/usrpwd/password"] = password
    conf = zenoh_config(connect=endpoint, mode="client", auth=auth)
    conf.insert_json5("connect/timeout_ms", "3000")
    return zenoh.open(conf)


out = {}
for name, user, password in (("anonymous", None, None), ("wrong_password", "arm-left", "not-the-password")):
    try:
        login(user, password).close()
        out[name] = "joined"
    except zenoh.ZError:
        out[name] = "refused"
s = {u: login(u) for u in ("orchestrator", "sim", "perception", "memory", "arm-left", "arm-right", "gaze")}
out["workers"] = sorted(str(r.ok.key_expr) for r in s["orchestrator"].liveliness().get("gazelab/@workers/**", timeout=3)
                        if r.ok is not None)
heard = []
subs = [s["orchestrator"].declare_subscriber(f"{P}/sim/summary", lambda x: heard.append(("orchestrator", str(x.key_expr), x.payload.to_bytes().decode()))),
        s["sim"].declare_subscriber(f"{P}/arm/left/command", lambda x: heard.append(("sim", str(x.key_expr), x.payload.to_bytes().decode()))),
        s["sim"].declare_subscriber(f"{P}/@control", lambda x: heard.append(("sim", str(x.key_expr), x.payload.to_bytes().decode())))]
time.sleep(1.0)
# (who publishes, on which key): the first of each key is allowed, the others are another login's keys
puts = [("sim", "sim/summary"), ("arm-left", "sim/summary"), ("perception", "sim/summary"),
        ("arm-left", "arm/left/command"), ("arm-right", "arm/left/command"), ("gaze", "arm/left/command"),
        ("perception", "arm/left/command"), ("orchestrator", "@control"), ("memory", "@control"), ("arm-left", "@control")]
for _ in range(3):
    for user, key in puts:
        s[user].put(f"{P}/{key}", user.encode(), congestion_control=zenoh.CongestionControl.BLOCK)
    time.sleep(0.2)
time.sleep(1.0)
out["heard"] = sorted(set(heard))
out["heard_count"] = len(heard)
for x in subs:
    x.undeclare()
for x in s.values():
    x.close()
print(json.dumps(out), flush=True)
