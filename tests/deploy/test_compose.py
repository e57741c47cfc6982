"""deploy/compose.yaml for real (issue 10, docs/deploy.md): the one command, deploy/sweep.sh, runs
a small sweep in containers (a router, two trials' worth of workers, the orchestrator); one sim
worker's container is killed mid-sweep. Every trial of the grid is stored exactly once, and each
one's event log equals the same seed's trial run by local processes on the host
(orchestrator.run.trial.run_local). The compose router refuses a client without a login and drops
what a logged-in worker publishes on another kind's keys.

Marker `docker`, like tests/deploy/test_docker.py (whose `image` fixture builds the images); skipped,
saying why, where no Docker engine answers or no compose is installed. Every compose project has
a name of its own and is taken down (`down -v`) however the test ends.
"""
import json
import os
import shutil
import sqlite3
import subprocess
import time
import uuid
from pathlib import Path

import pytest

from tests.helpers import IMAGE, REPO, comparable

COMPOSE_FILE = REPO / "deploy" / "compose.yaml"
SWEEP_SH = REPO / "deploy" / "sweep.sh"
STRATEGIES = ("rug", "random")
SEEDS = 3
DURATION_S = 300
SWEEP_TOML = f"""name = "compose-test"
strategies = {json.dumps(list(STRATEGIES))}
trials = {SEEDS}
duration_s = {DURATION_S}
seed_base = 11
"""
SWEEP_TIMEOUT_S = 420

DOCKER = [pytest.mark.docker, pytest.mark.timeout(1800 + SWEEP_TIMEOUT_S)]


def docker_test(f):
    for m in DOCKER:
        f = m(f)
    return f


def compose_cmd() -> list[str] | None:
    """docker-compose 1.29 where it is installed (this machine), else the v2 plugin."""
    if shutil.which("docker-compose"):
        return ["docker-compose"]
    if subprocess.run(["docker", "compose", "version"], capture_output=True).returncode == 0:
        return ["docker", "compose"]
    return None


@pytest.fixture(scope="module")
def compose(image):            # conftest.py's fixture: the images built
    cmd = compose_cmd()
    if cmd is None:
        pytest.skip("neither docker-compose nor the compose v2 plugin (`docker compose`) is installed")
    return cmd


@pytest.fixture
def project(compose, tmp_path):
    """A unique compose project over tmp_path's secrets and out folders, taken down at the end."""
    from orchestrator.run.security import make_secrets

    name = f"gazelabtest{uuid.uuid4().hex[:8]}"
    secrets = make_secrets(tmp_path / "secrets")
    out = tmp_path / "out"
    out.mkdir()
    env = dict(os.environ, GAZELAB_UID=str(os.getuid()), GAZELAB_GID=str(os.getgid()), GAZELAB_SECRETS=str(secrets),
               GAZELAB_OUT=str(out), GAZELAB_IMAGE=IMAGE, COMPOSE=" ".join(compose))

    def run(*args, timeout=300, check=True):
        p = subprocess.run([*compose, "-f", str(COMPOSE_FILE), "-p", name, *args], env=env, capture_output=True,
                           text=True, timeout=timeout)
        assert not check or p.returncode == 0, f"compose {' '.join(args)}: {p.stderr[-2000:]}"
        return p

    try:
        yield {"name": name, "secrets": secrets, "out": out, "env": env, "run": run}
    finally:
        run("down", "-v", "--remove-orphans", "--timeout", "5", check=False)


def containers(name: str, service: str, *flags) -> list[str]:
    p = subprocess.run(["docker", "ps", "-q", *flags, "--filter", f"label=com.docker.compose.project={name}",
                        "--filter", f"label=com.docker.compose.service={service}"],
                       capture_output=True, text=True, check=True)
    return p.stdout.split()


def inspect(cid: str) -> dict:
    return json.loads(subprocess.run(["docker", "inspect", cid], capture_output=True, text=True, check=True).stdout)[0]


def check_containers(name: str) -> dict[str, int]:
    """Every container of the project runs as this user, publishes no port on the host and has
    only its own secret mounted (the orchestrator also /data); returns the count per service."""
    count = {}
    for service, secret in [("router", "users.txt"), ("orchestrator", "orchestrator.cred"),
                            *((k, f"{k}.cred") for k in ("sim", "perception", "memory", "arm-left", "arm-right", "gaze"))]:
        for cid in containers(name, service, "-a"):
            info = inspect(cid)
            assert info["Config"]["User"] == f"{os.getuid()}:{os.getgid()}", (service, info["Config"]["User"])
            assert not info["HostConfig"]["PortBindings"], (service, "publishes a port on the host")
            want = [f"/run/secrets/{secret}"] + (["/data"] if service == "orchestrator" else [])
            assert sorted(m["Destination"] for m in info["Mounts"]) == sorted(want), (service, info["Mounts"])
            assert all(m["RW"] is False for m in info["Mounts"] if m["Destination"].startswith("/run/secrets")), service
            count[service] = count.get(service, 0) + 1
    return count


def stored(db: Path) -> int:
    if not db.exists():
        return 0
    try:
        with sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=1) as c:
            return c.execute("SELECT count(*) FROM trials").fetchone()[0]
    except sqlite3.OperationalError:          # not made yet, or locked for a moment
        return 0


@docker_test
def test_sweep_in_containers_survives_a_killed_worker_and_equals_the_host(project):
    """deploy/sweep.sh runs the sweep (2 trials at once); a sim container is SIGKILLed once the
    first trial is stored. Then: each trial of the grid stored once, completed, and its event log
    the host's for the same seed."""
    from orchestrator.results.store import open_store, trial_events
    from orchestrator.run.trial import run_local
    from protocol.config import TrialConfig

    out, name = project["out"], project["name"]
    (out / "small.toml").write_text(SWEEP_TOML)
    db = out / "small.db"
    sweep = subprocess.Popen([str(SWEEP_SH), str(out / "small.toml"), "--out", str(out), "--secrets",
                              str(project["secrets"]), "--project", name, "--trials-at-once", "2", "--no-build"],
                             env=project["env"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + SWEEP_TIMEOUT_S
        while stored(db) < 1 and sweep.poll() is None and time.monotonic() < deadline:
            time.sleep(0.1)
        assert sweep.poll() is None, "the sweep ended before any worker could be killed:\n" + sweep.stdout.read()
        before = stored(db)
        sims = containers(name, "sim")
        assert len(sims) == 2, sims
        subprocess.run(["docker", "kill", "--signal", "KILL", sims[0]], check=True, capture_output=True)
        killed_at = stored(db)
        assert killed_at < len(STRATEGIES) * SEEDS, "the kill came after the last trial: nothing was tested"
        running = check_containers(name)
        log, _ = sweep.communicate(timeout=SWEEP_TIMEOUT_S)
    finally:
        if sweep.poll() is None:
            sweep.kill()
    assert sweep.returncode == 0, log[-4000:]

    con = open_store(db)
    rows = con.execute("SELECT trial_id, config, status FROM trials").fetchall()
    configs = [json.loads(c) for _, c, _ in rows]
    assert sorted((c["strategy"], c["seed"]) for c in configs) == sorted(
        (s, 11 + i) for s in STRATEGIES for i in range(SEEDS)), "each trial of the grid exactly once"
    assert all(status == "completed" for _, _, status in rows), rows
    attempts = con.execute("SELECT outcome, reason FROM attempts").fetchall()
    print(f"containers: {running}; stored before the kill: {before}, at the kill: {killed_at}; attempts: {attempts}")
    assert (out / "small-report" / "report.html").is_file() and (out / "small-report" / "report.md").is_file()

    for (tid, _, _), config in zip(rows, configs):
        summary = json.loads(con.execute("SELECT summary FROM trials WHERE trial_id=?", (tid,)).fetchone()[0])
        host = run_local(TrialConfig.from_dict(config))
        assert len(host.events) > 10
        assert comparable(summary, trial_events(con, tid)) == comparable(host.summary, host.events), config


PROBE = Path(__file__).with_name("compose_probe.py")


@docker_test
def test_compose_router_refuses_strangers_and_other_kinds_keys(project):
    """Only the router of the compose file is up; a probe container on its network logs in (or
    not) and publishes on keys its login may and may not publish."""
    run, name = project["run"], project["name"]
    run("up", "-d", "router")
    (router,) = containers(name, "router")
    info = inspect(router)
    assert info["Config"]["User"] == f"{os.getuid()}:{os.getgid()}"
    assert not info["HostConfig"]["PortBindings"] and not info["NetworkSettings"]["Ports"], "nothing published"
    mounts = {m["Destination"]: m for m in info["Mounts"]}
    assert sorted(mounts) == ["/run/secrets/users.txt"], mounts      # the router's one secret, nothing else
    (net,) = info["NetworkSettings"]["Networks"]
    assert json.loads(subprocess.run(["docker", "network", "inspect", net], capture_output=True, text=True,
                                     check=True).stdout)[0]["Internal"] is True

    probe = subprocess.run(
        ["docker", "run", "--rm", "--network", net, "--user", f"{os.getuid()}:{os.getgid()}",
         "-v", f"{project['secrets']}:/secrets:ro", "-v", f"{PROBE}:/probe.py:ro", "--entrypoint", "python",
         IMAGE, "/probe.py", "tcp/router:7447", "/secrets"],
        capture_output=True, text=True, timeout=180)
    assert probe.returncode == 0, probe.stderr[-3000:]
    said = json.loads(probe.stdout.strip().splitlines()[-1])
    assert said["anonymous"] == "refused" and said["wrong_password"] == "refused", said
    # each receiver hears its key from the one login allowed to publish it, from no other
    assert [tuple(h) for h in said["heard"]] == sorted([
        ("orchestrator", "gazelab/tprobe/sim/summary", "sim"),
        ("sim", "gazelab/tprobe/@control", "orchestrator"),
        ("sim", "gazelab/tprobe/arm/left/command", "arm-left")]), said


@pytest.mark.parametrize("args, says", [
    (["--trials-at-once", "0"], "--trials-at-once must be a whole number"),
    (["--project", "Bad Name"], "--project must be lower-case"),
    (["--frobnicate"], "unknown option '--frobnicate'"),
    (["quick", "noise"], "one sweep at a time"),
    (["missing.toml"], "no sweep file 'missing.toml'"),
])
def test_sweep_sh_refuses_bad_arguments_with_one_line(args, says, tmp_path):
    """Bad arguments exit 2 with one line, before anything is built or started (no engine needed)."""
    p = subprocess.run([str(SWEEP_SH), *args], capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert p.returncode == 2 and p.stderr.startswith("sweep.sh: ") and says in p.stderr, p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and not (tmp_path / "out").exists()


def test_sweep_sh_help_says_what_it_does():
    p = subprocess.run([str(SWEEP_SH), "--help"], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0 and "Usage: deploy/sweep.sh" in p.stdout and "--trials-at-once" in p.stdout
