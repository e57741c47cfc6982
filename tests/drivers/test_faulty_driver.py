"""A failing driver's trial names the cause (issue 19, item 8).

Found (finding 9): a driver returning a malformed result (outcome "ok") made the trial end with
"trial stalled at event 18: the sim waits for gaze, left", the real reason (every receiver
rejected the event) only in the rejected counts; a driver call that never returned ended in
"trial did not finish within 120 wall seconds" without naming the call; --strategy oracle with a
driver that has no ground truth crashed memory mid-trial (KeyError: 'truth').

The faulty drivers (tests/drivers/faulty_drivers.py) are the kinematic driver with one fault
each, registered under the `gazelab.drivers` entry points: in this process for the local trials,
and through a package folder on PYTHONPATH for the worker processes of a local cluster."""
import pytest

from orchestrator.run.trial import run_local
from protocol.config import TrialConfig
from robots import registry
from tests.drivers.faulty_drivers import DRIVERS
from tests.helpers import REPO


def _cfg(driver, **kw):
    return TrialConfig(strategy=kw.pop("strategy", "rug"), seed=4, duration_s=120, driver=driver, **kw)


@pytest.fixture
def faulty(tmp_path, monkeypatch):
    """The faulty drivers installed: a dist-info folder whose entry points name them."""
    info = tmp_path / "gazelab_faulty-0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: gazelab-faulty\nVersion: 0\n")
    (info / "entry_points.txt").write_text("[gazelab.drivers]\n" + "".join(
        f"{name} = tests.drivers.faulty_drivers:{cls.__name__}\n" for name, cls in DRIVERS.items()))
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setenv("PYTHONPATH", f"{tmp_path}:{REPO}")       # the cluster's workers find them too
    registry._entries.cache_clear()
    assert set(DRIVERS) <= set(registry.driver_names())
    yield
    monkeypatch.undo()
    registry._entries.cache_clear()


def test_a_robots_malformed_result_fails_the_trial_naming_the_method(faulty):
    s = run_local(_cfg("faulty-result")).summary
    assert s["status"] == "failed"
    assert "sim: RobotFault: the robot's finish_action(" in s["error"], s["error"]
    assert "outcome: Invalid enum value 'ok'" in s["error"], s["error"]


def test_a_strategy_that_needs_ground_truth_is_refused_at_start_by_a_driver_without_it(faulty):
    s = run_local(_cfg("faulty-notruth", strategy="oracle")).summary
    assert s["status"] == "failed" and "KeyError" not in s["error"], s["error"]
    assert "strategy 'oracle' needs the ground truth (event.truth)" in s["error"], s["error"]
    assert "'faulty-notruth' driver gives none" in s["error"]
    assert run_local(_cfg("faulty-notruth")).summary["status"] == "completed"     # the others need none


@pytest.mark.slow
def test_over_separate_processes_a_failing_driver_is_named(faulty):
    """The same three faults with the sim in a worker process of its own (`gazelab serve sim`)."""
    import zenoh

    from orchestrator.run.cluster import LocalCluster
    from orchestrator.run.trial import run_on_workers, wait_for_workers
    from services.runtime.bus import ZenohBus

    with LocalCluster(lease_ms=1000) as cluster:
        with zenoh.open(cluster.session_config(1000)) as session:
            bus = ZenohBus(session)
            wait_for_workers(bus, cluster.workers, 60, cluster)
            bad = run_on_workers(bus, cluster.workers, _cfg("faulty-result"), trial_timeout_s=60).summary
            none = run_on_workers(bus, cluster.workers, _cfg("faulty-notruth", strategy="oracle"),
                                  trial_timeout_s=60).summary
            # the call that hangs is last: its worker stays inside it until the cluster ends
            hung = run_on_workers(bus, cluster.workers, _cfg("faulty-hang", response_timeout_s=2.0),
                                  trial_timeout_s=60).summary
    assert bad["status"] == "failed" and "the robot's finish_action(" in bad["error"], bad["error"]
    assert "outcome: Invalid enum value 'ok'" in bad["error"]
    assert none["status"] == "failed" and "needs the ground truth" in none["error"], none["error"]
    assert hung["status"] == "failed", hung
    assert "the robot's finish_action(" in hung["error"] and "did not return within 2 s" in hung["error"], hung["error"]
    assert hung["wall_s"] < 30, hung                    # named by the sim, not by the orchestrator's 60 s limit
