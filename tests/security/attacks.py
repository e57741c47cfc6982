"""A trial on a local cluster attacked from separate processes (tests/security/attacker.py), for
the security tests; a helper module, not a test module."""
import json
import subprocess
import sys
import time
from pathlib import Path

from tests.helpers import REPO

ATTACKER = Path(__file__).with_name("attacker.py")


def attacked_trial(config, attackers, secure: bool = True, trial_id: str = "tatk"):
    """Run `config` on a fresh LocalCluster (logins and rules unless not `secure`) while each
    attacker (login, plan) runs in a process of its own, subscribed before the trial starts.
    Returns (the trial's result, each attacker's report: {"login", "answered"})."""
    import zenoh

    from orchestrator.run.cluster import LocalCluster
    from orchestrator.run.trial import run_on_workers, wait_for_workers
    from services.runtime.bus import ZenohBus

    with LocalCluster(lease_ms=1000, secure=secure) as cluster:
        with zenoh.open(cluster.session_config(1000)) as session:
            bus = ZenohBus(session)
            wait_for_workers(bus, cluster.workers, 60, cluster)
            procs = [subprocess.Popen([sys.executable, str(ATTACKER), cluster.endpoint, trial_id,
                                       cluster.secrets or "-", login, plan], cwd=REPO,
                                      stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
                     for login, plan in attackers]
            for p in procs:             # subscribed: it will see the trial's first messages
                line = p.stdout.readline().strip()
                assert line == "ready", (line, p.stderr.read()[-2000:])
            time.sleep(0.3)             # its subscription has reached the router
            res = run_on_workers(bus, cluster.workers, config, trial_id=trial_id, trial_timeout_s=60)
            said = []
            for p in procs:
                out, err = p.communicate(timeout=60)
                assert p.returncode == 0, err[-2000:]
                said.append(json.loads(out.strip().splitlines()[-1]))
    return res, said
