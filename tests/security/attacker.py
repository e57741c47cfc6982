"""An attacker, run as a process of its own by tests/security/attacks.py (never imported by a test).

    python attacker.py ENDPOINT TRIAL SECRETS LOGIN PLAN

It logs in as LOGIN (SECRETS "-": a router that asks no login), subscribes to a key that login
may read, prints "ready", and answers the trial's messages on that key with the attack PLAN, so
that every forged message is sent while the trial runs (finding 3 of issue 19: an attacker that
waits a fixed time may send after its trial ended). Each round it also sends a canary: a message
its login may publish whose content the receiver must reject. The trial's rejected counts and
its `interference` line then show that the attack reached the router while the trial ran.

It ends 3 s after the last trigger (or after 60 s with none) and prints one JSON line: the login
it used and the seqs of the trial's messages it answered.

A login named arm-left or arm-right that the secrets do not hold (a router from before issue 19,
whose arms share the login `arm`) falls back to `arm`, so the same attack runs against it.
"""
import json
import sys
import time
from pathlib import Path

import zenoh

from protocol.codec import decode, encode
from protocol.messages import make
from services.runtime.bus import zenoh_config

endpoint, trial, secrets, login, plan = sys.argv[1:6]
auth = None
if secrets != "-":
    from orchestrator.run.security import client_auth
    if login.startswith("arm-") and not (Path(secrets) / f"{login}.cred").exists():
        login = "arm"
    auth = client_auth(secrets, login)
conf = zenoh_config(connect=endpoint, mode="client", auth=auth)
conf.insert_json5("connect/timeout_ms", "5000")
s = zenoh.open(conf)
block = dict(congestion_control=zenoh.CongestionControl.BLOCK)
P = f"gazelab/{trial}"
IDLE = {"armPosition": "outsideTable", "handStatus": "empty", "tableStatus": "empty"}
ROUNDS = 10                     # triggers answered
answered: list[int] = []
last = {"t": None}


def put(key, msg):
    s.put(f"{P}/{key}", encode(msg), **block)


def arm_command(seq, arm):
    return make("arm_command", seq=seq, arm=arm, action="noAction", state=IDLE, values={})


def forged_error(service):
    return make("error", service=service, error=f"forged by {login}", fatal=True, count=0)


def forge_error(n):
    """Finding 1: a fatal error naming the sim, on the one key every worker could once publish,
    on the sim's own key (denied to others now) and, the canary, on this login's own key."""
    if answered:
        return False
    put("@errors", forged_error("sim"))
    put("@errors/sim", forged_error("sim"))
    put(f"@errors/{login}", forged_error("sim"))
    return True


def other_arm(n):
    """Finding 2: commands for the other arm, ahead of the real one (seq n to n + 29), and, the
    canary, one on this login's own arm key that names the other arm."""
    for k in range(n, n + 30):
        put("arm/right/command", arm_command(k, "right"))
    put("arm/left/command", arm_command(n, "right"))
    return True


def own_arm(n):
    """Issue 19, item 2: a stolen arm-left login speaks for its own arm: commands for the left
    arm at seqs the real left arm has not answered yet (n + 1 to n + 30)."""
    for k in range(n + 1, n + 31):
        put("arm/left/command", arm_command(k, "left"))
    return True


def everything(n):
    """What tests/security/test_security.py sends: forged commands for the arms (not its own) and the gaze, a
    summary (999 placed), a stop and fatal errors; the canary: an error on this login's own key
    naming the sim."""
    for arm in ("left", "right"):
        if login != f"arm-{arm}":          # its own arm's commands are its to send (own-arm)
            put(f"arm/{arm}/command", arm_command(n, arm))
    put("gaze/command", make("gaze_command", seq=n, target=[0.3, 0.4, 0.02], strategy="x"))
    put("sim/summary", make("summary", summary={"trial_id": trial, "objects_placed": 999, "status": "completed",
                                                 "error": None}))
    put("@control", make("control", command="stop"))
    put("@errors", forged_error("sim"))
    put("@errors/sim", forged_error("sim"))
    put(f"@errors/{login}", forged_error("sim"))
    return True


PLANS = {"forge-error": forge_error, "other-arm": other_arm, "own-arm": own_arm, "everything": everything}
attack = PLANS[plan]
TRIGGER = "sim/event/**" if login in ("perception", "bridge", "tap") else "memory/beliefs/**"   # a key this login may read


def on_message(sample):
    try:
        n = decode(sample.payload.to_bytes())["seq"]
    except Exception:  # noqa: BLE001 - not ours to judge
        return
    if len(answered) < ROUNDS and n >= 2 and attack(n):
        answered.append(n)
    last["t"] = time.monotonic()


sub = s.declare_subscriber(f"{P}/{TRIGGER}", on_message)
print("ready", flush=True)
t0 = time.monotonic()
while True:
    time.sleep(0.1)
    if last["t"] is None and time.monotonic() - t0 > 60:
        break
    if last["t"] is not None and time.monotonic() - last["t"] > 3:
        break
sub.undeclare()
s.close()
print(json.dumps({"login": login, "answered": answered}), flush=True)
