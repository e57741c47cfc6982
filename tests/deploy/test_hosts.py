"""Many hosts, tested here (issue 23; docs/deploy.md, 'Several hosts', way 2): three network
namespaces as hosts a, b, c (10.77.0.1-3, joined by a bridge: tests/deploy/netns.py), each with its
own router and one set of six workers; the orchestrator and the store on a. The routers link over
TLS (certificates of `gazelab certs`), each asks for logins and applies the access rules, and a
linked router is let through by its certificate. Then, mid-sweep, b is cut off (its interface
down) for longer than the routers' lease and restored; in another sweep c is lost for good (its
processes killed, its namespace deleted). Every trial is stored once and equals the same seed's
trial in one process.

Needs root (network namespaces). On a developer's machine without root these tests skip, saying
so; in CI (.ci/run sets GAZELAB_CI=1, and runs as root) they fail instead. A namespace that cannot
be made is an error, never a skip. The module's hosts are made once (about 20 s of start-up) and
removed at its end, also when a test fails."""
import json
import os
import sqlite3
import subprocess
import sys
import time

import pytest

from tests.deploy import netns
from tests.helpers import GAZELAB, REPO, comparable, stored_trials, without_trial_id

pytestmark = pytest.mark.slow

HOSTS = ("a", "b", "c")
LOCAL = "tcp/127.0.0.1:7447"                 # every host's router for its own processes: loopback only
LINK_PORT = 7448                             # and for the other hosts' routers: TLS on the host's address
LEASE_MS = 2000                              # the routers' links: a host silent this long is dropped
PROBE = [sys.executable, str(REPO / "tests" / "deploy" / "hosts_probe.py")]
ROLES = ("sim", "perception", "memory", "arm-left", "arm-right", "gaze")
# each disturbed sweep: 8 trials of 120 simulated s (4 seeds x rug and round robin), 3 at once, a
# few wall seconds each on a loaded machine; the cut comes once the first is stored
TRIALS, DURATION_S = 8, 120


def tls(addr):
    return f"tls/{addr}:{LINK_PORT}"


class Mesh:
    def __init__(self, hosts: netns.Hosts, d):
        self.h, self.d = hosts, d
        self.secrets = d / "secrets"
        self.certs = d / "certs"
        self.routers, self.workers = {}, {}

    def router_cmd(self, name):
        """The router of host `name`, as docs/deploy.md's way 2 gives it: loopback for its own
        processes; a's also TLS on its address for the other hosts' routers, which link to it."""
        cmd = [*GAZELAB, "router", "--listen", LOCAL, "--tls", self.certs / name, "--secrets", self.secrets,
               "--lease-ms", LEASE_MS]
        if name == HOSTS[0]:
            return cmd + ["--listen", tls(self.h.addr[name])]
        return cmd + ["--connect", tls(self.h.addr[HOSTS[0]])]

    def start(self):
        p = subprocess.run([*GAZELAB, "certs", "--out", self.certs,
                            *[x for n in HOSTS for x in ("--host", f"{n}={self.h.addr[n]}")]],
                           capture_output=True, text=True, timeout=120)
        assert p.returncode == 0, p.stderr
        from orchestrator.run.security import make_secrets
        make_secrets(self.secrets)
        for n in HOSTS:
            self.routers[n] = self.h.run(n, self.router_cmd(n), name=f"router-{n}")
        for n in HOSTS:
            for role in ROLES:
                self.workers[f"{n}-{role}"] = self.h.run(
                    n, [*GAZELAB, "serve", role, "--connect", LOCAL, "--secrets", self.secrets, "--id", f"{n}-{role}"],
                    name=f"{n}-{role}", merged=True)
        self.wait_workers(set(self.workers), timeout=150)
        return self

    def dump(self, path, since: float = 0.0):
        """Every process's output since `since` (time.monotonic), merged by time, for a failure's reader."""
        lines = sorted((t, p.name, line) for p in self.h.procs for t, line in p.lines if t >= since)
        path.write_text("".join(f"{t:.2f} {name}: {line}\n" for t, name, line in lines))

    def probe(self, host, *args, timeout=60):
        p = self.h.exec(host, [*PROBE, *map(str, args)], timeout=timeout)
        assert p.returncode == 0, p.stderr[-3000:]
        return json.loads(p.stdout.strip().splitlines()[-1])

    def seen_workers(self) -> set[str]:
        """The worker ids whose tokens the orchestrator's login sees on a's router."""
        return {k.rsplit("/", 1)[1] for k in self.probe("a", "workers", LOCAL, self.secrets, "orchestrator")}

    def wait_workers(self, want: set[str], timeout: float):
        deadline = time.monotonic() + timeout
        while True:
            try:
                seen = self.seen_workers()
            except AssertionError:          # a's router not up yet
                seen = set()
            if want <= seen:
                return
            dead = {p.name: p.text()[-600:] for p in [*self.routers.values(), *self.workers.values()]
                    if p.popen.poll() is not None and p.host in self.h.ns and p.host in {w[0] for w in want}}
            assert not dead, dead
            assert time.monotonic() < deadline, f"a's router sees {sorted(seen)}, not {sorted(want - seen)}"
            time.sleep(1.0)

    def sweep(self, db, name, trials, duration):
        toml = self.d / f"{name}.toml"
        toml.write_text(f'name = "{name}"\nstrategies = ["rug", "roundrobin"]\ntrials = {trials}\n'
                        f'duration_s = {duration}\n')
        return self.h.run("a", [*GAZELAB, "sweep", toml, "--transport", "zenoh", "--router", LOCAL,
                                "--secrets", self.secrets, "--quiet", "--db", db], name=f"sweep-{name}",
                          stdout=subprocess.PIPE)


@pytest.fixture(scope="module")
def mesh(tmp_path_factory):
    why = netns.why_not()
    if why:
        if os.environ.get("GAZELAB_CI"):
            pytest.fail(f"CI must run the namespace tests: {why}")
        pytest.skip(why)
    hosts = netns.Hosts(HOSTS)
    try:
        hosts.up()                    # a namespace that cannot be made fails here, loudly
        yield Mesh(hosts, tmp_path_factory.mktemp("hosts")).start()
    finally:
        hosts.close()
        left = [n for n in netns.ip("netns", "list").stdout.split() if n.startswith(hosts.tag)]
        assert not left, f"namespaces left behind: {left}"




def wait_stored(db, n, proc, timeout=120):
    deadline = time.monotonic() + timeout
    while stored_trials(db) < n:
        assert proc.popen.poll() is None, proc.text()[-3000:]
        assert time.monotonic() < deadline, f"fewer than {n} trials stored in {timeout} s"
        time.sleep(0.1)


def check_against_undisturbed(db, sweep, n):
    """Each of the sweep's n trials stored once, completed, and equal to its seed's trial in one process."""
    from orchestrator.results.store import trial_events
    from orchestrator.run.trial import run_local
    from protocol.config import TrialConfig

    con = sqlite3.connect(db)
    try:
        rows = con.execute("SELECT trial_id, config, config_hash, status, summary FROM trials WHERE sweep=?",
                           (sweep,)).fetchall()
        assert len(rows) == n and len({r[2] for r in rows}) == n, [r[2] for r in rows]
        assert {r[3] for r in rows} == {"completed"}
        assert not con.execute("SELECT count(*) FROM duplicate_trials").fetchone()[0] \
            if con.execute("SELECT name FROM sqlite_master WHERE name='duplicate_trials'").fetchone() else True
        for tid, cfg, _, _, summary in rows:
            ref = run_local(TrialConfig.from_dict(json.loads(cfg)))
            got_s, got_e = comparable(json.loads(summary), trial_events(con, tid))
            ref_s, ref_e = comparable(ref.summary, ref.events)
            assert got_s == ref_s, (tid, json.loads(cfg)["seed"])
            assert without_trial_id(got_e) == without_trial_id(ref_e), (tid, json.loads(cfg)["seed"])
        return {r[0]: r[2] for r in rows}
    finally:
        con.close()


def attempts(db, sweep):
    con = sqlite3.connect(db)
    try:
        return [(tid, h, json.loads(w), reason, outcome, created) for tid, h, w, reason, outcome, created in con.execute(
            "SELECT trial_id, config_hash, workers, reason, outcome, created FROM attempts WHERE sweep=? "
            "ORDER BY rowid", (sweep,))]
    finally:
        con.close()


def hosts_of(workers: dict) -> set[str]:
    return {w.split("/", 1)[1].split("-", 1)[0] for w in workers.values()}


def _ended(mesh, sweep, db, name: str, n: int, tmp_path, t0: float):
    """After a disturbed sweep: its processes' log dumped, every trial once and equal to the
    undisturbed run's, and its attempts -> (stderr, attempts, the attempts lost and retried)."""
    err = sweep.text()
    mesh.dump(tmp_path / "processes.log", t0)
    check_against_undisturbed(db, name, n)
    att = attempts(db, name)
    return err, att, [a for a in att if a[4] == "retried"]


# -- the mesh: logins, rules, TLS ---------------------------------------------------------------

def test_linked_routers_check_logins_and_rules_across_hosts_over_tls_only(mesh):
    secrets, certs, addr = mesh.secrets, mesh.certs, mesh.h.addr
    # every host's workers reach the orchestrator's router: 18 tokens, 6 from each host (before
    # the other tests of this module change the hosts)
    assert {w.split("-", 1)[0] for w in mesh.seen_workers()} == set(HOSTS)
    # the rules hold across the link, each at the router its sender logged in to: c's sim may
    # publish a summary that a's orchestrator hears; c's perception may not (dropped at c)
    def heard_across(key, listener, speaker, allowed, denied):
        """What `listener` (host, login) hears on `key` when `allowed` and `denied` (logins on
        host `speaker`) each say it: the senders' logins, one per sample."""
        listen = mesh.h.run(listener[0], [*PROBE, "listen", LOCAL, secrets, listener[1], key, 7], stdout=subprocess.PIPE)
        time.sleep(2.5)
        assert mesh.probe(speaker, "say", LOCAL, secrets, allowed, key) == "said"
        assert mesh.probe(speaker, "say", LOCAL, secrets, denied, key) == "said"
        listen.wait(timeout=60)
        return json.loads(listen.popen.stdout.read())

    heard = heard_across("gazelab/tmesh/sim/summary", ("a", "orchestrator"), "c", "sim", "perception")
    assert sorted(set(h.rsplit("-", 1)[0] for h in heard)) == ["sim"] and len(heard) == 10, heard
    # and the other way: a's orchestrator starts trials on b (@control reaches b's sim)
    heard = heard_across("gazelab/tmesh/@control", ("b", "sim"), "a", "orchestrator", "gaze")
    assert sorted(set(h.rsplit("-", 1)[0] for h in heard)) == ["orchestrator"] and len(heard) == 10, heard
    # what another host reaches of a: a plain TCP client is refused on the TLS port, and nothing
    # answers on the local port (loopback only), even with a valid login
    assert mesh.probe("b", "join", f"tcp/{addr['a']}:{LINK_PORT}", secrets, "orchestrator") == "refused"
    assert mesh.probe("b", "join", f"tcp/{addr['a']}:7447", secrets, "orchestrator") == "refused"
    # over TLS: a client without a certificate of the authority is refused (mutual TLS), and one
    # with the certificate but without a login too (the login still applies on top of TLS)
    other = mesh.d / "other-ca"
    p = subprocess.run([*GAZELAB, "certs", "--out", other, "--host", f"b={addr['b']}"], capture_output=True,
                       text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert mesh.probe("b", "join", tls(addr["a"]), secrets, "orchestrator", "--tls", other / "b") == "refused"
    assert mesh.probe("b", "join", tls(addr["a"]), "--tls", certs / "b") == "refused"
    # the router login with the router certificate is a router link: it hears every host's
    # traffic; the same login without being shown by that certificate is nobody: deny by default.
    # (here a TLS client with b's certificate; over plain TCP it could not connect at all)
    assert mesh.probe("b", "join", tls(addr["a"]), secrets, "router", "--tls", certs / "b") == "joined"
    assert mesh.probe("a", "join", LOCAL, secrets, "router") == "joined"
    key = "gazelab/tmesh2/sim/summary"
    as_router = mesh.h.run("b", [*PROBE, "listen", tls(addr["a"]), secrets, "router", key, 7, "--tls", certs / "b"],
                           stdout=subprocess.PIPE)
    plain_router = mesh.h.run("a", [*PROBE, "listen", LOCAL, secrets, "router", key, 7], stdout=subprocess.PIPE)
    time.sleep(3.0)
    assert mesh.probe("c", "say", LOCAL, secrets, "sim", key) == "said"
    as_router.wait(timeout=60)
    plain_router.wait(timeout=60)
    assert len(json.loads(as_router.popen.stdout.read())) == 10
    assert json.loads(plain_router.popen.stdout.read()) == []


# -- partition, and a host lost ------------------------------------------------------------------

def test_a_host_cut_off_mid_sweep_longer_than_the_lease_then_restored(mesh, tmp_path):
    db = tmp_path / "cut.db"
    n = TRIALS
    t0 = time.monotonic()
    sweep = mesh.sweep(db, "cut", trials=n // 2, duration=DURATION_S)
    try:
        wait_stored(db, 1, sweep)
        t_cut = time.monotonic()
        mesh.h.cut("b")
        time.sleep(LEASE_MS / 1000 * 2.5)             # 5 s: well past the 2 s lease
        mesh.h.restore("b")
        t_back = time.monotonic()
        assert sweep.wait(timeout=240) == 0, sweep.text()[-3000:]
    finally:
        if sweep.popen.poll() is None:
            sweep.popen.kill()
    out = sweep.popen.stdout.read()
    err, att, lost = _ended(mesh, sweep, db, "cut", n, tmp_path, t0)
    assert lost, f"no attempt was lost to the cut:\n{err}"
    assert all("b" in hosts_of(a[2]) for a in lost), lost      # only trials with a worker on b were lost
    assert all("lost the" in a[3] and "liveliness token" in a[3] for a in lost), lost
    # the progress says what happened: b's workers gone, trials run again, b's workers back
    gone = [(t, line) for t, line in sweep.lines if "worker(s) gone" in line]
    back = [(t, line) for t, line in sweep.lines if "back in the pool" in line]
    again = [line for _, line in sweep.lines if "run again on other workers" in line]
    assert gone and all("b-" in line and "a-" not in line and "c-" not in line for _, line in gone), err
    assert len(again) == len(lost), err
    mesh.wait_workers(set(mesh.workers), timeout=60)          # b's workers are in the pool again
    recovered = back[0][0] - t_back if back else None
    print(f"\npartition: {n} trials, {len(lost)} attempt(s) lost and rerun, 0 lost, 0 duplicated; "
          f"b's workers gone {gone[0][0] - t_cut:.1f} s after the cut, "
          + (f"back {recovered:.1f} s after the restore" if back else "back after the sweep ended")
          + f"; sweep {out.strip().splitlines()[0] if out.strip() else ''}")


def test_a_host_lost_for_good_mid_sweep(mesh, tmp_path):
    db = tmp_path / "lost.db"
    n = TRIALS
    t0 = time.monotonic()
    mesh.wait_workers(set(mesh.workers), timeout=60)
    sweep = mesh.sweep(db, "lost", trials=n // 2, duration=DURATION_S)
    try:
        wait_stored(db, 1, sweep)
        t_loss = time.monotonic()
        mesh.h.remove("c")
        assert sweep.wait(timeout=240) == 0, sweep.text()[-3000:]
    finally:
        if sweep.popen.poll() is None:
            sweep.popen.kill()
    err, att, lost = _ended(mesh, sweep, db, "lost", n, tmp_path, t0)
    assert lost, f"no attempt was lost with c:\n{err}"
    assert all("c" in hosts_of(a[2]) for a in lost), lost
    # every lost trial was stored from an attempt on the hosts that are left
    final = {a[1]: a for a in att if a[4] == "stored"}
    assert all("c" not in hosts_of(final[a[1]][2]) for a in lost)
    gone = [(t, line) for t, line in sweep.lines if "worker(s) gone" in line]
    assert gone and all("c-" in line for _, line in gone), err
    assert not [line for _, line in sweep.lines if "back in the pool" in line], err
    print(f"\nloss: {n} trials, {len(lost)} attempt(s) lost and rerun on a and b, 0 lost, 0 duplicated; "
          f"c's workers gone {gone[0][0] - t_loss:.1f} s after its removal")
