"""Robot descriptions found outside gazelab's tree (issue 20, item 1): by path and by the
`gazelab.robots` entry point; their models in the user's model cache, and a mismatch that names
the trial's robot and the command that makes its model."""
from __future__ import annotations

import pytest

from orchestrator import cli
from orchestrator.run.installed import check_installed
from protocol.config import ConfigError, TrialConfig
from robots import description as d
from services import models as m


def _toml(tmp_path, name="pathbot"):
    p = tmp_path / f"{name}.toml"
    p.write_text(d.DEFAULT_ROBOT.read_text().replace('name = "gazebot"', f'name = "{name}"')
                 .replace("acuity_sd_deg = 0.09", "acuity_sd_deg = 0.08"))
    return p


def test_a_description_by_path(tmp_path):
    p = _toml(tmp_path)
    robot = d.robot_named(str(p))
    assert robot.name == "pathbot" and robot.perception.acuity_sd_deg == 0.08
    assert check_installed(TrialConfig(robot=str(p), driver="kinematic")).robot == str(p)
    with pytest.raises(ConfigError, match="does not exist"):
        check_installed(TrialConfig(robot=str(tmp_path / "nobot.toml"), driver="kinematic"))
    with pytest.raises(ConfigError, match="path of a .toml file"):
        check_installed(TrialConfig(robot="nobot", driver="kinematic"))


class _EP:
    def __init__(self, value, obj):
        self.value, self._obj = value, obj

    def load(self):
        return self._obj


def test_a_description_by_entry_point(tmp_path, monkeypatch):
    p = _toml(tmp_path, "epbot")
    monkeypatch.setattr(d, "_registered", lambda: {"epbot": _EP("epbot:DESCRIPTION", str(p)),
                                                   "badbot": _EP("badbot:DESCRIPTION", 42)})
    d._file_named.cache_clear()
    assert "epbot" in d.known_robots() and "epbot" in d.registered_robots()
    assert d.robot_named("epbot").name == "epbot"
    assert check_installed(TrialConfig(robot="epbot", driver="kinematic")).robot == "epbot"
    with pytest.raises(d.DescriptionError, match="must give the path of its TOML file"):
        d.robot_named("badbot")
    d._file_named.cache_clear()


def test_the_model_cache_is_the_users_and_a_mismatch_names_the_robot(tmp_path, monkeypatch):
    monkeypatch.setenv("GAZELAB_HOME", str(tmp_path / "home"))
    assert m.models_home() == tmp_path / "home" / "models"
    monkeypatch.delenv("GAZELAB_HOME")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert m.models_home() == tmp_path / "xdg" / "gazelab" / "models"
    assert m.ROOT not in m.models_home().parents

    monkeypatch.setattr(m, "CACHE", tmp_path / "cache")
    p = _toml(tmp_path)
    robot = d.robot_named(str(p))
    cfg = TrialConfig(robot=str(p), strategy="rug", driver="kinematic")
    with pytest.raises(d.ModelMismatch) as e:
        m.check_models(cfg, robot)
    msg = str(e.value)
    assert f"this trial's robot '{p}'" in msg and f"`gazelab learn qtable --task pickplace --robot {p}`" in msg
    assert "--out" not in msg                  # nothing of gazebot's shipped files to overwrite
    gazebot = TrialConfig(strategy="rug")
    assert "--out services/arm/data/qtable-pickplace-v1.json" in m.qtable_model(gazebot, d.robot_named()).relearn


@pytest.mark.slow
def test_learn_robot_path_writes_into_the_model_cache(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(m, "CACHE", tmp_path / "cache")
    p = _toml(tmp_path)
    robot = d.robot_named(str(p))
    cfg = TrialConfig(robot=str(p), strategy="rug", driver="kinematic")
    assert cli.main(["learn", "om", "--robot", str(p)]) == 0
    out = tmp_path / "cache" / robot.sha256[:16] / "om-v1.npz"
    assert out.is_file() and str(out) in capsys.readouterr().out
    m.check_made_for(m.load_om(cfg, robot).meta, robot, out, "-")      # made for it, found by hash


@pytest.mark.slow
def test_external_conformance_says_which_driver_it_assigns(capsys):
    """An external command's assignments name driver=kinematic unless --set driver=; the suite says so."""
    assert cli.main(["conformance", "--driver", "false --router {router}", "--timeout", "5"]) == 1
    out = capsys.readouterr().out
    assert "the assignments name driver=kinematic in config.driver (the default; change it with --set driver=NAME)" in out
    assert cli.main(["conformance", "--driver", "false --router {router}", "--timeout", "5", "--set", "driver=sapien"]) == 1
    assert "name driver=sapien in config.driver (given by --set driver" in capsys.readouterr().out
