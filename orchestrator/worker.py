"""A long-lived worker process (`gazelab serve KIND`): joins the router, declares its liveliness
token gazelab/@workers/<kind>/<id>, and runs one trial service at a time as assigned.

The orchestrator assigns it (role + trial config) on .../assign and releases it when the trial
ends. The service's messages are handled on the Zenoh thread that received them, under the
bus's lock, so a service never sees two messages at once; assignments go through the queue
that the main loop pumps. SIGTERM closes the session cleanly.
"""
from __future__ import annotations

import gc
import os
import signal
import socket
import time

from protocol import keys
from protocol.codec import DecodeError, decode, encode
from protocol.config import ConfigError, TrialConfig
from protocol.messages import InvalidMessage, make, validate
from services.runtime.bus import WORKER_RUNTIME, ZenohBus, zenoh_config
from orchestrator.services import KIND_OF_ROLE, build


def default_worker_id(kind: str) -> str:
    return f"{kind}-{socket.gethostname()}-{os.getpid()}".replace("/", "-")


def runtime_default():
    """A worker's (and a router's) Zenoh runtimes, unless the environment sets its own; read when
    the session opens, so this runs before it."""
    os.environ.setdefault("ZENOH_RUNTIME", WORKER_RUNTIME)


def serve(kind: str, connect: str, worker_id: str | None = None, lease_ms: int = 3000):
    import zenoh

    wid = worker_id or default_worker_id(kind)
    # Few cycles are made while serving (messages are plain maps and arrays, freed by reference
    # counting), but every decoded message counts towards a collection: at the default threshold
    # the sim ran ~15 young and 1 older collection per 300 s trial (~10 ms), the others 1-2.
    # Startup objects are frozen out of the collector and young collections are rarer.
    gc.freeze()
    gc.set_threshold(50_000, 20, 20)
    runtime_default()
    stop = {"flag": False}
    signal.signal(signal.SIGTERM, lambda *_: stop.__setitem__("flag", True))
    signal.signal(signal.SIGINT, lambda *_: stop.__setitem__("flag", True))
    with zenoh.open(zenoh_config(connect=connect, lease_ms=lease_ms)) as session:
        bus = ZenohBus(session, direct=True)     # services' messages handled on Zenoh's threads
        current: dict = {}

        def on_assign(key, payload):
            try:
                msg = validate(decode(payload), ("assign", "release"))
            except (DecodeError, InvalidMessage) as e:
                print(f"gazelab serve {kind}: ignored a malformed assignment: {e}", flush=True)
                return
            if msg["type"] == "release":
                if current.get("trial") == msg["trial"]:
                    current["service"].detach()
                    bus.forget_publishers(keys.trial(msg["trial"]))
                    current.clear()
                return
            if current:
                return      # busy: the orchestrator only assigns idle workers
            role = msg["role"]
            if KIND_OF_ROLE.get(role) != kind:
                print(f"gazelab serve {kind}: cannot take role {role}", flush=True)
                return
            try:
                config = TrialConfig.from_dict(msg["config"])
            except ConfigError as e:
                bus.publish(keys.errors(msg["trial"]), encode(make(
                    "error", service=role, error=f"bad trial config: {e}", fatal=True, count=0)))
                return
            svc = build(role, msg["trial"], config, bus)
            svc.attach()
            current.update(trial=msg["trial"], service=svc)
            bus.publish(keys.ready(msg["trial"], role), encode(make("ready", service=role, worker=wid)))

        bus.subscribe(keys.worker_assign(kind, wid), on_assign, direct=False)
        token = session.liveliness().declare_token(keys.worker_token(kind, wid))
        try:
            while not stop["flag"]:
                bus.pump(0.5)        # idle wake-ups are rare: messages are handled on Zenoh threads
                svc = current.get("service")
                if svc is not None and hasattr(svc, "check_timeout"):
                    with bus.lock:
                        svc.check_timeout()
        finally:
            token.undeclare()
    return 0


def run_router(listen: str, seconds: float | None = None):
    """A Zenoh router on `listen`, until SIGTERM (or `seconds`)."""
    import zenoh

    stop = {"flag": False}
    signal.signal(signal.SIGTERM, lambda *_: stop.__setitem__("flag", True))
    signal.signal(signal.SIGINT, lambda *_: stop.__setitem__("flag", True))
    runtime_default()
    with zenoh.open(zenoh_config(listen=listen, mode="router")):
        t0 = time.monotonic()
        while not stop["flag"] and (seconds is None or time.monotonic() - t0 < seconds):
            time.sleep(0.5)
    return 0
