"""The conformance suite's runs (`gazelab conformance`, docs/robot-driver.md): the scripted
player (player.py) against a driver, and its recording judged (checks.py).

`run_local` plays against a driver built in this process on a LocalBus; `run_zenoh` starts a
router and a driver process (`gazelab serve sim`, or any command that joins the router) and
plays over Zenoh. Each returns the list of `Check`s; nothing here prints.
"""
from __future__ import annotations

import os
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import replace

from orchestrator.conformance.checks import TIMEOUT_SLACK_S, Check, judge, timeout_checks
from orchestrator.conformance.player import Player
from orchestrator.run.cluster import free_port
from orchestrator.run.security import client_auth, make_secrets
from orchestrator.run.tap import Tap, tap_session_config
from orchestrator.run.services import build
from protocol import keys
from protocol.codec import DecodeError, decode, encode, validate
from protocol.config import TrialConfig
from protocol.messages import InvalidMessage, make
from robots.description import robot_named
from services.runtime.bus import LocalBus, ZenohBus, zenoh_config


# -- running it ----------------------------------------------------------------------------

TIMEOUT_PHASE = "timeout"
MUTE_FROM = 2


def phases(config: TrialConfig) -> list[tuple[str, TrialConfig]]:
    """The trials the suite plays: the default arm timing (results with the next frame), the
    other (an arm event at each action's end), which a driver must both serve, and a trial whose
    answers stop at event MUTE_FROM, which the driver must fail within its response timeout."""
    return [(m, replace(config, arm_decisions=m)) for m in ("after_fixation", "on_action_end")] + [
        (TIMEOUT_PHASE, replace(config, response_timeout_s=min(config.response_timeout_s, 2.0)))]


def _judge(label: str, player: Player, cfg: TrialConfig) -> list[Check]:
    checks = timeout_checks(player) if label == TIMEOUT_PHASE else judge(player, _clock(cfg))
    return [replace(c, name=f"[{label}] {c.name}") for c in checks]


def _clock(config) -> str:
    return config.clock


def run_local(config: TrialConfig, make_driver=None) -> list[Check]:
    """Play against a driver built in this process: `make_driver(trial, config, bus, robot)`, by
    default the registered one that `config.driver` names (orchestrator/run/services.py)."""
    out = []
    for i, (label, cfg) in enumerate(phases(config)):
        bus, trial, robot = LocalBus(), f"conformance-{i}", robot_named(config.robot)
        player = Player(bus, trial, cfg, robot, mute_from=MUTE_FROM if label == TIMEOUT_PHASE else None)
        svc = make_driver(trial, cfg, bus, robot) if make_driver else build("sim", trial, cfg, bus, robot)
        svc.attach()
        bus.publish(keys.control(trial), encode(make("control", command="start")))
        bus.drain(stop=lambda: player.finished)
        # nothing queued and no end yet: the driver waits (for an answer, or for the wall clock);
        # wake it when it asks, as a worker's loop does (Service.tick: its timeout, its clock)
        deadline = time.monotonic() + cfg.response_timeout_s + TIMEOUT_SLACK_S + (
            cfg.duration_s if _clock(cfg) == "wall" else 0.0)
        while not player.finished and time.monotonic() < deadline:
            wake = svc.tick()
            bus.drain(stop=lambda: player.finished)
            time.sleep(0.02 if wake is None else min(0.05, max(0.0, wake - time.perf_counter())))
        bus.drain()                     # what the driver sent with its end (nothing should follow)
        svc.detach()
        out += _judge(label, player, cfg)
    return out


class _Routed:
    """One bus over several Zenoh logins: each key is published or read with the login the
    router's access rules allow for it (docs/security.md); one inbox for all."""

    def __init__(self, buses: dict):
        self.buses = buses
        first = next(iter(buses.values()))
        for b in buses.values():
            b.inbox = first.inbox
        self.pump = first.pump

    @staticmethod
    def _user(key: str, publish: bool) -> str:
        if publish:         # each arm has its own login (docs/security.md)
            for arm in ("left", "right"):
                if f"/arm/{arm}/" in key:
                    return f"arm-{arm}"
            return "gaze" if "/gaze/" in key else "orchestrator"
        return "perception" if "/sim/event/" in key else "orchestrator"

    def subscribe(self, key, cb):
        return self.buses[self._user(key, False)].subscribe(key, cb)

    def unsubscribe(self, handle):
        for b in self.buses.values():
            b.unsubscribe(handle)

    def publish(self, key, payload):
        self.buses[self._user(key, True)].publish(key, payload)


def run_zenoh(config: TrialConfig, command: str | None = None, timeout_s: float = 60.0,
              tap: str | None = None) -> list[Check]:
    """Start a router and a driver process, then play over Zenoh. `command` is a driver that
    joins the router ({router} and {secrets} in it are filled in, and the environment holds
    GAZELAB_ROUTER and GAZELAB_SECRETS); by default `gazelab serve sim`, which builds the driver
    that config.driver names. With `tap` a FILE, every message on the router is recorded there
    as `gazelab tap` does (orchestrator/run/tap.py), the deliberately bad ones included."""
    import zenoh

    secrets = str(make_secrets(tempfile.mkdtemp(prefix="gazelab-conformance-")))
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    me = [sys.executable, "-m", "orchestrator.cli"]
    env = dict(os.environ, GAZELAB_ROUTER=endpoint, GAZELAB_SECRETS=secrets, PYTHONWARNINGS="ignore")
    procs = [subprocess.Popen([*me, "router", "--listen", endpoint, "--secrets", secrets, "--parent", str(os.getpid())],
                              env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)]
    cmd = (shlex.split(command.format(router=endpoint, secrets=secrets)) if command else
           [*me, "serve", "sim", "--connect", endpoint, "--secrets", secrets, "--parent", str(os.getpid())])
    sessions, tapped = [], None
    try:
        procs.append(subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE))
        if tap is not None:
            tap_session = zenoh.open(tap_session_config(endpoint, secrets))
            tapped = Tap(tap_session, tap).__enter__()
        buses = {}
        for user in ("orchestrator", "perception", "arm-left", "arm-right", "gaze"):
            s = zenoh.open(zenoh_config(connect=endpoint, mode="client", auth=client_auth(secrets, user)))
            sessions.append(s)
            buses[user] = ZenohBus(s)
        session, bus = sessions[0], _Routed(buses)
        wid = _wait_for_sim_worker(session, procs[-1], timeout_s)
        out = [_bad_assignment(bus, buses["orchestrator"], wid, config, timeout_s)]
        for i, (label, cfg) in enumerate(phases(config)):
            trial = f"conformance-{os.getpid()}-{i}"
            token = session.liveliness().declare_token(keys.orchestrator_token(trial))
            player = Player(bus, trial, cfg, robot_named(config.robot),
                            mute_from=MUTE_FROM if label == TIMEOUT_PHASE else None)
            ready = []
            h = buses["orchestrator"].subscribe(keys.ready_all(trial), lambda k, p: ready.append(p))
            bus.publish(keys.worker_assign("sim", wid), encode(make("assign", trial=trial, role="sim", config=cfg.to_dict())))
            deadline = time.monotonic() + timeout_s
            while not ready and not player.finished and time.monotonic() < deadline:
                bus.pump(0.05)
            if ready and not player.finished:
                bus.publish(keys.control(trial), encode(make("control", command="start")))
            quiet = time.monotonic()
            limit = max(timeout_s, cfg.response_timeout_s + TIMEOUT_SLACK_S) + (
                cfg.duration_s if _clock(cfg) == "wall" else 0)
            while not player.finished and time.monotonic() - quiet < limit:
                if bus.pump(0.05):
                    quiet = time.monotonic()
            while bus.pump(0.2):            # what came with the end
                pass
            out.append(Check(f"[{label}] the driver takes the assignment and says it is ready", bool(ready),
                             "" if ready else f"no ready on {keys.ready(trial, 'sim')} within {timeout_s:.0f} s"))
            out += _judge(label, player, cfg)
            bus.publish(keys.worker_assign("sim", wid), encode(make("release", trial=trial)))
            buses["orchestrator"].unsubscribe(h)
            player.detach()
            token.undeclare()
        return out
    finally:
        if tapped is not None:
            time.sleep(0.3)                 # the release and the tokens' going reach the tap
            tapped.__exit__()
            tap_session.close()
        for s in sessions:
            s.close()
        for p in reversed(procs):
            if p.poll() is None:
                p.terminate()
                try:
                    p.wait(timeout=5)
                except subprocess.TimeoutExpired:
                    p.kill()
            if p.stderr:
                p.stderr.close()
        shutil.rmtree(secrets, ignore_errors=True)


def _bad_assignment(bus, orch, wid: str, config: TrialConfig, timeout_s: float) -> Check:
    """An assignment whose config is out of range (PROTOCOL.md, assign): the worker must refuse
    it with the reason, as a fatal error on that trial's @errors, and stay up (the trials after
    it show that it did)."""
    name = "a bad assignment is refused with the reason on the trial's @errors"
    trial = f"conformance-{os.getpid()}-bad-assignment"
    got: list = []
    h = orch.subscribe(keys.errors(trial, "sim"), lambda k, p: got.append(p))
    bus.publish(keys.worker_assign("sim", wid), encode(make(
        "assign", trial=trial, role="sim", config={**config.to_dict(), "threshold_cm": -1.0})))
    deadline = time.monotonic() + min(timeout_s, 10.0)
    while not got and time.monotonic() < deadline:
        bus.pump(0.05)
    orch.unsubscribe(h)
    if not got:
        return Check(name, False, f"no error on {keys.errors(trial, 'sim')} within {min(timeout_s, 10.0):.0f} s of an "
                                  "assignment with threshold_cm = -1")
    try:
        e = validate(decode(got[0]), "error")
    except (DecodeError, InvalidMessage) as err:
        return Check(name, False, f"the refusal is not a valid error message: {err}")
    return Check(name, bool(e["fatal"]), e["error"] if e["fatal"] else "the refusal is not marked fatal")


def _wait_for_sim_worker(session, proc, timeout_s: float) -> str:
    deadline = time.monotonic() + timeout_s
    while True:
        if proc.poll() is None:
            for r in session.liveliness().get(keys.workers("sim"), timeout=1.0):
                if r.ok is not None:
                    return keys.parse_worker_token(str(r.ok.key_expr))[1]
        if proc.poll() is not None:
            err = proc.stderr.read().decode(errors="replace").strip().splitlines() if proc.stderr else []
            raise RuntimeError(f"the driver process exited (status {proc.returncode}) before it joined: "
                               f"{' | '.join(err[-3:]) or 'no output'}")
        if time.monotonic() > deadline:
            raise RuntimeError(f"no sim worker joined the router within {timeout_s:.0f} s "
                               f"(a driver declares gazelab/@workers/sim/<id>; PROTOCOL.md)")
        time.sleep(0.2)
