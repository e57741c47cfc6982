"""Hosts that are hosts: Linux network namespaces joined by a bridge, for tests/deploy/test_hosts.py.

`Hosts(names)` makes one namespace per host, each with its own loopback and one interface
`eth0` at 10.77.0.<i> (i = 1, 2, ...), plus a namespace holding only the switch (a bridge) that
every host's veth pair is plugged into. Nothing is added to the machine's own network namespace
but the namespaces themselves, and only the addresses inside them are used. `run(host, cmd)`
starts a process inside a host; `cut(host)` and `restore(host)` take its interface down and up
(a partition); `remove(host)` kills its processes and deletes it (a host lost for good).
`close()` kills every process it started and deletes every namespace it made; it runs also when
a test fails (the fixture's finalizer). Names carry this process's pid and a random tag, so a
leftover of an earlier run (a SIGKILLed pytest) cannot clash; one whose pid is gone is removed
by the next run (`sweep_leftovers`).

Needs root (CAP_SYS_ADMIN and CAP_NET_ADMIN) and the `ip` command (iproute2).
"""
from __future__ import annotations

import os
import re
import secrets
import shutil
import signal
import subprocess
import threading
import time

PREFIX = "gzh"
SUBNET = "10.77.0"


class NetnsError(RuntimeError):
    pass


def ip(*args, check=True) -> subprocess.CompletedProcess:
    p = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=30)
    if check and p.returncode != 0:
        raise NetnsError(f"`ip {' '.join(args)}` failed ({p.returncode}): {p.stderr.strip()}")
    return p


def why_not() -> str | None:
    """Why namespaces cannot be made here (None: they can be tried)."""
    if os.geteuid() != 0:
        return "network namespaces need root (`ip netns add`); run as root (.ci/run does)"
    if shutil.which("ip") is None:
        return "no `ip` command (apt-get install iproute2)"
    return None


def sweep_leftovers():
    """Delete namespaces of earlier runs whose pytest process is gone."""
    out = ip("netns", "list", check=False).stdout
    for line in out.splitlines():
        name = line.split()[0] if line.split() else ""
        m = re.fullmatch(rf"{PREFIX}(\d+)x[0-9a-f]+-\w+", name)
        if m and not os.path.exists(f"/proc/{m.group(1)}"):
            _kill_in(name)
            ip("netns", "del", name, check=False)


def _kill_in(ns: str):
    p = subprocess.run(["ip", "netns", "pids", ns], capture_output=True, text=True, timeout=30)
    for pid in p.stdout.split():
        try:
            os.kill(int(pid), signal.SIGKILL)
        except (ProcessLookupError, ValueError):
            pass


class Proc:
    """A process in a host, its stderr read by a thread into `lines` as (monotonic time, line)."""

    def __init__(self, host: str, popen: subprocess.Popen, name: str):
        self.host, self.popen, self.name = host, popen, name
        self.lines: list[tuple[float, str]] = []
        self._t = None
        self._out = popen.stderr if popen.stderr is not None else popen.stdout
        if self._out is not None:
            self._t = threading.Thread(target=self._read, daemon=True)
            self._t.start()

    def _read(self):
        for line in self._out:
            self.lines.append((time.monotonic(), line.rstrip("\n")))

    def text(self) -> str:
        return "\n".join(line for _, line in self.lines)

    def wait(self, timeout=None):
        rc = self.popen.wait(timeout=timeout)
        if self._t is not None:
            self._t.join(timeout=5)
        return rc


class Hosts:
    def __init__(self, names=("a", "b", "c")):
        self.tag = f"{PREFIX}{os.getpid()}x{secrets.token_hex(2)}"
        self.names = list(names)
        self.ns = {n: f"{self.tag}-{n}" for n in self.names}
        self.switch = f"{self.tag}-sw"
        self.addr = {n: f"{SUBNET}.{i + 1}" for i, n in enumerate(self.names)}
        self.procs: list[Proc] = []
        self.made: list[str] = []

    # -- the network ----------------------------------------------------------------------------
    def up(self):
        sweep_leftovers()
        self._add(self.switch)
        ip("-n", self.switch, "link", "add", "br0", "type", "bridge")
        ip("-n", self.switch, "link", "set", "br0", "up")
        for i, n in enumerate(self.names):
            ns = self.ns[n]
            self._add(ns)
            ip("-n", ns, "link", "set", "lo", "up")
            ip("-n", self.switch, "link", "add", f"v{i}", "type", "veth", "peer", "name", "eth0", "netns", ns)
            ip("-n", self.switch, "link", "set", f"v{i}", "master", "br0", "up")
            ip("-n", ns, "addr", "add", f"{self.addr[n]}/24", "dev", "eth0")
            ip("-n", ns, "link", "set", "eth0", "up")
        return self

    def _add(self, ns: str):
        ip("netns", "add", ns)
        self.made.append(ns)

    def cut(self, host: str):
        """The host's one interface down: every link to the other hosts stalls."""
        ip("-n", self.ns[host], "link", "set", "eth0", "down")

    def restore(self, host: str):
        ip("-n", self.ns[host], "link", "set", "eth0", "up")

    # -- processes ------------------------------------------------------------------------------
    def run(self, host: str, cmd: list[str], name: str = "", stdout=subprocess.DEVNULL, env=None,
            merged: bool = False) -> Proc:
        """`cmd` in `host`'s namespace (`ip netns exec` execs it: the pid is the command's); its
        stderr read into Proc.lines (`merged`: its stdout and stderr, both)."""
        popen = subprocess.Popen(["ip", "netns", "exec", self.ns[host], *map(str, cmd)],
                                 stdout=subprocess.PIPE if merged else stdout,
                                 stderr=subprocess.STDOUT if merged else subprocess.PIPE, text=True, env=env,
                                 start_new_session=True)
        p = Proc(host, popen, name or str(cmd[-1]))
        self.procs.append(p)
        return p

    def exec(self, host: str, cmd: list[str], timeout: float = 120, env=None) -> subprocess.CompletedProcess:
        return subprocess.run(["ip", "netns", "exec", self.ns[host], *map(str, cmd)], capture_output=True,
                              text=True, timeout=timeout, env=env)

    def kill(self, host: str):
        """Every process of `host` SIGKILLed (those started here, and any other in its namespace)."""
        for p in self.procs:
            if p.host == host and p.popen.poll() is None:
                p.popen.kill()
        _kill_in(self.ns[host])
        for p in self.procs:
            if p.host == host:
                try:
                    p.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    pass

    def remove(self, host: str):
        """The host lost for good: its processes killed, its namespace (and its link) deleted."""
        self.kill(host)
        ip("netns", "del", self.ns[host])
        self.made.remove(self.ns[host])

    def close(self):
        for p in self.procs:
            if p.popen.poll() is None:
                p.popen.terminate()
        deadline = time.monotonic() + 10
        for p in self.procs:
            try:
                p.popen.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.popen.kill()
        for ns in list(self.made):
            _kill_in(ns)
            ip("netns", "del", ns, check=False)
            self.made.remove(ns)
