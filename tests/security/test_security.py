"""Authentication and access control (issue 9, docs/security.md).

Found: any local process that connected to a trial's router could publish a `sim/summary` (999
objects placed, stored as completed), fake arm commands (2 -> 0 placed), a `@control` stop or a
fatal `@errors`, and so end or change the trial."""
import json
import os
import stat
import subprocess
import sys
import threading
import time

import pytest

from orchestrator.run.security import SecurityError, acl, client_auth, make_secrets, router_auth
from protocol.config import TrialConfig
from tests.helpers import comparable


def test_secrets_are_made_owner_only_and_refused_when_others_may_read_them(tmp_path):
    d = make_secrets(tmp_path / "s")
    assert stat.S_IMODE(os.stat(d).st_mode) == 0o700
    for f in d.iterdir():
        assert stat.S_IMODE(f.stat().st_mode) == 0o600, f
    auth = client_auth(d, "arm")
    assert auth["transport/auth/usrpwd/user"] == "arm" and len(auth["transport/auth/usrpwd/password"]) >= 24
    assert client_auth(d, "gaze")["transport/auth/usrpwd/password"] != auth["transport/auth/usrpwd/password"]
    assert make_secrets(d) == d and client_auth(d, "arm") == auth          # made once per deployment
    assert router_auth(d)["access_control"]["default_permission"] == "deny"
    os.chmod(d / "arm.cred", 0o644)
    with pytest.raises(SecurityError, match="other users"):
        client_auth(d, "arm")
    with pytest.raises(SecurityError, match="no credentials"):
        client_auth(d, "root")


def test_each_kind_publishes_only_its_own_keys():
    rules = {r["id"]: r for r in acl()["rules"]}
    pub = {u: rules[f"{u}-publishes"]["key_exprs"] for u in ("orchestrator", "sim", "perception", "memory", "arm", "gaze")}
    assert pub["orchestrator"] == ["gazelab/*/@control", "gazelab/@workers/*/*/assign"]
    for kind in ("sim", "perception", "memory", "gaze"):
        assert pub[kind][0] == f"gazelab/*/{kind}/**"
    assert not any("@control" in k or "assign" in k for u in pub if u != "orchestrator" for k in pub[u])
    reads = {u: rules[f"{u}-reads"]["key_exprs"] for u in pub}
    assert [u for u in reads if any(k.endswith("sim/summary") or k.endswith("sim/log") for k in reads[u])] == ["orchestrator"]
    # the ROS 2 bridge's login reads what it republishes and may put nothing, anywhere
    bridge = next(p for p in acl()["policies"] if p["subjects"] == ["bridge"])
    assert "bridge-publishes" not in rules
    mine = [rules[rid] for rid in bridge["rules"]]
    assert {r["id"] for r in mine} == {"bridge-reads", "bridge-receives", "bridge-watches", "bridge-sees",
                                       "declarations-out"}
    assert not any({"put", "liveliness_token", "reply", "declare_queryable"} & set(r["messages"]) and "ingress" in r["flows"]
                   for r in mine), mine
    assert rules["bridge-reads"]["key_exprs"][-1] == "gazelab/*/sim/summary"


ATTACK = r"""
import json, sys, time
import zenoh
from protocol.codec import encode
from protocol.messages import make
from services.runtime.bus import zenoh_config
endpoint, trial, secrets, user = sys.argv[1:5]
auth = None
if user != "-":
    from orchestrator.run.security import client_auth
    auth = client_auth(secrets, user)
    if len(sys.argv) > 5:
        auth["transport/auth/usrpwd/password"] = sys.argv[5]          # a wrong password
conf = zenoh_config(connect=endpoint, mode="client", auth=auth)
conf.insert_json5("connect/timeout_ms", "3000")         # try for 3 s, not forever as a worker does
try:
    s = zenoh.open(conf)
except zenoh.ZError as e:
    print("refused", str(e).split(" at ")[0], flush=True)
    sys.exit(0)
print("joined", flush=True)
block = dict(congestion_control=zenoh.CongestionControl.BLOCK)
P = f"gazelab/{trial}"

def on_event(sample):
    from protocol.codec import decode
    ev = decode(sample.payload.to_bytes())
    for arm in ("left", "right"):
        s.put(f"{P}/arm/{arm}/command", encode(make("arm_command", seq=ev["seq"], arm=arm, action="noAction",
              state={"armPosition": "outsideTable", "handStatus": "empty", "tableStatus": "empty"}, values={})), **block)
    s.put(f"{P}/gaze/command", encode(make("gaze_command", seq=ev["seq"], target=[0.3, 0.4, 0.02], strategy="x")), **block)
sub = s.declare_subscriber(f"{P}/sim/event/**", on_event)
time.sleep(1.5)
fake = {"trial_id": trial, "objects_placed": 999, "status": "completed", "error": None}
for _ in range(3):
    s.put(f"{P}/sim/summary", encode(make("summary", summary=fake)), **block)
    s.put(f"{P}/@control", encode(make("control", command="stop")), **block)
    s.put(f"{P}/@errors", encode(make("error", service="sim", error="forged", fatal=True, count=0)), **block)
    time.sleep(0.2)
print("sent", flush=True)
sub.undeclare()
s.close()
"""

CFG = TrialConfig(strategy="rug", seed=9, duration_s=150)


def attacked_trial(tmp_path, secure: bool, attackers, script: str = ATTACK):
    """Run CFG on a fresh cluster while each attacker (user or '-', optional password) runs from a
    separate process; store it; return (stored summary, stored events, attackers' outputs)."""
    import zenoh

    from orchestrator.run.cluster import LocalCluster
    from orchestrator.results.store import open_store, store_trial, trial_events
    from orchestrator.run.trial import run_on_workers, wait_for_workers
    from services.runtime.bus import ZenohBus

    with LocalCluster(lease_ms=1000, secure=secure) as cluster:
        with zenoh.open(cluster.session_config(1000)) as session:
            bus = ZenohBus(session)
            wait_for_workers(bus, cluster.workers, 60, cluster)
            out = {}
            th = threading.Thread(target=lambda: out.setdefault("res", run_on_workers(bus, cluster.workers, CFG, trial_id="tsec")))
            th.start()
            time.sleep(0.5)
            procs = [subprocess.Popen([sys.executable, "-c", script, cluster.endpoint, "tsec", cluster.secrets or "-",
                                       *a], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
                     for a in attackers]
            said = [p.communicate(timeout=60) for p in procs]
            th.join(timeout=120)
            assert not th.is_alive()
    res = out["res"]
    con = open_store(tmp_path / f"r{int(secure)}.db")
    store_trial(con, CFG.to_dict(), res.summary, res.events, res.transport)
    summary = json.loads(con.execute("SELECT summary FROM trials WHERE trial_id='tsec'").fetchone()[0])
    return summary, trial_events(con, "tsec"), [o.strip() + e.strip()[-300:] for o, e in said]


@pytest.mark.slow
def test_forged_summary_commands_and_stop_change_nothing(tmp_path):
    from orchestrator.run.trial import run_local

    undisturbed = run_local(CFG)
    assert undisturbed.summary["status"] == "completed"
    summary, events, said = attacked_trial(tmp_path, True, [["-"], ["arm", "wrong-password"], ["perception"], ["arm"]])
    assert said[0].startswith("refused") and said[1].startswith("refused"), said   # no login, no way in
    assert said[2] == said[3] == "joined\nsent", said       # logged in as a worker: it may read, not forge
    assert summary["status"] == "completed" and summary["objects_placed"] != 999
    assert comparable(summary, events) == comparable(undisturbed.summary, undisturbed.events)


@pytest.mark.slow
def test_the_tap_login_reads_every_event_and_forges_nothing(tmp_path):
    """The tap (`gazelab tap`, issue 20) logs in, hears every event (the attack answers each one) and
    puts forged commands, a summary, a stop and a fatal @errors: the router drops them all. (A
    worker login's forged fatal @errors does fail a trial, since every worker kind may put
    @errors: the test above fails so, measured on main at cfd5178 too; docs/security.md.)"""
    from orchestrator.run.trial import run_local

    undisturbed = run_local(CFG)
    counting = ATTACK.replace("def on_event(sample):\n", "seen = []\ndef on_event(sample):\n    seen.append(1)\n") \
                     .replace('print("sent", flush=True)', 'print("sent", len(seen), flush=True)')
    summary, events, said = attacked_trial(tmp_path, True, [["tap"]], script=counting)
    joined, sent, n = said[0].split()
    assert (joined, sent) == ("joined", "sent") and int(n) > 0, said     # the events reached it
    assert summary["status"] == "completed" and summary["objects_placed"] != 999
    assert comparable(summary, events) == comparable(undisturbed.summary, undisturbed.events)


@pytest.mark.slow
def test_the_ros2_bridges_login_reads_events_and_forges_nothing(tmp_path):
    """The attack above with the bridge's login (docs/ros2.md): it joins and receives the trial's events
    (each one makes it forge commands), and its summary, commands, stop and errors change nothing."""
    from orchestrator.run.trial import run_local

    undisturbed = run_local(CFG)
    # the same attack, counting the events that reached it (each one it answered with forged commands)
    counting = ATTACK.replace("def on_event(sample):\n", "seen = []\ndef on_event(sample):\n    seen.append(1)\n") \
                     .replace('print("sent", flush=True)', 'print("sent", len(seen), flush=True)')
    summary, events, said = attacked_trial(tmp_path, True, [["bridge"]], script=counting)
    joined, sent, n = said[0].split()
    assert (joined, sent) == ("joined", "sent") and int(n) > 0, said
    assert comparable(summary, events) == comparable(undisturbed.summary, undisturbed.events)


@pytest.mark.slow
def test_without_access_control_the_same_attack_changes_the_trial(tmp_path):
    """The control: the attack above is one that works when the router checks nothing."""
    from orchestrator.run.trial import run_local

    undisturbed = run_local(CFG)
    summary, events, said = attacked_trial(tmp_path, False, [["-"]])
    assert said == ["joined\nsent"], said
    assert comparable(summary, events) != comparable(undisturbed.summary, undisturbed.events)


def test_a_root_owned_folder_only_root_may_change_holds_secrets_like_a_private_one(tmp_path):
    """Container engines mount secrets one by one into /run/secrets, a folder root owns (0755):
    deploy/compose.yaml's containers log in from there. The files are checked as ever."""
    d = make_secrets(tmp_path / "s")
    os.chmod(d, 0o755)
    if os.getuid() == 0:           # the folder is root's, as /run/secrets is
        assert client_auth(d, "arm")["transport/auth/usrpwd/user"] == "arm"
        assert router_auth(d)["access_control"]["enabled"]
    else:                          # a user's own folder must still be 0700
        with pytest.raises(SecurityError, match="other users"):
            client_auth(d, "arm")
    os.chmod(d, 0o775)             # others of the group could replace a file: refused
    with pytest.raises(SecurityError, match="other users"):
        client_auth(d, "arm")
    os.chmod(d, 0o755)
    os.chmod(d / "arm.cred", 0o640)
    with pytest.raises(SecurityError, match="other users"):
        client_auth(d, "arm")
    os.chmod(d / "arm.cred", 0o400)          # read-only for its owner, as a swarm secret with mode 0400
    assert client_auth(d, "arm")["transport/auth/usrpwd/user"] == "arm"
