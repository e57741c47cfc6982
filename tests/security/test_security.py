"""Authentication and access control (issue 9, docs/security.md).

Found: any local process that connected to a trial's router could publish a `sim/summary` (999
objects placed, stored as completed), fake arm commands (2 -> 0 placed), a `@control` stop or a
fatal `@errors`, and so end or change the trial. The attackers run as separate processes
(tests/security/attacker.py); tests/security/test_logins.py has the attacks of issue 19."""
import os
import stat
import subprocess
import sys

import pytest

from orchestrator.run.security import SecurityError, acl, client_auth, make_secrets, router_auth
from protocol.config import TrialConfig
from tests.helpers import comparable


def test_secrets_are_made_owner_only_and_refused_when_others_may_read_them(tmp_path):
    d = make_secrets(tmp_path / "s")
    assert stat.S_IMODE(os.stat(d).st_mode) == 0o700
    for f in d.iterdir():
        assert stat.S_IMODE(f.stat().st_mode) == 0o600, f
    auth = client_auth(d, "arm-left")
    assert auth["transport/auth/usrpwd/user"] == "arm-left" and len(auth["transport/auth/usrpwd/password"]) >= 24
    assert client_auth(d, "gaze")["transport/auth/usrpwd/password"] != auth["transport/auth/usrpwd/password"]
    assert client_auth(d, "arm-right")["transport/auth/usrpwd/password"] != auth["transport/auth/usrpwd/password"]
    assert make_secrets(d) == d and client_auth(d, "arm-left") == auth          # made once per deployment
    assert router_auth(d)["access_control"]["default_permission"] == "deny"
    os.chmod(d / "arm-left.cred", 0o644)
    with pytest.raises(SecurityError, match="other users"):
        client_auth(d, "arm-left")
    with pytest.raises(SecurityError, match="no credentials"):
        client_auth(d, "arm")                    # one login per arm: none for both
    with pytest.raises(SecurityError, match="no credentials"):
        client_auth(d, "root")


def test_each_kind_publishes_only_its_own_keys():
    rules = {r["id"]: r for r in acl()["rules"]}
    pub = {u: rules[f"{u}-publishes"]["key_exprs"] for u in ("orchestrator", "sim", "perception", "memory", "arm-left",
                                                             "arm-right", "gaze")}
    assert pub["orchestrator"] == ["gazelab/*/@control", "gazelab/@workers/*/*/assign"]
    for kind in ("sim", "perception", "memory", "gaze"):
        assert pub[kind][0] == f"gazelab/*/{kind}/**"
    assert not any("@control" in k or "assign" in k for u in pub if u != "orchestrator" for k in pub[u])
    # each login speaks only for itself: its own arm, its own errors and readiness (issue 19)
    assert pub["arm-left"] == ["gazelab/*/arm/left/command", "gazelab/*/@ready/arm-left", "gazelab/*/@errors/arm-left"]
    for u in pub:
        if u != "orchestrator":
            assert [k for k in pub[u] if "@errors" in k] == [f"gazelab/*/@errors/{u}"], u
    reads = {u: rules[f"{u}-reads"]["key_exprs"] for u in pub}
    assert [u for u in reads if any(k.endswith("sim/summary") or k.endswith("sim/log") for k in reads[u])] == ["orchestrator"]


REFUSED = r"""
import sys
import zenoh
from services.runtime.bus import zenoh_config
from orchestrator.run.security import client_auth
endpoint, secrets, user = sys.argv[1:4]
auth = None
if user != "-":
    auth = client_auth(secrets, user)
    auth["transport/auth/usrpwd/password"] = "wrong-password"
conf = zenoh_config(connect=endpoint, mode="client", auth=auth)
conf.insert_json5("connect/timeout_ms", "3000")         # try for 3 s, not forever as a worker does
try:
    zenoh.open(conf).close()
except zenoh.ZError as e:
    print("refused", str(e).split(" at ")[0], flush=True)
    sys.exit(0)
print("joined", flush=True)
"""

CFG = TrialConfig(strategy="rug", seed=9, duration_s=150)


@pytest.mark.slow
def test_without_a_login_or_with_a_wrong_password_a_process_is_refused():
    from orchestrator.run.cluster import LocalCluster

    with LocalCluster(lease_ms=1000) as cluster:
        said = [subprocess.run([sys.executable, "-c", REFUSED, cluster.endpoint, cluster.secrets, user],
                               capture_output=True, text=True, timeout=60).stdout.strip()
                for user in ("-", "arm-left")]
    assert all(s.startswith("refused") for s in said), said


@pytest.mark.slow
def test_forged_summary_commands_stop_and_errors_change_nothing():
    """Found (issue 19, finding 3): this test's attacker used to wait 1.5 s before it sent, which
    could be after its trial (1-2 s of wall time) had ended, and its arm attacker subscribed to
    keys that login may not read. Now each attacker answers the trial's own messages on a key its
    login reads (perception: events; arm-left: beliefs), and each round sends a canary (an error
    on its own key naming the sim), which the trial's interference line names: the attacks
    reached the router while the trial ran. The forged commands, summary, stop and errors did not
    get through: the trial equals the undisturbed one."""
    from orchestrator.run.trial import run_local
    from tests.security.attacks import attacked_trial

    undisturbed = run_local(CFG)
    assert undisturbed.summary["status"] == "completed"
    res, said = attacked_trial(CFG, [("perception", "everything"), ("arm-left", "everything")])
    assert all(len(s["answered"]) >= 5 for s in said), said          # it saw the trial, and attacked then
    s = res.summary
    assert s["status"] == "completed" and s["objects_placed"] != 999, s
    assert comparable(s, res.events) == comparable(undisturbed.summary, undisturbed.events)
    # every canary reached the orchestrator during the trial and was refused; nothing else was
    # rejected: the rest was dropped at the router
    assert s["rejected"] == {"orchestrator": sum(len(x["answered"]) for x in said)}, (s["rejected"], said)
    assert "names service 'sim'" in s["interference"], s["interference"]
    assert [x["login"] for x in said] == ["perception", "arm-left"], said


@pytest.mark.slow
@pytest.mark.parametrize("login", ["tap", "bridge"])
def test_an_observers_login_reads_every_event_and_forges_nothing(login):
    """The observers' logins (protocol/graph.py OBSERVERS: `gazelab tap`, and the ROS 2 bridge,
    docs/ros2.md) log in and hear every event (the attack answers each one with forged commands, a
    summary, a stop and fatal errors, even under its own name): the router drops them all, so
    nothing reaches a service to be rejected and the trial equals the undisturbed one."""
    from orchestrator.run.trial import run_local
    from tests.security.attacks import attacked_trial

    undisturbed = run_local(CFG)
    res, said = attacked_trial(CFG, [(login, "everything")])
    assert len(said[0]["answered"]) >= 5, said                 # it received the trial's events while it ran
    assert comparable(res.summary, res.events) == comparable(undisturbed.summary, undisturbed.events)
    assert not res.summary.get("rejected") and not res.summary.get("interference"), res.summary


@pytest.mark.slow
def test_without_access_control_the_same_attack_changes_the_trial():
    """The control: the attack above is one that works when the router checks nothing."""
    from orchestrator.run.trial import run_local
    from tests.security.attacks import attacked_trial

    undisturbed = run_local(CFG)
    res, said = attacked_trial(CFG, [("perception", "everything")], secure=False)
    assert said[0]["answered"], said
    assert comparable(res.summary, res.events) != comparable(undisturbed.summary, undisturbed.events)


def test_a_root_owned_folder_only_root_may_change_holds_secrets_like_a_private_one(tmp_path):
    """Container engines mount secrets one by one into /run/secrets, a folder root owns (0755):
    deploy/compose.yaml's containers log in from there. The files are checked as ever."""
    d = make_secrets(tmp_path / "s")
    os.chmod(d, 0o755)
    if os.getuid() == 0:           # the folder is root's, as /run/secrets is
        assert client_auth(d, "arm-left")["transport/auth/usrpwd/user"] == "arm-left"
        assert router_auth(d)["access_control"]["enabled"]
    else:                          # a user's own folder must still be 0700
        with pytest.raises(SecurityError, match="other users"):
            client_auth(d, "arm-left")
    os.chmod(d, 0o775)             # others of the group could replace a file: refused
    with pytest.raises(SecurityError, match="other users"):
        client_auth(d, "arm-left")
    os.chmod(d, 0o755)
    os.chmod(d / "arm-left.cred", 0o640)
    with pytest.raises(SecurityError, match="other users"):
        client_auth(d, "arm-left")
    os.chmod(d / "arm-left.cred", 0o400)          # read-only for its owner, as a swarm secret with mode 0400
    assert client_auth(d, "arm-left")["transport/auth/usrpwd/user"] == "arm-left"
