"""The oracle bound (not in the paper): memory holds the true positions, and only in its trials."""
import numpy as np
import pytest

from protocol.codec import decode
from protocol.config import TrialConfig
from orchestrator.run.trial import run_local


def _watch_events(monkeypatch):
    """Every sim event and every beliefs message of the trials run after this, decoded."""
    from services.runtime import bus as busmod
    seen = {"event": [], "beliefs": [], "observations": []}
    original = busmod.LocalBus.publish

    def publish(self, key, payload):
        for part, kind in (("/sim/event/", "event"), ("/memory/beliefs/", "beliefs"),
                           ("/perception/observations", "observations")):
            if part in key:
                seen[kind].append(decode(payload))
        original(self, key, payload)
    monkeypatch.setattr(busmod.LocalBus, "publish", publish)
    return seen


def test_ground_truth_reaches_no_other_strategy(monkeypatch):
    seen = _watch_events(monkeypatch)
    for strategy in ("random", "rug"):
        res = run_local(TrialConfig(strategy=strategy, seed=3, duration_s=20))
        assert res.summary["status"] == "completed", res.summary
    assert seen["event"] and seen["observations"]
    assert not any("truth" in m for m in seen["event"])
    assert not any("truth" in m["event"] for m in seen["observations"])


def test_oracle_memory_holds_the_true_positions_as_dirac_beliefs(monkeypatch):
    seen = _watch_events(monkeypatch)
    res = run_local(TrialConfig(strategy="oracle", seed=3, duration_s=60))
    assert res.summary["status"] == "completed", res.summary
    assert all("truth" in m for m in seen["event"])
    truth = {m["seq"]: {lm["landmark"]: lm["xy"] for lm in m["truth"]} for m in seen["event"]}
    assert len(seen["beliefs"]) == len(seen["event"])
    for b in seen["beliefs"]:
        assert {lm["id"] for lm in b["landmarks"]} == set(truth[b["seq"]])
        for lm in b["landmarks"]:
            p = lm["particles"]
            assert np.ptp(p, axis=0).max() == 0.0                           # all J particles on one point ...
            assert np.allclose(p[0], truth[b["seq"]][lm["id"]], atol=1e-6)   # ... the true centre
    gaze = [e for e in res.events if e["kind"] == "fixation"]
    assert gaze and all(e["data"]["landmark"] is None for e in gaze)          # the gaze is not needed


@pytest.mark.slow     # among the longest of the suite: in `make test-slow` (docs/architecture.md, 'Tests')
def test_oracle_places_more_than_random_at_the_default_condition():
    placed = {s: [run_local(TrialConfig(strategy=s, seed=seed, duration_s=150)).summary["objects_placed"]
                  for seed in (1, 2)] for s in ("oracle", "random")}
    assert min(placed["oracle"]) > max(placed["random"]), placed


def test_the_oracle_runs_with_visual_search_on_as_the_fov_sweep_asks():
    """The FoV experiment turns visual search on for every strategy; the oracle has nothing to
    search for and must still run (it once failed with KeyError 'oracle')."""
    from orchestrator.run.trial import run_local
    from protocol.config import TrialConfig
    res = run_local(TrialConfig(strategy="oracle", seed=1, duration_s=30, fov=(25.0, 20.0), visual_search="on"))
    assert res.summary["status"] == "completed", res.summary["error"]
    assert res.summary["objects_placed"] >= 1
