"""A login speaks only for itself (issue 19, item 1), and a trial that was interfered with says so
(item 2), shown from separate processes (tests/security/attacker.py) against a real router.

Found (issue 19): a process with the gaze's login published a fatal error on @errors naming
service="sim", and the trial was stored as failed, "sim: forged by gaze" (finding 1); with the arm
login both arms shared, commands for the other arm sent ahead of it changed a trial that was
stored as `completed`, the only trace a count of rejected messages (finding 2).

Every attack is triggered by a message of the trial its login may read, and sends with each round
a canary its login may publish but whose content the receiver must reject: the trial's
interference line names the canary, which shows that the attack reached the router while the
trial ran (finding 3)."""
import json
import sqlite3

import pytest

from orchestrator.run.collector import Collector
from protocol import keys
from protocol.codec import encode
from protocol.config import TrialConfig
from protocol.messages import make
from services.runtime.bus import LocalBus
from tests.helpers import comparable, comparable_result, gazelab
from tests.security.attacks import attacked_trial

CFG = TrialConfig(strategy="rug", seed=9, duration_s=150, driver="kinematic")    # rug: the gaze reads the arms


@pytest.fixture(scope="module")
def undisturbed():
    from orchestrator.run.trial import run_local
    res = run_local(CFG)
    assert res.summary["status"] == "completed" and "interference" not in res.summary
    return comparable_result(res)


def test_an_error_naming_another_sender_is_rejected_not_believed():
    """The orchestrator takes an error's sender from its key (@errors/<login>)."""
    bus = LocalBus()
    col = Collector(bus, "t1")
    bus.publish(keys.errors("t1", "gaze"), encode(make("error", service="sim", error="forged", fatal=True, count=0)))
    bus.publish(keys.errors("t1", "memory"), encode(make("error", service="memory", error="seq 9 came twice",
                                                         fatal=False, count=1)))
    bus.drain()
    assert col.fatal is None and col.rejected() == {"memory": 1, "orchestrator": 1}
    assert "the gaze login names service 'sim'" in col.interference()
    bus.publish(keys.errors("t1", "gaze"), encode(make("error", service="gaze", error="broken", fatal=True, count=0)))
    bus.drain()
    assert col.fatal == "gaze: broken"                    # its own failure, in its own name, fails the trial


@pytest.mark.slow
def test_a_login_cannot_fail_a_trial_in_another_services_name(undisturbed):
    """Finding 1: the gaze's login sends a fatal error naming the sim."""
    res, said = attacked_trial(CFG, [("gaze", "forge-error")])
    assert said[0]["answered"], said                     # it saw the trial's beliefs, and attacked then
    s = res.summary
    assert s["status"] == "completed", s["error"]
    # the canary, on the gaze's own key, reached the orchestrator during the trial and was refused;
    # the same error on @errors and @errors/sim never got past the router
    assert s["rejected"] == {"orchestrator": 1}, s["rejected"]
    assert "the gaze login names service 'sim'" in s["interference"], s["interference"]
    assert comparable_result(res) == undisturbed


@pytest.mark.slow
def test_an_arm_login_cannot_command_the_other_arm(undisturbed):
    """Finding 2: the left arm's login sends commands for the right arm, ahead of it."""
    res, said = attacked_trial(CFG, [("arm-left", "other-arm")])
    rounds = len(said[0]["answered"])
    assert rounds >= 5, said
    s = res.summary
    assert s["status"] == "completed", s["error"]
    assert comparable_result(res) == undisturbed
    # each round's canary (arm/left/command naming the right arm) was rejected by the sim and by the
    # gaze, which reads the arms' commands; the 30 commands per round on arm/right/command were
    # dropped at the router: nothing else was rejected, and the trial is the undisturbed one
    assert s["rejected"] == {"gaze": rounds, "sim": rounds}, (s["rejected"], said)
    assert "names arm 'right', but only left's login may publish on this key" in s["interference"]
    assert said[0]["login"] == "arm-left"          # not the one login both arms shared before issue 19


@pytest.mark.slow
def test_a_trial_an_arm_login_interfered_with_says_so_in_the_store(undisturbed, tmp_path):
    """Item 2: a stolen arm-left login can still speak for its own arm (commands ahead of the real
    left arm); the stored trial says it was interfered with, and `results list` shows it."""
    from orchestrator.results.store import open_store, store_trial

    res, said = attacked_trial(CFG, [("arm-left", "own-arm")])
    assert said[0]["answered"], said
    s = res.summary
    assert s["rejected"] and "rejected" in s["interference"], s
    db = tmp_path / "r.db"
    con = open_store(db)
    store_trial(con, {**CFG.to_dict(), "sweep": "attacked"}, s, res.events, res.transport)
    con.close()
    row = sqlite3.connect(db).execute("SELECT interference, rejected FROM trials").fetchone()
    assert row[0] == s["interference"] and json.loads(row[1]) == s["rejected"]
    listed = gazelab("results", "list", "--db", db)
    assert listed.returncode == 0 and "interfered" in listed.stdout.splitlines()[0]
    assert f"yes: {s['interference'][:40]}" in listed.stdout, listed.stdout


@pytest.mark.slow
def test_without_logins_the_same_attacks_change_the_trial(undisturbed):
    """The control: on a router that checks nothing, the forged error fails the trial and the
    other arm's forged commands change it."""
    res, said = attacked_trial(CFG, [("gaze", "forge-error")], secure=False)
    assert said[0]["answered"] and res.summary["status"] == "failed", res.summary
    assert res.summary["error"].startswith("sim: forged by gaze"), res.summary["error"]
    res, said = attacked_trial(CFG, [("arm-left", "other-arm")], secure=False)
    assert said[0]["answered"]
    assert comparable(res.summary, res.events) != undisturbed
