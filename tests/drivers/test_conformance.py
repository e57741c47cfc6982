"""The conformance suite (orchestrator/conformance/harness.py): both drivers pass, broken ones fail with
the reason, and `gazelab conformance` prints it and exits non-zero on a FAIL."""
import pytest

from orchestrator.conformance.harness import run_local, run_zenoh
from protocol.config import TrialConfig
from robots.kinematic.driver import KinematicDriver
from tests.helpers import gazelab

CFG = TrialConfig(duration_s=40, seed=3)


def failed(checks):
    return {c.name.split("] ", 1)[1]: c.reason for c in checks if not c.ok}


@pytest.mark.parametrize("driver", ["kinematic", "sapien"])
def test_both_drivers_pass(driver):
    checks = run_local(TrialConfig(duration_s=40, seed=3, driver=driver))
    assert len(checks) >= 30
    assert failed(checks) == {}


class SkipsFrames(KinematicDriver):
    """Every third fixation ends without its camera frame."""
    frames = 0

    def camera_frame(self):
        self.frames += 1
        frame = super().camera_frame()
        return None if self.frames % 3 == 0 else frame


class AcceptsStaleSeq(KinematicDriver):
    """Takes an answer one seq behind as if it were for the current event."""
    def _answer(self, who, msg):
        if msg["seq"] == self.seq - 1:
            msg = {**msg, "seq": self.seq}
        super()._answer(who, msg)


class QuickSaccade(KinematicDriver):
    """Forgets the decision time: a fixation costs the saccade alone."""
    def apply_gaze(self, msg):
        super().apply_gaze(msg)
        self.fixation_due -= self.robot.decision


class SilentRejects(KinematicDriver):
    """Drops bad messages without counting or reporting them."""
    def reject(self, why):
        pass


class LogsTheWrongDuration(KinematicDriver):
    """Reports action durations that are not the ones it took."""
    def log(self, source, kind, data):
        if kind == "action":
            data = {**data, "duration": data["duration"] + 0.5}
        super().log(source, kind, data)


class NeverTimesOut(KinematicDriver):
    """Waits for ever for an answer that does not come."""
    def check_timeout(self):
        return False


@pytest.mark.parametrize("broken, check, words", [
    (NeverTimesOut, "a driver that gets no answer fails the trial after response_timeout_s (2 s)", "no summary"),
    (SkipsFrames, "each event's key tag, kind and camera agree with its content", "camera is absent"),
    (AcceptsStaleSeq, "bad commands are rejected, counted and reported, and the trial goes on", "acted on a bad command"),
    (QuickSaccade, "a fixation costs decision + saccade (0.65 + 2 s)", "apart"),
    (SilentRejects, "bad commands are rejected, counted and reported, and the trial goes on", "counted 0 rejected"),
    (LogsTheWrongDuration, "each action's result comes once, with the first frame after its end", "its result came at"),
])
def test_a_broken_driver_fails_with_the_reason(broken, check, words):
    checks = run_local(CFG, make_driver=lambda t, c, bus, robot: broken(t, c, bus, robot))
    bad = failed(checks)
    assert check in bad, bad
    assert words in bad[check]


def run_cli(*args):
    return gazelab("conformance", *args)


def test_cli_prints_each_check_and_exits_0_when_all_pass():
    r = run_cli("--driver", "kinematic", "--duration", "30")
    assert r.returncode == 0, r.stdout + r.stderr
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith(("PASS", "FAIL"))]
    assert len(lines) >= 30 and all(ln.startswith("PASS") for ln in lines)
    assert r.stdout.strip().endswith("passed, 0 failed")


@pytest.mark.parametrize("args, why", [
    (["--driver", "nosuch"], "neither a registered driver"),
    (["--driver", "kinematic", "--duration", "5"], "outside [10.0, 900.0]"),
    (["--driver", "kinematic", "--set", "nosuch=1"], "expected FIELD=VALUE"),
    (["--driver", "true now", "--process"], "--process runs a registered driver"),
    (["--driver", "kinematic", "--clock", "wall", "--duration", "10"], "too short on the wall clock"),
])
def test_cli_bad_arguments_exit_2_with_one_line(args, why):
    r = run_cli(*args)
    assert r.returncode == 2 and why in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_an_external_driver_that_never_joins_fails_with_the_reason():
    r = run_cli("--driver", "sh -c 'echo no robot here >&2; exit 3'", "--timeout", "20")
    assert r.returncode == 1
    assert "FAIL  the driver joins the router: the driver process exited (status 3)" in r.stdout
    assert "no robot here" in r.stdout


@pytest.mark.slow
@pytest.mark.parametrize("driver", ["kinematic", "sapien"])
def test_both_drivers_pass_on_the_wall_clock(driver):
    checks = run_local(TrialConfig(duration_s=20, seed=3, driver=driver, clock="wall"))
    assert failed(checks) == {}


@pytest.mark.slow
def test_an_external_driver_over_zenoh_passes():
    """A driver as its own process, started by a command, joined through a router with logins."""
    checks = run_zenoh(TrialConfig(duration_s=30, seed=5, driver="kinematic"),
                       command="{python} -m orchestrator.cli serve sim --connect {router} --secrets {secrets}"
                       .replace("{python}", __import__("sys").executable))
    assert failed(checks) == {}
