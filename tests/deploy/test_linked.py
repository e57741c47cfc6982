"""Way 2 of docs/deploy.md in containers (issue 23, item 5): two compose projects, "host a" and
"host b" (deploy/compose.yaml + deploy/compose.linked.yaml), each on its own internal Docker
network, whose only connection is a third network that only their two routers join; b's router
links to a's over TLS (certificates of `gazelab certs`, mounted read-only) with logins and the
access rules. One set of workers in each project; the orchestrator in a runs a sweep on both.
Mid-sweep, b's router is disconnected from the link network for longer than the routers' lease,
then connected again. Then: every trial stored once, completed, and equal to the same seed's
trial run by local processes on the host (orchestrator.run.trial.run_local); some trials ran on
b's workers; the attempts lost to the cut are the ones with a worker of b. And from a container on
b's network, a's router is out of reach (no name, no route), while from the link network its TLS
port answers.

Marker `docker`, like tests/deploy/test_compose.py (conftest.py's `image` fixture builds the
images); skipped, saying why, where no Docker engine answers or no compose is installed. The two
projects and the link network have names of their own and are removed however the test ends."""
import json
import os
import sqlite3
import subprocess
import time
import uuid

import pytest

from tests.deploy.test_compose import COMPOSE_FILE, compose_cmd, containers, inspect, stored
from tests.deploy.test_hosts import check_against_undisturbed
from tests.helpers import GAZELAB, IMAGE, REPO

LINKED_FILE = REPO / "deploy" / "compose.linked.yaml"
PROBE = REPO / "tests" / "deploy" / "hosts_probe.py"
ROLES = ("sim", "perception", "memory", "arm-left", "arm-right", "gaze")
ROUTER_LEASE_MS = 2000
# 6 trials of 120 simulated s (3 seeds x rug and random), 2 at once (one set of workers per project)
STRATEGIES, SEEDS, DURATION_S = ("rug", "random"), 3, 120
SWEEP_TOML = (f'name = "linked"\nstrategies = {json.dumps(list(STRATEGIES))}\ntrials = {SEEDS}\n'
              f'duration_s = {DURATION_S}\nseed_base = 21\n')
SWEEP_TIMEOUT_S = 600

pytestmark = [pytest.mark.docker, pytest.mark.timeout(1800 + SWEEP_TIMEOUT_S)]


@pytest.fixture
def linked(image, tmp_path):
    """Secrets, certificates and the link network; run(host, *compose args) for project a or b;
    both projects taken down and the network removed at the end."""
    from orchestrator.run.security import make_secrets

    cmd = compose_cmd()
    if cmd is None:
        pytest.skip("neither docker-compose nor the compose v2 plugin (`docker compose`) is installed")
    tag = uuid.uuid4().hex[:8]
    link = f"gazelablink{tag}"
    secrets = make_secrets(tmp_path / "secrets")
    certs = tmp_path / "certs"
    p = subprocess.run([*GAZELAB, "certs", "--out", certs, "--host", "a=router-a", "--host", "b=router-b"],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    out = tmp_path / "out"
    out.mkdir()
    names = {h: f"gazelabtest{tag}{h}" for h in "ab"}
    base = dict(os.environ, GAZELAB_UID=str(os.getuid()), GAZELAB_GID=str(os.getgid()), GAZELAB_SECRETS=str(secrets),
                GAZELAB_OUT=str(out), GAZELAB_IMAGE=IMAGE, GAZELAB_LINK_NETWORK=link,
                GAZELAB_ROUTER_LEASE_MS=str(ROUTER_LEASE_MS), GAZELAB_SWEEP="/data/linked.toml")
    env = {"a": dict(base, GAZELAB_HOST="a", GAZELAB_TLS=str(certs / "a")),
           "b": dict(base, GAZELAB_HOST="b", GAZELAB_TLS=str(certs / "b"), GAZELAB_LINK_TO="tls/router-a:7448")}

    def run(host, *args, timeout=300, check=True):
        p = subprocess.run([*cmd, "-f", str(COMPOSE_FILE), "-f", str(LINKED_FILE), "-p", names[host], *args],
                           env=env[host], capture_output=True, text=True, timeout=timeout)
        assert not check or p.returncode == 0, f"compose ({host}) {' '.join(args)}: {p.stderr[-2000:]}"
        return p

    subprocess.run(["docker", "network", "create", "--internal", link], check=True, capture_output=True)
    try:
        yield {"names": names, "secrets": secrets, "out": out, "link": link, "run": run}
    finally:
        for h in "ba":
            run(h, "down", "-v", "--remove-orphans", "--timeout", "5", check=False)
        subprocess.run(["docker", "network", "rm", link], capture_output=True)


def probe(network: str, secrets, *args, timeout=120) -> object:
    """hosts_probe.py in a container of the image on `network`; its JSON answer."""
    p = subprocess.run(["docker", "run", "--rm", "--network", network, "--user", f"{os.getuid()}:{os.getgid()}",
                        "-v", f"{secrets}:/secrets:ro", "-v", f"{PROBE}:/probe.py:ro", "--entrypoint", "python",
                        IMAGE, "/probe.py", *args], capture_output=True, text=True, timeout=timeout)
    assert p.returncode == 0, p.stderr[-3000:]
    return json.loads(p.stdout.strip().splitlines()[-1])


REACH = """
import json, socket, sys
out = {}
for target in sys.argv[1:]:
    host, port = target.rsplit(":", 1)
    try:
        socket.create_connection((host, int(port)), 3).close()
        out[target] = "reached"
    except OSError as e:
        out[target] = type(e).__name__
print(json.dumps(out))
"""


def reach(network: str, *targets) -> dict:
    """Which HOST:PORT a plain TCP connection from a container on `network` reaches."""
    p = subprocess.run(["docker", "run", "--rm", "--network", network, "--entrypoint", "python", IMAGE, "-c", REACH,
                        *targets], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr[-3000:]
    return json.loads(p.stdout.strip().splitlines()[-1])


def project_network(name: str) -> str:
    return f"{name}_gazelab"


def test_two_compose_projects_linked_only_by_their_routers_over_tls_survive_a_cut_link(linked):
    run, names, secrets, out, link = linked["run"], linked["names"], linked["secrets"], linked["out"], linked["link"]
    ones = [x for r in ROLES for x in ("--scale", f"{r}=1")]
    run("b", "up", "-d", *ones, "router", *ROLES)
    run("a", "up", "-d", *ones, "router", *ROLES)

    # a's orchestrator login sees the workers of both projects on a's router (through b's link)
    hostname = {h: {inspect(c)["Config"]["Hostname"] for r in ROLES for c in containers(names[h], r)} for h in "ab"}
    assert all(len(hostname[h]) == len(ROLES) for h in "ab"), hostname
    net_a = project_network(names["a"])
    deadline = time.monotonic() + 180
    while True:
        seen = probe(net_a, secrets, "workers", "tcp/router:7447", "/secrets", "orchestrator")
        have = {h for h in "ab" for w in seen for name in hostname[h] if name in w}
        if have == {"a", "b"} and len(seen) == 2 * len(ROLES):
            break
        assert time.monotonic() < deadline, f"a's router sees {seen}\n{run('b', 'logs', '--tail', '30', 'router').stdout}"
        time.sleep(2)

    # the networks are separate: from b's network, a's router has no name and no route; from the
    # link network, its TLS port answers (so the check above could have failed)
    (router_a,) = containers(names["a"], "router")
    (router_b,) = containers(names["b"], "router")
    nets = inspect(router_a)["NetworkSettings"]["Networks"]
    ips = [nets[n]["IPAddress"] for n in (link, net_a)]
    from_b = reach(project_network(names["b"]), "router-a:7448", *(f"{ip}:{port}" for ip in ips for port in (7447, 7448)))
    assert all(v != "reached" for v in from_b.values()), from_b
    from_link = reach(link, "router-a:7448", "router-a:7447")
    assert from_link["router-a:7448"] == "reached" and from_link["router-a:7447"] != "reached", from_link
    # over the link, a plain TCP client with a valid login is refused on the TLS port
    assert probe(link, secrets, "join", "tcp/router-a:7448", "/secrets", "orchestrator") == "refused"

    # the sweep, from a's orchestrator; b's router cut off the link once the first trial is stored
    (out / "linked.toml").write_text(SWEEP_TOML)
    db = out / "linked.db"
    run("a", "up", "-d", "--no-deps", "orchestrator")
    (orch,) = containers(names["a"], "orchestrator", "-a")
    deadline = time.monotonic() + SWEEP_TIMEOUT_S
    while stored(db) < 1 and inspect(orch)["State"]["Running"] and time.monotonic() < deadline:
        time.sleep(0.2)
    assert inspect(orch)["State"]["Running"], "the sweep ended before the cut:\n" + run("a", "logs", "orchestrator").stdout
    cut_at = stored(db)
    assert cut_at < len(STRATEGIES) * SEEDS, "the cut came after the last trial: nothing was tested"
    t_cut = time.monotonic()
    subprocess.run(["docker", "network", "disconnect", link, router_b], check=True, capture_output=True)
    time.sleep(ROUTER_LEASE_MS / 1000 * 2.5)               # 5 s: well past the 2 s lease
    subprocess.run(["docker", "network", "connect", "--alias", "router-b", link, router_b], check=True,
                   capture_output=True)
    t_back = time.monotonic()
    rc = subprocess.run(["docker", "wait", orch], capture_output=True, text=True, timeout=SWEEP_TIMEOUT_S)
    t_end = time.monotonic()
    logs = subprocess.run(["docker", "logs", orch], capture_output=True, text=True)
    log = logs.stdout + logs.stderr
    assert rc.stdout.strip() == "0", log[-4000:]

    ids = check_against_undisturbed(db, "linked", len(STRATEGIES) * SEEDS)
    con = sqlite3.connect(db)
    att = [(json.loads(w), outcome) for w, outcome in
           con.execute("SELECT workers, outcome FROM attempts WHERE sweep='linked' ORDER BY rowid")]
    con.close()

    def hosts(workers: dict) -> set[str]:
        return {h for w in workers.values() for h in "ab" for name in hostname[h] if name in w}

    assert all(hosts(w) for w, _ in att), att              # every worker id names a container of a or b
    stored_on = [hosts(w) for w, o in att if o == "stored"]
    assert any("b" in h for h in stored_on), att            # trials ran on b's workers, across the link
    lost = [w for w, o in att if o == "retried"]
    assert lost, f"no attempt was lost to the cut:\n{log[-4000:]}"
    assert all("b" in hosts(w) for w in lost), lost        # only attempts with a worker of b were lost
    gone = [line for line in log.splitlines() if "worker(s) gone" in line]
    assert gone and not any(name in line for line in gone for name in hostname["a"]), log[-4000:]
    back = [line for line in log.splitlines() if "back in the pool" in line]
    print(f"\nlinked compose projects: {len(ids)} trials, {len(lost)} attempt(s) lost to the cut and rerun, "
          f"0 lost, 0 duplicated; stored before the cut: {cut_at}; trials stored from attempts with a worker of b: "
          f"{sum('b' in h for h in stored_on)}; cut {t_back - t_cut:.1f} s; sweep end {t_end - t_back:.1f} s after "
          f"the reconnect; progress: {gone} {back}")
