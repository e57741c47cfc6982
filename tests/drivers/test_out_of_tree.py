"""A robot from outside the tree (issue 20, item 1): a driver package in a temporary folder, with
its own robot description, registered through the `gazelab.drivers` and `gazelab.robots` entry
points, installed onto PYTHONPATH (a --target folder with its dist-info, as `pip install --target`
makes it: the venv is not touched), learns its models into the user's model cache
($GAZELAB_HOME), passes conformance and runs trials, locally and over Zenoh, by name and by path;
nothing is written inside the project's tree."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from robots.description import DEFAULT_ROBOT, load_robot
from tests.helpers import REPO

DRIVER = '''"""outbot: a robot gazelab does not ship."""
from robots.kinematic.driver import KinematicDriver


class OutbotDriver(KinematicDriver):
    """The kinematic rules played on outbot's own description (self.robot)."""
'''
INIT = '''from pathlib import Path

DESCRIPTION = str(Path(__file__).with_name("outbot.toml"))     # gazelab.robots: the path of the TOML
'''
ENTRY_POINTS = '''[gazelab.drivers]
outbot = outbot.driver:OutbotDriver

[gazelab.robots]
outbot = outbot:DESCRIPTION
'''


def make_package(site: Path) -> Path:
    """outbot installed into `site` as pip --target lays it out: the package and its dist-info."""
    pkg = site / "outbot"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text(INIT)
    (pkg / "driver.py").write_text(DRIVER)
    toml = DEFAULT_ROBOT.read_text().replace('name = "gazebot"', 'name = "outbot"')
    toml = toml.replace("acuity_sd_deg = 0.09", "acuity_sd_deg = 0.07").replace(
        "moveToObject = [2.65, 0.56]", "moveToObject = [2.40, 0.50]")
    (pkg / "outbot.toml").write_text(toml)
    info = site / "outbot-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: outbot\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(ENTRY_POINTS)
    (info / "RECORD").write_text("")
    return pkg / "outbot.toml"


def gazelab(args, env, cwd, timeout=600):
    p = subprocess.run([sys.executable, "-m", "orchestrator.cli", *args], env=env, cwd=cwd, capture_output=True,
                       text=True, timeout=timeout)
    return p.returncode, p.stdout, p.stderr


def tree_state() -> str:
    return subprocess.run(["git", "status", "--porcelain", "--untracked-files=all"], cwd=REPO, capture_output=True,
                          text=True, check=True).stdout


def venv_state() -> list[str]:
    site = Path(sys.prefix) / "lib"
    return sorted(str(p.relative_to(site)) for p in site.glob("python*/site-packages/*"))


@pytest.mark.slow
def test_an_out_of_tree_robot_learns_passes_conformance_and_runs_trials(tmp_path):
    before, venv_before = tree_state(), venv_state()
    toml = make_package(tmp_path / "site")
    home = tmp_path / "home"
    env = dict(os.environ, PYTHONPATH=str(tmp_path / "site"), GAZELAB_HOME=str(home), PYTHONWARNINGS="ignore")
    work = tmp_path / "work"
    work.mkdir()
    sha16 = load_robot(toml).sha256[:16]

    # no models yet: the trial refuses at start, naming this robot and the exact command (no --out
    # into gazelab's shipped files)
    rc, out, err = gazelab(["trial", "--driver", "outbot", "--set", "robot=outbot", "--strategy", "rug",
                            "--duration", "30", "--db", str(work / "r.db")], env, work)
    assert rc == 2, (out, err)
    line = err.strip().splitlines()[-1]
    assert "robot 'outbot'" in line and "relearn it with `gazelab learn" in line and "--robot outbot`" in line, line
    assert "services/" not in line.split("relearn it with", 1)[1], line

    # learn its models: by name and by path (the same description, the same hash, the same cache)
    rc, out, err = gazelab(["learn", "om", "--robot", "outbot"], env, work)
    assert rc == 0, err
    assert f"{home}/models/{sha16}/om-v1.npz" in out, out
    rc, out, err = gazelab(["learn", "qtable", "--robot", str(toml)], env, work)
    assert rc == 0, err
    assert f"{home}/models/{sha16}/qtable-pickplace-v1.json" in out, out
    assert sorted(p.name for p in (home / "models" / sha16).iterdir()) == ["om-v1.npz", "qtable-pickplace-v1.json"]

    rc, out, err = gazelab(["conformance", "--driver", "outbot", "--set", "robot=outbot", "--duration", "30"], env, work)
    assert rc == 0, out[-2000:] + err[-1000:]
    assert "0 failed" in out

    rc, out, err = gazelab(["trial", "--driver", "outbot", "--set", "robot=outbot", "--strategy", "rug",
                            "--duration", "60", "--db", str(work / "r.db"), "--json"], env, work)
    assert rc == 0, err
    local = json.loads(out[out.index("{"):])
    assert local["status"] == "completed" and local["objects_placed"] >= 1, local
    rc, out, err = gazelab(["trial", "--driver", "outbot", "--set", f"robot={toml}", "--strategy", "rug",
                            "--duration", "60", "--transport", "zenoh", "--db", str(work / "r.db"), "--json"], env, work)
    assert rc == 0, err
    over_zenoh = json.loads(out[out.index("{"):])
    drop = ("trial_id", "wall_s", "transport")
    assert {k: v for k, v in over_zenoh.items() if k not in drop} == {k: v for k, v in local.items() if k not in drop}

    assert tree_state() == before, "the out-of-tree robot wrote inside the project's tree"
    assert venv_state() == venv_before
