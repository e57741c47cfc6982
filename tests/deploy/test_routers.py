"""Routers linked to each other (docs/deploy.md, "Several hosts", way 2): `gazelab router
--connect` links a second router to the first; workers that join only the second serve a sweep
whose orchestrator joins only the first. Here without logins (--insecure), on one host; with logins,
the link must be TLS (the rules know a linked router by its certificate), which
tests/deploy/test_hosts.py runs across network namespaces."""
import json
import sqlite3
import subprocess
import time

import pytest

from orchestrator.run.cluster import end_processes, free_port
from tests.helpers import GAZELAB



def test_router_connect_with_logins_needs_tls_and_says_how():
    """With logins, routers link over TLS only (the rules know a linked router by its certificate:
    tests/deploy/test_hosts.py); a plain link, or one without certificates, is refused in one line."""
    for args in (["--connect", "tcp/127.0.0.1:1"], ["--connect", "tls/127.0.0.1:1"],
                 ["--listen", "tls/127.0.0.1:7999"]):
        p = subprocess.run([*GAZELAB, "router", *args], capture_output=True, text=True, timeout=60)
        assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1, p.stderr
        assert "--tls" in p.stderr, p.stderr
    p = subprocess.run([*GAZELAB, "router", "--connect", "tcp/127.0.0.1:1"], capture_output=True, text=True, timeout=60)
    assert "tls/HOST:PORT" in p.stderr and "--insecure" in p.stderr and "docs/deploy.md" in p.stderr, p.stderr


@pytest.mark.slow
def test_a_sweep_on_one_router_runs_on_the_workers_of_a_linked_router(tmp_path):
    from orchestrator.run.trial import run_local
    from protocol.config import TrialConfig

    a, b = f"tcp/127.0.0.1:{free_port()}", f"tcp/127.0.0.1:{free_port()}"
    procs = []
    try:
        procs.append(subprocess.Popen([*GAZELAB, "router", "--listen", a, "--insecure"], stderr=subprocess.PIPE))
        procs.append(subprocess.Popen([*GAZELAB, "router", "--listen", b, "--connect", a, "--insecure"],
                                      stderr=subprocess.PIPE))
        for kind in ("sim", "perception", "memory", "arm-left", "arm-right", "gaze"):     # every worker on router B only
            procs.append(subprocess.Popen([*GAZELAB, "serve", kind, "--connect", b, "--insecure"],
                                          stdout=subprocess.DEVNULL, stderr=subprocess.PIPE))
        time.sleep(2)
        (tmp_path / "linked.toml").write_text('name = "linked"\nstrategies = ["rug"]\ntrials = 2\nduration_s = 60\n')
        db = tmp_path / "linked.db"
        sweep = subprocess.run([*GAZELAB, "sweep", str(tmp_path / "linked.toml"), "--transport", "zenoh", "--router", a,
                                "--insecure", "--quiet", "--db", str(db)], capture_output=True, text=True, timeout=300)
        assert sweep.returncode == 0, sweep.stderr[-2000:]
        assert [p.poll() for p in procs] == [None] * len(procs), "a router or worker died"
    finally:
        end_processes(procs)
    with sqlite3.connect(db) as c:
        rows = c.execute("SELECT config, status, summary FROM trials ORDER BY seed").fetchall()
    assert [(json.loads(cfg)["seed"], status) for cfg, status, _ in rows] == [(1, "completed"), (2, "completed")]
    host = run_local(TrialConfig.from_dict(json.loads(rows[0][0])))
    stored = json.loads(rows[0][2])
    assert stored["objects_placed"] == host.summary["objects_placed"] and stored["actions"] == host.summary["actions"]
