"""Run one trial: every service in this process (`local`) or each in its own OS process joined
through a Zenoh router (`zenoh`). Same services, same messages, same result for the same seed.
"""
from __future__ import annotations

import contextlib

import time
import uuid
from dataclasses import dataclass, field

from orchestrator.run.cluster import LocalCluster
from orchestrator.run.tap import Tap, tap_session_config
from protocol import keys
from protocol.codec import DecodeError, encode, receive
from protocol.config import TrialConfig
from protocol.messages import InvalidMessage, make
from orchestrator.run.collector import Collector
from orchestrator.run.services import build, roles
from orchestrator.run.installed import check_installed
from robots.description import ModelMismatch, description_message, robot_named
from services.models import check_models
from services.runtime.bus import LocalBus, ZenohBus


@dataclass
class TrialResult:
    summary: dict
    events: list[dict]
    errors: list[dict]
    transport: str
    fault: str | None = None      # why the attempt was lost to its workers, not to the trial (a pool runs it again)
    snapshots: list = field(default_factory=list)   # (seq, t, blob): the clouds after each fixation (results/snapshots.py)


def new_trial_id() -> str:
    return "t" + uuid.uuid4().hex[:12]


def _failed_summary(trial_id: str, config: TrialConfig, error: str, wall: float) -> dict:
    return {"trial_id": trial_id, **config.summary_fields(),
            "objects_placed": None, "fixations": None, "actions": None, "failures": None,
            "sim_time_s": None, "wall_s": round(wall, 4), "status": "failed", "error": error}


def models_error(config: TrialConfig) -> str | None:
    """Why this trial cannot start: a learnt model made for another robot description (the
    message names the file and the command that relearns it), or None."""
    try:
        check_models(config, robot_named(config.robot))
    except ModelMismatch as e:
        return str(e)
    return None


def start_local(bus, trial_id: str, services, col: Collector) -> None:
    """One trial's services on a local bus: attach them, start the trial, and deliver messages until
    the collector has the trial's end or the bus has nothing more (a sim-clock trial is then over)."""
    for s in services:
        s.attach()
    bus.publish(keys.control(trial_id), encode(make("control", command="start")))
    bus.drain(stop=lambda: col.finished)


def run_local(config: TrialConfig, trial_id: str | None = None) -> TrialResult:
    trial_id = trial_id or new_trial_id()
    check_installed(config)
    if (why := models_error(config)) is not None:
        return TrialResult({**_failed_summary(trial_id, config, why, 0.0), "rejected": {}}, [], [], "local")
    bus = LocalBus()
    col = Collector(bus, trial_id)
    services = [build(role, trial_id, config, bus) for role in roles(config.task)]
    t0 = time.perf_counter()
    start_local(bus, trial_id, services, col)
    if config.clock == "wall":          # real time: the driver asks to be woken (robots/runtime.py)
        _run_in_real_time(bus, services, col)
    summary = col.summary
    if col.fatal:
        summary = _failed_summary(trial_id, config, col.fatal + col.first_rejection(), time.perf_counter() - t0)
    elif summary is None:
        sim = services[0]
        summary = _failed_summary(trial_id, config, f"trial stalled at event {sim.seq}: the sim waits for "
                                  f"{', '.join(sorted(sim.awaiting)) or 'nothing'}{col.first_rejection()}",
                                  time.perf_counter() - t0)
    for s in services:
        s.detach()
    return TrialResult(col.with_rejected(summary), col.events, col.errors, "local", snapshots=col.snapshots.rows)


def _run_in_real_time(bus, services, col):
    """Local bus, wall clock: deliver messages, and wake each service when it asks, until the end."""
    while not col.finished:
        wakes = [w for w in (s.tick() for s in services) if w is not None]
        bus.drain(stop=lambda: col.finished)
        if col.finished or not wakes:
            return
        time.sleep(max(0.0, min(wakes) - time.perf_counter()))


def run_on_workers(bus, workers: dict[str, tuple[str, str]], config: TrialConfig,
                   trial_id: str | None = None, join_timeout_s: float = 60.0,
                   trial_timeout_s: float | None = None) -> TrialResult:
    """Run one trial on assigned Zenoh workers (role -> (kind, worker id)), watching their liveliness."""
    trial_id = trial_id or new_trial_id()
    check_installed(config)
    if (why := models_error(config)) is not None:
        return TrialResult({**_failed_summary(trial_id, config, why, 0.0), "rejected": {}}, [], [], "zenoh")
    robot = description_message(robot_named(config.robot), config.robot)     # the description by content
    workers = {r: w for r, w in workers.items() if r in roles(config.task)}   # the others idle
    col = Collector(bus, trial_id)
    ready: set[str] = set()
    gone: list[str] = []
    role_of = {f"{k}/{w}": r for r, (k, w) in workers.items()}      # k: the worker's login, its role

    def on_ready(key, payload):
        try:
            said = receive(payload, "ready")["service"]
        except (DecodeError, InvalidMessage) as e:
            col.reject(f"{key}: {e}")
            return
        if said != keys.sender(key):        # a login speaks only for itself (its key names it)
            col.reject(f"{key}: a ready from the {keys.sender(key)} login names service {said!r}")
            return
        ready.add(said)

    def on_alive(key, alive):
        kind, wid = keys.parse_worker_token(key)
        if not alive and f"{kind}/{wid}" in role_of and role_of[f"{kind}/{wid}"] not in gone:
            gone.append(role_of[f"{kind}/{wid}"])        # once each, however often its token is reported gone

    h_ready = bus.subscribe(keys.ready_all(trial_id), on_ready)
    live = bus.watch_tokens(f"{keys.ROOT}/@workers/**", on_alive)
    # a worker whose token went just before the watch began is gone too (a liveliness query can
    # come back short when several run at once: asked again before a worker is taken for gone)
    want = {keys.worker_token(k, w) for k, w in workers.values()}
    seen: set[str] = set()
    for _ in range(3):
        seen |= bus.tokens(f"{keys.ROOT}/@workers/*/*", timeout=5.0)
        if want <= seen:
            break
        time.sleep(0.2)
    gone.extend(role for role, (k, w) in workers.items() if keys.worker_token(k, w) not in seen and role not in gone)
    # the workers hold the trial only while this token lives: if this process dies, they drop it
    me = bus.declare_token(keys.orchestrator_token(trial_id))
    t0 = time.perf_counter()
    try:
        for role, (kind, wid) in workers.items():
            bus.publish(keys.worker_assign(kind, wid), encode(make("assign", trial=trial_id, role=role,
                                                                    config=config.to_dict(), robot=robot)))
        deadline = time.monotonic() + join_timeout_s
        while len(ready) < len(workers) and not gone and not col.fatal:
            if time.monotonic() > deadline:
                missing = sorted(set(workers) - ready)
                return _fail(trial_id, config, col, f"workers did not join within {join_timeout_s:.0f} s: {', '.join(missing)}", t0,
                             fault=True)
            bus.pump(0.05)
        t_start = time.perf_counter()
        refused = col.fatal if not gone else None       # a worker refused the assignment: the workers' fault
        if not gone and not col.fatal:
            bus.publish(keys.control(trial_id), encode(make("control", command="start")))
        limit = trial_timeout_s or max(120.0, config.duration_s)
        while not col.finished and not gone:
            if time.perf_counter() - t_start > limit:
                return _fail(trial_id, config, col, f"trial did not finish within {limit:.0f} wall seconds"
                             f"{col.first_rejection()}", t0, fault=True)
            bus.pump(0.05)
        # what is already under way (the last log records travel just before the summary)
        while bus.pump(0.02):
            pass
        if gone and col.summary is None:
            lost = ", ".join(f"{r} ({workers[r][1]})" for r in gone)
            return _fail(trial_id, config, col, f"lost the {lost} worker during the trial: its liveliness token "
                         "went away (process killed, frozen past the Zenoh lease, or cut off); the trial is not scored", t0,
                         fault=True)
        if col.fatal:
            return _fail(trial_id, config, col, col.fatal + col.first_rejection(), t0, fault=refused is not None)
        return TrialResult(col.with_rejected(col.summary), col.events, col.errors, "zenoh", snapshots=col.snapshots.rows)
    finally:
        for role, (kind, wid) in workers.items():
            bus.publish(keys.worker_assign(kind, wid), encode(make("release", trial=trial_id)))
        bus.unsubscribe(h_ready)
        for h in col.handles:
            bus.unsubscribe(h)
        bus.unsubscribe(live)
        bus.unsubscribe(me)
        bus.forget_publishers(keys.trial(trial_id))


def _fail(trial_id, config, col, error, t0, fault: bool = False) -> TrialResult:
    """A failed trial; `fault`: lost to its workers (gone, not joined, refused, too slow), not to itself."""
    return TrialResult(col.with_rejected(_failed_summary(trial_id, config, error, time.perf_counter() - t0)),
                       col.events, col.errors, "zenoh", fault=error if fault else None)


def wait_for_workers(bus, workers: dict[str, tuple[str, str]], timeout_s: float, cluster=None):
    """Block until every worker's liveliness token is visible."""
    want = {f"{keys.ROOT}/@workers/{k}/{w}" for k, w in workers.values()}
    deadline = time.monotonic() + timeout_s
    while True:
        seen = bus.tokens(f"{keys.ROOT}/@workers/**", timeout=1.0)
        if want <= seen:
            return
        if cluster is not None and cluster.dead():
            name = cluster.dead()[0]
            raise RuntimeError(f"the {name} process exited at start-up: {cluster.stderr_tail(name) or 'no output'}")
        if time.monotonic() > deadline:
            raise RuntimeError(f"workers not up within {timeout_s:.0f} s: {', '.join(sorted(want - seen))}")
        time.sleep(0.1)


def run_zenoh(config: TrialConfig, trial_id: str | None = None, lease_ms: int = 3000, cpu="auto",
              tap: str | None = None) -> TrialResult:
    """A trial on its own local cluster (router + one process per role) on one core (`cpu`);
    with `tap` a FILE, every message on its router is recorded there (orchestrator/run/tap.py)."""
    import zenoh

    with LocalCluster(lease_ms=lease_ms, cpu=cpu) as cluster:
        with contextlib.ExitStack() as stack:
            if tap is not None:
                tap_session = stack.enter_context(zenoh.open(tap_session_config(cluster.endpoint, cluster.secrets)))
                stack.enter_context(Tap(tap_session, tap))
            with zenoh.open(cluster.session_config(lease_ms)) as session:
                bus = ZenohBus(session)
                wait_for_workers(bus, cluster.workers, 60.0, cluster)
                res = run_on_workers(bus, cluster.workers, config, trial_id)
                time.sleep(0.3 if tap is not None else 0.0)     # the tap hears the release and the tokens go
                return res


def run_trial(config: TrialConfig, transport: str = "local", trial_id: str | None = None,
              tap: str | None = None) -> TrialResult:
    if tap is not None and transport != "zenoh":
        raise ValueError("a tap records a router's traffic: --tap needs --transport zenoh")
    if transport == "local":
        return run_local(config, trial_id)
    if transport == "zenoh":
        return run_zenoh(config, trial_id, tap=tap)
    raise ValueError(f"unknown transport {transport!r}; choose local or zenoh")
