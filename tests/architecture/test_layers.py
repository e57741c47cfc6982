"""The floors of the house (docs/architecture.md, 'The layers'), enforced by import-linter: the
contracts in pyproject.toml ([tool.importlinter]) hold, and breaking one, with an import hidden in
a function as the old circles were, makes `lint-imports` fail naming the contract."""
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
LINT = str(Path(sys.executable).with_name("lint-imports"))
TREE = ("protocol", "robots", "services", "orchestrator", "bridges", "tools", "pyproject.toml")


def lint(cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([LINT, "--no-cache"], cwd=cwd, capture_output=True, text=True, timeout=120)


def test_every_import_contract_is_kept():
    p = lint(REPO)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "8 kept, 0 broken" in p.stdout


@pytest.fixture
def scratch(tmp_path):
    for name in TREE:
        src = REPO / name
        if src.is_dir():
            shutil.copytree(src, tmp_path / name, ignore=shutil.ignore_patterns("__pycache__", "data"))
        else:
            shutil.copy(src, tmp_path / name)
    return tmp_path


def _add(path: Path, code: str):
    path.write_text(path.read_text() + "\n\n" + code + "\n")


@pytest.mark.parametrize("module, code, contract", [
    ("protocol/keys.py", "def _hidden():\n    from orchestrator import store  # noqa: F401",
     "protocol is the contract: it imports nothing else of gazelab"),
    ("services/runtime/bus.py", "def _hidden():\n    from services.arm import qmdp  # noqa: F401",
     "the service shell knows no science, no driver and no orchestrator"),
    ("services/gaze/search.py", "def _hidden():\n    from robots.sapien_sim import render  # noqa: F401",
     "the science knows neither the orchestrator nor any driver"),
    ("robots/kinematic/world.py", "def _hidden():\n    from services.perception import detect  # noqa: F401",
     "a driver imports no science and no orchestrator"),
    ("bridges/ros2/messages.py", "def _hidden():\n    from services.memory import service  # noqa: F401",
     "a bridge imports no science, no driver and no orchestrator"),
    ("protocol/schema.py", "def _hidden():\n    from protocol import codec  # noqa: F401",
     "no import circles: no module imports itself through others"),
])
def test_a_forbidden_import_breaks_the_contract_it_names(scratch, module, code, contract):
    _add(scratch / module, code)
    p = lint(scratch)
    assert p.returncode == 1, p.stdout + p.stderr
    # "... BROKEN", or "... BROKEN (1 ignored import)" for the contract with the ROS 2 driver's seam
    broken = [line for line in p.stdout.splitlines() if re.search(r" BROKEN( \(\d+ ignored imports?\))?$", line)]
    assert len(broken) >= 1 and any(line.startswith(contract) for line in broken), p.stdout
