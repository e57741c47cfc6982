"""The readings of the paper kept as switches (docs/choices.md, "Switches"): each is a validated
trial setting, and each is wired: its alternative changes the trial."""
import pytest

from protocol.config import SWITCHES, ConfigError, TrialConfig
from orchestrator.run.trial import run_local


def test_each_switch_takes_its_values_and_refuses_others():
    for name, values in SWITCHES.items():
        assert getattr(TrialConfig(), name) == values[0]            # the default is listed first
        for v in values:
            assert getattr(TrialConfig(**{name: v}), name) == v
        with pytest.raises(ConfigError, match=name):
            TrialConfig(**{name: "no-such-reading"})


def _log(cfg):
    res = run_local(cfg)
    assert res.summary["status"] == "completed", res.summary
    return [(e["t"], e["source"], e["kind"], str(e["data"])) for e in res.events if e["kind"] != "end"]


@pytest.fixture(scope="module")
def default_log():
    return _log(TrialConfig(strategy="rug", seed=3, duration_s=60))


@pytest.mark.parametrize("name, value", [(n, v) for n, vs in SWITCHES.items() for v in vs[1:]])
def test_each_switch_changes_the_trial(default_log, name, value):
    assert _log(TrialConfig(strategy="rug", seed=3, duration_s=60, **{name: value})) != default_log
