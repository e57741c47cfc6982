"""A Zenoh router and one worker per role as local OS processes (the embedded default).

The processes of one cluster share one CPU (`cpu`, default: the last this process may use).
A trial is a single chain of messages, one service working at a time; on one core each hop
is a switch between runnable processes, while spread over cores it wakes a sleeping core,
which on this kind of virtual machine costs more than the message (docs/results.md).
Clusters run side by side should each be given a core of their own (`cpu=`); `cpu=None`
leaves placement to the kernel.

The router asks for logins with secrets made for this cluster alone (a 0700 folder removed at
the end; docs/security.md); `session_config()` is the orchestrator's login. The children exit
when this process ends, however it ends: `__exit__` terminates them, and each one also exits
once this process is no longer its parent (SIGKILL).

`supervise` keeps a pool whole under a running sweep: a worker that exits is started again, and
so is the router, on the same endpoint with the same secrets (the workers and the orchestrator's
session reconnect to it by themselves; the sweep waits meanwhile: orchestrator/run/pool.py)."""
from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from orchestrator.run.security import client_auth, make_secrets
from orchestrator.run.services import ROLES
from protocol.errors import GazelabError
from services.runtime.bus import zenoh_config


class ClusterError(GazelabError, RuntimeError):
    """The local pool cannot be started or kept up (its router or a worker keeps exiting)."""


ROUTER_RESTART_PAUSE_S = 1.0      # a router that exited is started again no sooner than this after its last start


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


SECRETS_PREFIX = "gazelab-secrets-"


def _remove_stale_secrets():
    """Remove the per-run secrets of clusters whose orchestrator died without cleaning up (SIGKILL)."""
    for d in Path(tempfile.gettempdir()).glob(f"{SECRETS_PREFIX}*-*"):
        try:
            pid = int(d.name[len(SECRETS_PREFIX):].split("-")[0])
            if d.stat().st_uid != os.getuid():
                continue
            os.kill(pid, 0)
        except ProcessLookupError:
            shutil.rmtree(d, ignore_errors=True)
        except (ValueError, OSError):
            continue


def _cmd(*args) -> list[str]:
    return [sys.executable, "-m", "orchestrator.cli", *args]


@dataclass
class LocalCluster:
    """Start with `with LocalCluster() as c:`; c.endpoint, c.workers (role -> (login, id): each
    worker logs in as its role), c.procs."""
    lease_ms: int = 3000
    cpu: int | None | str = "auto"
    tied: bool = True                   # the children exit when this process dies
    secure: bool = True                 # per-run secrets; the router checks every login and message
    secrets: str = ""
    sets: int = 1                       # full sets of workers (one per role each): a pool for `sets` trials at once
    endpoint: str = ""
    procs: dict[str, subprocess.Popen] = field(default_factory=dict)
    workers: dict[str, tuple[str, str]] = field(default_factory=dict)      # role -> (login, id) of the first set
    commands: dict[str, list[str]] = field(default_factory=dict)           # process name -> its command line

    def __enter__(self):
        try:
            return self._start()
        except BaseException:         # a signal or a failed start: end what was started
            self.__exit__()
            raise

    def session_config(self, lease_ms: int | None = None):
        """The Zenoh config of this cluster's orchestrator: a client logged in as `orchestrator`."""
        if not self.secure:
            return zenoh_config(connect=self.endpoint, lease_ms=lease_ms)
        return zenoh_config(connect=self.endpoint, lease_ms=lease_ms, mode="client",
                            auth=client_auth(self.secrets, "orchestrator"))

    def _start(self):
        port = free_port()
        self.endpoint = f"tcp/127.0.0.1:{port}"
        # one compute thread per worker: idle BLAS/OpenMP threads of seven processes on two cores
        # otherwise spin against the one process that is working
        env = dict(os.environ, PYTHONWARNINGS="ignore", OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1",
                   MKL_NUM_THREADS="1")
        if self.cpu == "auto":
            self.cpu = max(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None
        common = () if self.cpu is None else ("--cpu", str(int(self.cpu)))   # each child pins itself at start
        # every child exits when this process is no longer its parent (this one was SIGKILLed)
        if self.tied:
            common = (*common, "--parent", str(os.getpid()))
        if self.secure:
            _remove_stale_secrets()
            self.secrets = str(make_secrets(tempfile.mkdtemp(prefix=f"{SECRETS_PREFIX}{os.getpid()}-")))   # 0700, this run only
            common = (*common, "--secrets", self.secrets)
        else:
            common = (*common, "--insecure")
        self._env = env
        self._restarts: dict[str, int] = {}
        self._started: dict[str, float] = {}
        self.commands["router"] = _cmd("router", "--listen", self.endpoint, *common)
        self.start("router")
        tag = f"{os.getpid()}-{port}"
        for i in range(self.sets):
            for role in ROLES:
                name = role if i == 0 else f"{role}-{i}"          # the first set keeps the roles' names
                wid = f"{name}-{tag}"
                if i == 0:
                    self.workers[role] = (role, wid)
                self.commands[name] = _cmd("serve", role, "--connect", self.endpoint, "--id", wid,
                                           "--lease-ms", str(self.lease_ms), *common)
                self.start(name)
        self._wait_router()
        return self

    def _wait_router(self, timeout_s: float = 120.0):
        """Until the router accepts connections (its start-up takes seconds on a loaded machine)."""
        port = int(self.endpoint.rsplit(":", 1)[1])
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1.0).close()
                return
            except OSError:
                if self.procs["router"].poll() is not None:
                    raise ClusterError(f"the local pool's router exited at start-up: "
                                       f"{self.stderr_tail('router') or 'no output'}")
                if time.monotonic() > deadline:
                    raise ClusterError(f"the local pool's router did not listen on {self.endpoint} within {timeout_s:.0f} s")
                time.sleep(0.1)

    def start(self, name: str):
        """(Re)start process `name` (the router, or a worker) with its command line (a restarted
        worker rejoins the pool; a restarted router listens on the same endpoint)."""
        old = self.procs.get(name)
        if old is not None and old.stderr is not None:
            old.stderr.close()
        self.procs[name] = subprocess.Popen(self.commands[name], env=self._env, stdout=subprocess.DEVNULL,
                                            stderr=subprocess.PIPE)
        self._started[name] = time.monotonic()

    def supervise(self, most: int = 3, router_most: int = 10) -> list[str]:
        """Restart the router and the workers that exited (a local pool keeps its size); what was
        done, as lines. Raises ClusterError if a worker exited more than `most` times, or the router
        more than `router_most` (a router that cannot listen again: its port taken meanwhile)."""
        said = []
        for name in self.dead():
            limit = router_most if name == "router" else most
            if name == "router" and time.monotonic() - self._started.get(name, 0.0) < ROUTER_RESTART_PAUSE_S:
                continue                  # it may be failing to bind the port a moment after the last: wait a little
            tail = self.stderr_tail(name)
            self._restarts[name] = self._restarts.get(name, 0) + 1
            if self._restarts[name] > limit:
                raise ClusterError(f"the local pool's {'router' if name == 'router' else f'worker {name}'} exited "
                                   f"{limit + 1} times ({tail or 'no output'})")
            said.append(f"local pool: {'its router' if name == 'router' else f'worker {name}'} exited "
                        f"({tail or 'no output'}); restarted"
                        + (f" on {self.endpoint}; the sweep waits for it and its workers" if name == "router" else ""))
            self.start(name)
        return said

    def dead(self) -> list[str]:
        return [name for name, p in self.procs.items() if p.poll() is not None]

    def stderr_tail(self, name: str, n: int = 3) -> str:
        p = self.procs[name]
        if p.poll() is None or p.stderr is None:
            return ""
        lines = p.stderr.read().decode(errors="replace").strip().splitlines()
        return " | ".join(lines[-n:])

    def __exit__(self, *exc):
        for name, p in self.procs.items():
            if name != "router" and p.poll() is None:
                p.terminate()
        deadline = time.monotonic() + 5
        for name, p in self.procs.items():
            if name == "router":
                continue
            try:
                p.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
        r = self.procs.get("router")
        if r is not None and r.poll() is None:
            r.terminate()
            try:
                r.wait(timeout=3)
            except subprocess.TimeoutExpired:
                r.kill()
        for p in self.procs.values():
            if p.stderr:
                p.stderr.close()
        if self.secrets:
            shutil.rmtree(self.secrets, ignore_errors=True)
        return False


class WorkerProcesses:
    """A router with logins and named workers, each a `gazelab` process of its own that its owner
    may kill, freeze (SIGSTOP) or start again under the same name: the pool's fault tests
    (tests/orchestrator/test_pool.py) and benchmarks/chaos.py. Unlike `LocalCluster`, nothing
    restarts a process by itself. `capture`: each worker's stdout lines are read into `lines`."""

    def __init__(self, folder: Path, lease_ms: int = 1000, capture: bool = False, command=None, env=None):
        self.secrets = str(make_secrets(Path(folder) / "secrets"))
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.lease_ms, self.capture = lease_ms, capture
        self.command = list(command) if command else _cmd()
        self.env = env
        self.procs: dict[str, subprocess.Popen] = {}
        self.kinds: dict[str, str] = {}
        self.lines: dict[str, list[str]] = {}
        self.router = None
        self.start_router()

    def _popen(self, *args, stdout=subprocess.DEVNULL) -> subprocess.Popen:
        return subprocess.Popen([*self.command, *args], env=self.env, text=True, stdout=stdout,
                                stderr=subprocess.DEVNULL)

    def start_router(self):
        self.router = self._popen("router", "--listen", self.endpoint, "--secrets", self.secrets)

    def start(self, name: str, kind: str) -> subprocess.Popen:
        """Worker `name` of `kind` (a role's login), started (again)."""
        p = self._popen("serve", kind, "--connect", self.endpoint, "--secrets", self.secrets, "--id", name,
                        "--lease-ms", str(self.lease_ms), stdout=subprocess.PIPE if self.capture else subprocess.DEVNULL)
        self.kinds[name], self.procs[name] = kind, p
        if self.capture:
            import threading
            lines = self.lines.setdefault(name, [])
            threading.Thread(target=lambda: [lines.append(ln) for ln in p.stdout], daemon=True).start()
        return p

    def start_sets(self, n: int, needed: dict[str, int]):
        """`n` full sets of workers, `needed[kind]` of each kind a set, named KIND-SET-J."""
        for i in range(n):
            for kind, k in needed.items():
                for j in range(k):
                    self.start(f"{kind}-{i}-{j}", kind)

    def close(self):
        end_processes([*self.procs.values(), self.router])


def end_processes(procs, grace_s: float = 10.0):
    """SIGTERM each process still running (SIGCONT first: a frozen one must run to take it), then
    wait for each, SIGKILL after `grace_s`."""
    procs = [p for p in procs if p is not None]
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGCONT)
            p.terminate()
    for p in procs:
        try:
            p.wait(timeout=grace_s)
        except subprocess.TimeoutExpired:
            p.kill()
