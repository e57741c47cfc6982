"""The project's container image (issue 10, deploy/): deploy/build.sh builds gazelab-base:bookworm
and gazelab:latest with no network inside the build, and a trial in a container equals the same
trial on the host: the summary (but its trial_id and wall time) and the whole event log.

The image tests carry the `docker` marker (`pytest -m docker`) and skip, saying why, where no
Docker engine answers. The first one builds the images (minutes from nothing, seconds when they
exist); GAZELAB_DOCKER_REBUILD=1 rebuilds the base image as well. The lock's agreement with
pyproject.toml needs no engine and is part of the fast suite.
"""
import json
import os
import re
import sqlite3
import subprocess
from importlib import metadata
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

from tests.helpers import BUILD_TIMEOUT_S, REPO, gazelab

LOCK = REPO / "deploy" / "requirements.lock"
TRIAL = ["trial", "--json", "--strategy", "rug", "--seed", "3", "--duration", "60"]
# The image's stand-in for what sapien asks for (deploy/requirements.lock's header).
SWAPPED = {"opencv-python": "opencv-python-headless"}


def locked() -> dict[str, str]:
    pins = {}
    for line in LOCK.read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            name, version = line.split("==")
            pins[canonicalize_name(name)] = version
    return pins


def test_lock_pins_every_dependency_of_the_project_and_of_itself():
    pins = locked()
    assert "opencv-python" not in pins and "opencv-python-headless" in pins
    project = [Requirement(r) for r in metadata.requires("gazelab") or []]
    for req in project:
        # the image and `make setup` install the test and ros2 extras too (the bridge's tests run in CI)
        if req.marker is None or any(req.marker.evaluate({"extra": x}) for x in ("test", "ros2")):
            name = canonicalize_name(SWAPPED.get(req.name, req.name))
            assert name in pins, f"{req} is not in {LOCK.name}"
            assert req.specifier.contains(pins[name], prereleases=True), f"{name}=={pins[name]} breaks {req}"
    # Closed under requirements, as far as this environment holds the locked versions' metadata.
    for name, version in pins.items():
        try:
            dist = metadata.distribution(name)
        except metadata.PackageNotFoundError:
            continue
        if dist.version != version:
            continue
        for req in map(Requirement, dist.requires or []):
            if req.marker is None or req.marker.evaluate({"extra": ""}):
                assert canonicalize_name(SWAPPED.get(req.name, req.name)) in pins, f"{name} needs {req}"


def docker_run(image, *args, mount=None, entrypoint=None):
    cmd = ["docker", "run", "--rm", "--network", "none", "--user", f"{os.getuid()}:{os.getgid()}"]
    # the host's OpenBLAS kernel, as deploy/compose.yaml passes it: the visual memory's weighted
    # moments are one BLAS product, whose last bits follow the kernel (docs/choices.md, "Trials and the clock")
    if "OPENBLAS_CORETYPE" in os.environ:
        cmd += ["-e", "OPENBLAS_CORETYPE"]
    if mount is not None:
        cmd += ["-v", f"{mount}:/data"]
    if entrypoint is not None:
        cmd += ["--entrypoint", entrypoint]
    return subprocess.run([*cmd, image, *args], capture_output=True, text=True, timeout=300)


def event_log(db: Path) -> list[tuple]:
    with sqlite3.connect(db) as c:
        (tid,) = c.execute("SELECT trial_id FROM trials").fetchone()
        trial = c.execute("SELECT config, config_hash, status FROM trials").fetchone()
        events = c.execute("SELECT seq, t, source, kind, data FROM events WHERE trial_id = ? ORDER BY seq",
                           (tid,)).fetchall()
    # The trial's end event repeats its summary, trial_id included.
    return [trial, *((seq, t, src, kind, comparable(json.loads(data))) for seq, t, src, kind, data in events)]


def comparable(summary):
    """A summary (or an event's data) without what differs between two runs of one trial."""
    if not isinstance(summary, dict):
        return summary
    return {k: v for k, v in summary.items() if k not in ("trial_id", "wall_s")}


@pytest.mark.docker
@pytest.mark.timeout(BUILD_TIMEOUT_S + 300)
def test_image_installs_the_lock_with_headless_opencv(image):
    probe = ("import cv2, json, importlib.metadata as m; "
             "print(json.dumps(sorted(f\"{d.metadata['Name'].lower()}=={d.version}\" for d in m.distributions())))")
    p = docker_run(image, "-c", probe, entrypoint="python")
    assert p.returncode == 0, p.stderr
    inside = {re.sub(r"[-_.]+", "-", d.split("==")[0]): d.split("==")[1] for d in json.loads(p.stdout)}
    assert inside.pop("gazelab") == "0.1.0"
    inside.pop("pip")       # the venv's own installer, not pinned
    assert inside == locked()


@pytest.mark.docker
@pytest.mark.timeout(BUILD_TIMEOUT_S + 300)
@pytest.mark.parametrize("transport", ["local", "zenoh"])
def test_trial_in_a_container_equals_the_trial_on_the_host(image, tmp_path, transport):
    host_db, box = tmp_path / "host.db", tmp_path / "box"
    box.mkdir()
    host = gazelab(*TRIAL, "--db", host_db, cwd=tmp_path)
    assert host.returncode == 0, host.stderr
    boxed = docker_run(image, *TRIAL, "--transport", transport, "--db", "/data/box.db", mount=box)
    assert boxed.returncode == 0, boxed.stderr
    host_summary, box_summary = json.loads(host.stdout), json.loads(boxed.stdout)
    assert host_summary["status"] == "completed" and host_summary["events"] > 0
    assert comparable(box_summary) == comparable(host_summary)
    host_log, box_log = event_log(host_db), event_log(box / "box.db")
    assert len(host_log) > 10
    assert box_log == host_log
