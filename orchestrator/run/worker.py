"""A long-lived worker process (`gazelab serve ROLE`): joins the router logged in as its role (each
worker instance, left arm and right arm too, has its own login: docs/security.md), declares its
liveliness token gazelab/@workers/<role>/<id>, and runs that role's service for one trial at a time
as assigned.

The orchestrator assigns it (role + trial config) on .../assign and releases it when the trial
ends. The service's messages are handled on the Zenoh thread that received them, under the
bus's lock, so a service never sees two messages at once; assignments go through the queue
that the main loop pumps. SIGTERM, SIGINT and SIGHUP close the session cleanly.

An assignment is validated like every other message; a bad one is refused with its reason
(printed, and reported on the trial's @errors) and the worker stays up and idle. It lasts only
while the trial's orchestrator holds its liveliness token: when the token goes (the orchestrator
crashed, or was cut off), the worker drops the trial and is free for the next.
"""
from __future__ import annotations

import gc
import os
import signal
import socket
import threading
import time

from protocol import keys
from protocol.codec import DecodeError, decode, encode, validate
from protocol.config import ConfigError, TrialConfig
from protocol.messages import InvalidMessage, make
from services.runtime.bus import WORKER_RUNTIME, ZenohBus, zenoh_config
from orchestrator.run.installed import check_installed
from orchestrator.run.services import build
from robots.description import DescriptionError, receive_description
from protocol.errors import GazelabError


BUSY_GRACE_S = 3.0      # how long an assignment that finds the worker busy waits for it to free up


def default_worker_id(role: str) -> str:
    return f"{role}-{socket.gethostname()}-{os.getpid()}".replace("/", "-")


def runtime_default():
    """A worker's (and a router's) Zenoh runtimes, unless the environment sets its own; read when
    the session opens, so this runs before it."""
    os.environ.setdefault("ZENOH_RUNTIME", WORKER_RUNTIME)


class AssignmentError(GazelabError, ValueError):
    """An assignment this worker refuses; str() is the reason it reports."""


def check_assignment(msg: dict, login: str) -> tuple[str, str, TrialConfig]:
    """(trial, role, config) of a decoded assign message for a worker logged in as `login`, validated
    like every other message: the trial id must make keys, the role must be the worker's own (its
    login may publish only that role's keys), and the
    config must be a valid TrialConfig (ranges, a shipped robot's name, never a path)."""
    try:
        msg = validate(msg, "assign")
        keys.trial(msg["trial"])
    except (InvalidMessage, ValueError) as e:
        raise AssignmentError(f"malformed assignment: {e}") from None
    role = msg["role"]
    if role != login:
        raise AssignmentError(f"a worker logged in as {login} cannot take role {role!r}")
    if msg.get("robot") is not None:        # the robot description by content: this worker needs no file of it
        try:
            receive_description(msg["robot"])
        except DescriptionError as e:
            raise AssignmentError(f"bad robot description: {e}") from None
    try:
        config = check_installed(TrialConfig.from_dict(msg["config"]))
    except ConfigError as e:
        raise AssignmentError(f"bad trial config: {e}") from None
    return msg["trial"], role, config


def serve(login: str, connect: str, worker_id: str | None = None, lease_ms: int = 3000,
          parent: int | None = None, auth=None):
    """Serve trials of role `login` (the worker's login: sim, perception, memory, arm-left, arm-right,
    gaze) until SIGTERM/SIGINT/SIGHUP, or (`parent`) until process `parent` is no longer
    this one's parent: a worker of a local cluster does not outlive its orchestrator."""
    import zenoh

    wid = worker_id or default_worker_id(login)
    # Few cycles are made while serving (messages are plain maps and arrays, freed by reference
    # counting), but every decoded message counts towards a collection: at the default threshold
    # the sim ran ~15 young and 1 older collection per 300 s trial (~10 ms), the others 1-2.
    # Startup objects are frozen out of the collector and young collections are rarer.
    gc.freeze()
    gc.set_threshold(50_000, 20, 20)
    runtime_default()
    stop = _stop_on_signals()
    if parent is not None:
        _exit_after_parent(parent)
    conf = zenoh_config(connect=connect, lease_ms=lease_ms, auth=auth, mode="client" if auth else "peer")
    with zenoh.open(conf) as session:
        bus = ZenohBus(session, direct=True)     # services' messages handled on Zenoh's threads
        current: dict = {}
        deferred: dict[bytes, float] = {}        # assignments that came while busy -> when first seen

        def say(line: str):
            print(f"gazelab serve {login} {wid}: {line}", flush=True)

        def refuse(trial: str | None, role: str, why: str):
            """A refused assignment: reported to its trial (so its orchestrator fails at once, not on
            a join timeout) and printed; the worker stays up and idle."""
            say(f"refused an assignment{f' to trial {trial}' if trial else ''}: {why}")
            if trial is not None:
                bus.publish(keys.errors(trial, login), encode(make("error", service=login, error=f"worker {wid}: {why}",
                                                                  fatal=True, count=0)))

        def drop(why: str | None):
            """Leave the current trial (`why`, printed, unless it was simply released)."""
            svc, watch = current.get("service"), current.get("watch")
            if svc is not None:
                svc.detach()
            if watch is not None:
                watch.undeclare()
            bus.forget_publishers(keys.trial(current["trial"]))
            if why:
                say(f"left trial {current['trial']}: {why}")
            current.clear()

        def on_orchestrator(sample, trial):
            if sample.kind == zenoh.SampleKind.DELETE:
                bus.inbox.put((lambda *_: current.get("trial") == trial and drop(
                    "its orchestrator's liveliness token went away"), "", b""))

        def on_assign(key, payload):
            try:
                msg = decode(payload)
                typ = msg.get("type")
                if typ == "release":
                    msg = validate(msg, "release")
                    if current.get("trial") == msg["trial"]:
                        drop(None)
                    return
            except (DecodeError, InvalidMessage) as e:
                refuse(None, login, f"malformed assignment: {e}")
                return
            trial = msg.get("trial") if isinstance(msg.get("trial"), str) and keys._ID.match(msg["trial"]) else None
            role = login
            try:
                trial, role, config = check_assignment(msg, login)
            except AssignmentError as e:
                refuse(trial, role, str(e))
                return
            if current and current["trial"] != trial and not _token_seen(
                    session, keys.orchestrator_token(current["trial"]), within_s=0.0):
                # a stale trial: its orchestrator's token went while this worker was cut off or
                # frozen (SIGSTOP past its lease, then SIGCONT), and the news of its end was lost
                drop("its orchestrator's liveliness token is gone")
            if current:
                if current["trial"] != trial:
                    # the end of the current trial's orchestrator token may still be on its way,
                    # queued behind that trial's traffic: look again for a while before refusing
                    first = deferred.get(payload, time.monotonic())
                    if time.monotonic() - first < BUSY_GRACE_S:
                        deferred[payload] = first
                    else:
                        deferred.pop(payload, None)
                        refuse(trial, role, f"busy with trial {current['trial']}")
                return
            deferred.pop(payload, None)
            # the assignment lasts as long as its orchestrator's liveliness token (watched before it
            # is looked up, so its end cannot fall between the two)
            token = keys.orchestrator_token(trial)
            watch = session.liveliness().declare_subscriber(
                token, lambda sample, t=trial: on_orchestrator(sample, t))
            if not _token_seen(session, token):
                watch.undeclare()
                refuse(trial, role, "no orchestrator holds the trial's liveliness token")
                return
            try:
                svc = build(role, trial, config, bus)
                svc.attach()
            except Exception as e:  # noqa: BLE001 - a trial this worker cannot run: reported, worker stays idle
                watch.undeclare()
                bus.forget_publishers(keys.trial(trial))
                refuse(trial, role, f"cannot start the {role} service: {type(e).__name__}: {e}")
                return
            current.update(trial=trial, service=svc, watch=watch)
            bus.publish(keys.ready(trial, role), encode(make("ready", service=role, worker=wid)))
            say(f"joined trial {trial} as {role}")

        bus.subscribe(keys.worker_assign(login, wid), on_assign, direct=False)
        token = session.liveliness().declare_token(keys.worker_token(login, wid))
        wake = None                              # when the service asked to be woken (Service.tick)
        try:
            while not stop["flag"]:
                idle = 0.1 if deferred else 0.5      # idle wake-ups are rare: messages run on Zenoh threads
                bus.pump(idle if wake is None else min(idle, max(0.0, wake - time.perf_counter())))
                for payload in list(deferred):
                    with bus.lock:
                        on_assign("", payload)
                if parent is not None and os.getppid() != parent:
                    say(f"its parent process {parent} is gone; exiting")
                    break
                svc, wake = current.get("service"), None
                if svc is not None:
                    with bus.lock:
                        wake = svc.tick()     # the driver's timeouts and wall clock
        finally:
            if current:
                with bus.lock:
                    drop("the worker is stopping")
            token.undeclare()
    return 0


def _token_seen(session, token: str, within_s: float = 2.0) -> bool:
    """Whether a liveliness token is declared; a token declared a moment ago may take ~0.1 s to
    reach this worker, so it is asked for a few times."""
    deadline = time.monotonic() + within_s
    while True:
        if any(r.ok is not None for r in session.liveliness().get(token, timeout=1.0)):
            return True
        if time.monotonic() > deadline:
            return False
        time.sleep(0.1)


PARENT_GRACE_S = 3.0


def _exit_after_parent(parent: int, grace_s: float = PARENT_GRACE_S):
    """A watch apart from the main loop: once process `parent` is no longer this one's parent, the
    main loop gets `grace_s` to leave its trial and close the session, then the process exits
    anyway. Seen on a loaded machine: with the orchestrator SIGKILLed (its router goes too), four
    workers still ran 10 s later (tests/security/test_trust.py); the likely cause, not proven, is a
    Zenoh thread blocked on a put (congestion control BLOCK) to the lost router while it holds the
    bus's lock, so the main loop does not come round to see its parent gone."""
    def watch():
        while os.getppid() == parent:
            time.sleep(0.2)
        time.sleep(grace_s)
        os._exit(0)
    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


def _stop_on_signals() -> dict:
    """A flag that SIGTERM, SIGINT and SIGHUP set (the main loop then closes the session)."""
    stop = {"flag": False}
    for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
        signal.signal(sig, lambda *_: stop.__setitem__("flag", True))
    return stop


def run_router(listen: str | list[str], seconds: float | None = None, parent: int | None = None, auth=None,
               connect: list[str] | tuple = (), lease_ms: int | None = None):
    """A Zenoh router on `listen` (one endpoint or several), until SIGTERM/SIGINT/SIGHUP (or
    `seconds`, or until process `parent` is no longer this one's parent), linked to the routers at
    `connect` (Zenoh retries a link that is down; docs/deploy.md); `lease_ms`: its links' lease."""
    import json

    import zenoh

    stop = _stop_on_signals()
    runtime_default()
    if parent is not None:
        _exit_after_parent(parent)
    endpoints = [listen] if isinstance(listen, str) else list(listen)
    conf = zenoh_config(listen=endpoints[0], mode="router", auth=auth, lease_ms=lease_ms)
    if len(endpoints) > 1:
        conf.insert_json5("listen/endpoints", json.dumps(endpoints))
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    with zenoh.open(conf):
        t0 = time.monotonic()
        while not stop["flag"] and (seconds is None or time.monotonic() - t0 < seconds):
            if parent is not None and os.getppid() != parent:
                break
            time.sleep(0.2)
    return 0
