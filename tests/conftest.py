"""Fixtures the test modules share (pytest finds them here): the container images, built once per
session by deploy/build.sh (`image`, for tests/deploy/test_docker.py and tests/deploy/test_compose.py; skips,
saying why, where no Docker engine answers). Plain helpers (the one subprocess helper `gazelab`,
the comparable trial) are in helpers.py, sample messages in samples.py, constructed results
stores in stores.py; no test module imports from another.

The default suite (`make test`) leaves out the tests marked slow and docker (pyproject.toml). It
runs on every core (pytest-xdist, `-n auto`): each xdist worker is given its own share of the CPUs
(`pytest_configure`), so that the trials of two workers, whose processes each pin themselves to the
last CPU they may use (orchestrator/run/cluster.py), do not share one core while the other idles.
"""
import os
import shutil
import subprocess

import pytest

from tests.helpers import BUILD_TIMEOUT_S, IMAGE, REPO


def pytest_configure(config):
    worker = os.environ.get("PYTEST_XDIST_WORKER")            # gw0, gw1, ... under -n
    if not worker or not hasattr(os, "sched_setaffinity"):
        return
    cpus = sorted(os.sched_getaffinity(0))
    n = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
    share = cpus[int(worker[2:]) % len(cpus)::n] or cpus
    os.sched_setaffinity(0, share)


def docker_ok() -> str | None:
    if shutil.which("docker") is None:
        return "no docker CLI on PATH"
    p = subprocess.run(["docker", "info"], capture_output=True, text=True, timeout=60)
    if p.returncode != 0:
        return "no Docker engine answers ('docker info' failed: " + (p.stderr.strip().splitlines() or ["?"])[-1] + ")"
    return None


@pytest.fixture(scope="session")
def image():
    """gazelab:latest, built (or found up to date) by deploy/build.sh; GAZELAB_DOCKER_REBUILD=1 rebuilds the base image too."""
    why = docker_ok()
    if why:
        pytest.skip(why)
    cmd = [str(REPO / "deploy" / "build.sh")]
    if os.environ.get("GAZELAB_DOCKER_REBUILD") == "1":
        cmd.append("--force-base")
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=BUILD_TIMEOUT_S)
    assert p.returncode == 0, f"deploy/build.sh failed:\n{p.stdout[-3000:]}\n{p.stderr[-3000:]}"
    for tag in ("gazelab-base:bookworm", IMAGE):
        assert subprocess.run(["docker", "image", "inspect", tag], capture_output=True).returncode == 0, tag
    return IMAGE
