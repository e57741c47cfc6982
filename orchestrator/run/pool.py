"""The worker pool: a sweep's trials run on long-lived workers found through their liveliness.

Workers (`gazelab serve ROLE`) declare gazelab/@workers/<role>/<id> on a router, each logged in as
the role it serves (docs/security.md). `Pool` keeps
the book: which workers are alive, which of them are idle and which busy; `form()` takes one
idle worker of each role of a trial (sim, perception, memory, arm-left, arm-right, gaze) and `free()` gives
them back at the trial's end, only those still alive. `Retries` decides what becomes of a
failed attempt. Both are plain bookkeeping, tested with fakes.

`run_pool_sweep` is the orchestrator of one sweep on a pool (docs/deploy.md, 'The worker pool'):
  * one thread per trial in flight, each with its own `ZenohBus` (its own inbox, pumped by that
    thread: `orchestrator.run.trial.run_on_workers`) over the one shared session; as many trials at
    once as there are full sets of idle workers, at most `concurrency`;
  * the main thread alone writes the store (one connection) and answers gazelab/@results/**
    from it (`orchestrator.results.server.answer`), so another process can follow the sweep;
  * an attempt lost to a worker (its liveliness token went: killed, frozen past its lease, cut
    off), a worker that did not join, or a trial past its wall-time limit is recorded in the
    store's `attempts` table with its reason and run again, as a new trial id, on other idle
    workers, up to `retries` times; a trial that fails by itself (a service's error) is stored
    as failed, as it would fail again. Attempts lost while the router was away do not use up a
    retry: the sweep waits for the router and the workers to come back;
  * each trial of the grid is stored once (its config_hash), when its last attempt ends, so a
    killed sweep loses nothing stored and `--resume` runs only the rest (`runner.plan`);
  * the progress names the workers whose tokens went (a host cut off or lost: docs/deploy.md,
    'Several hosts'), came back (and how long they were away) or, on a router's pool, joined.
"""
from __future__ import annotations

import queue
import sys
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, field

from orchestrator.results import server as results_server
from orchestrator.run.runner import Outcome, default_workers, plan
from orchestrator.run.services import ROLES, roles as task_roles
from orchestrator.results.store import (DuplicateTrial, SweepLock, config_hash, open_readonly, open_store,
                                        record_attempt, store_trial)
from orchestrator.run.trial import TrialResult, _failed_summary, new_trial_id, run_on_workers
from protocol import keys
from protocol.codec import encode
from protocol.config import TrialConfig
from services.runtime.bus import ZenohBus, zenoh_config

NEEDED = {r: 1 for r in ROLES}   # a trial takes one worker per role: each logs in as its role (docs/security.md)
POOL_LEASE_MS = 1000          # the orchestrator's and the local pool's lease: a frozen worker is seen within ~1 s
# A trial is one chain of messages: alone it keeps about 1.05 cores busy, and one trial per core
# leaves a fifth of the cores idle while a woken worker waits behind another core's thread
# (benchmarks/wake.py). Two per core nearly fill them: on 2 cores, 4 at once reach 1.78x the rate
# of one trial, 2 at once 1.49x (medians of 3 rounds; benchmarks/scale.py, docs/results.md).
TRIALS_PER_CORE = 2
SET_MEMORY_MB = 450           # resident memory of one set of six workers (measured: ~430 MB RSS, ~190 MB PSS)


def default_sets(cores: int | None = None, available_mb: float | None = None) -> int:
    """Sets of six workers (trials at once) of a local pool: TRIALS_PER_CORE per core this
    process may use, but no more than half the available memory holds (SET_MEMORY_MB each), and
    at least one."""
    if cores is None:
        cores = default_workers()           # the cores this process may use
    if available_mb is None:
        available_mb = _available_mb()
    sets = TRIALS_PER_CORE * cores
    if available_mb is not None:
        sets = min(sets, int(available_mb / 2 // SET_MEMORY_MB))
    return max(1, sets)


def _available_mb() -> float | None:
    """MemAvailable of /proc/meminfo in MB, or None where there is none (not Linux)."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) / 1024
    except (OSError, ValueError, IndexError):
        pass
    return None
CONNECT_TIMEOUT_MS = 10_000  # how long the sweep waits for its router at the start
ROUTER_POLL_S = 0.05          # how often the orchestrator looks whether it is connected to its router


class Pool:
    """Which workers are alive, idle or busy. Thread-safe: liveliness callbacks call `joined` and
    `left` on Zenoh's threads, the orchestrator's main thread calls `form` and `free`."""

    def __init__(self):
        self._lock = threading.Lock()
        self.alive: set[tuple[str, str]] = set()
        self.idle: dict[str, OrderedDict] = {r: OrderedDict() for r in ROLES}   # login (role) -> ids, longest idle first
        self.busy: dict[tuple[str, str], str] = {}                              # (login, id) -> trial id

    def joined(self, kind: str, wid: str):
        """A worker's token appeared (a new worker, a restarted one, or one back from a cut)."""
        if kind not in self.idle:
            return
        with self._lock:
            self.alive.add((kind, wid))
            if (kind, wid) not in self.busy:
                self.idle[kind][wid] = None

    def left(self, kind: str, wid: str):
        """A worker's token went: it is not used again until it declares its token again."""
        with self._lock:
            self.alive.discard((kind, wid))
            if kind in self.idle:
                self.idle[kind].pop(wid, None)

    def form(self, trial_id: str, roles=ROLES) -> dict[str, tuple[str, str]] | None:
        """role -> (login, id) of idle workers for `roles` (a task's: services.roles), now busy with
        `trial_id`; None if no full set is idle. A worker's login is the role it serves."""
        with self._lock:
            if any(not self.idle[r] for r in roles):
                return None
            out = {}
            for role in roles:
                wid, _ = self.idle[role].popitem(last=False)
                self.busy[(role, wid)] = trial_id
                out[role] = (role, wid)
            return out

    def free(self, workers: dict[str, tuple[str, str]]):
        """The trial's end: its workers that are still alive are idle again."""
        with self._lock:
            for kind, wid in workers.values():
                self.busy.pop((kind, wid), None)
                if (kind, wid) in self.alive:
                    self.idle[kind][wid] = None

    def sets_idle(self) -> int:
        with self._lock:
            return min(len(self.idle[k]) // n for k, n in NEEDED.items())

    def describe(self) -> str:
        with self._lock:
            return ", ".join(f"{k} {len(self.idle[k])}/{n} idle" for k, n in NEEDED.items())


@dataclass
class Retries:
    """What becomes of an attempt: stored, or run again. A fault (the attempt was lost to its
    workers, not to the trial itself) is run again up to `limit` times; a fault while the router
    was away is run again without counting."""
    limit: int = 2
    used: dict[str, int] = field(default_factory=dict)       # config_hash -> retries used

    def decide(self, chash: str, fault: str | None, outage: bool) -> str:
        """'store' (the result, completed or failed, is the trial's), 'retry' or 'retry-free'."""
        if fault is None:
            return "store"
        if outage:
            return "retry-free"
        if self.used.get(chash, 0) < self.limit:
            self.used[chash] = self.used.get(chash, 0) + 1
            return "retry"
        return "store"


@dataclass
class RouterWatch:
    """Counts the times the session lost its router (`outages`), polling session.info."""
    session: object
    outages: int = 0
    connected: bool = True
    _stop: threading.Event = field(default_factory=threading.Event)

    def start(self):
        self.connected = self._up()
        threading.Thread(target=self._run, daemon=True, name="router-watch").start()
        return self

    def _up(self) -> bool:
        try:
            return bool(list(self.session.info.routers_zid()))
        except Exception:  # noqa: BLE001 - a closing session
            return False

    def _run(self):
        while not self._stop.wait(ROUTER_POLL_S):
            self.check()

    def check(self) -> bool:
        """Look now (whether the router is there), counting a loss not seen before."""
        up = self._up()
        if self.connected and not up:
            self.outages += 1
        self.connected = up
        return up

    def stop(self):
        self._stop.set()


@dataclass
class Attempt:
    cfg: dict
    chash: str
    trial_id: str
    workers: dict
    outages: int                 # RouterWatch.outages when it started
    t0: float
    result: object = None


def _say(line: str, bar=None):
    (bar.write if bar is not None else print)(line, file=sys.stderr)


def run_pool_sweep(sweep, db: str, connect: str, auth=None, concurrency: int | None = None, retries: int = 2,
                   resume: bool = False, progress: bool = True, lease_ms: int = POOL_LEASE_MS,
                   join_timeout_s: float = 60.0, on_start=None, check=None):
    """Run `sweep` on the workers joined to the router at `connect`; returns a runner.Outcome.
    `auth`: the orchestrator's login (security.client_auth), None for a router without logins.
    `concurrency`: most trials at once (None: as many as the pool has full sets of workers).
    `check`: called in the main loop (a local pool restarts its dead workers; raises if it cannot)."""
    return PoolSweep(sweep, db, connect, auth=auth, concurrency=concurrency, retries=retries, resume=resume,
                     progress=progress, lease_ms=lease_ms, join_timeout_s=join_timeout_s, on_start=on_start,
                     check=check).run()


class PoolSweep:
    """One sweep on a pool of workers, in named steps: `run` plans it (what the store still lacks),
    joins the router (`_open`), then loops: `_launch` as many trials as idle full sets of workers
    allow, wait for an event (a trial done on its thread, or a query for the results), `_answer`
    a query or `_settle` a finished attempt (stored, or run again on other workers: `Retries`)."""

    def __init__(self, sweep, db: str, connect: str, auth=None, concurrency: int | None = None, retries: int = 2,
                 resume: bool = False, progress: bool = True, lease_ms: int = POOL_LEASE_MS,
                 join_timeout_s: float = 60.0, on_start=None, check=None):
        self.sweep, self.db, self.connect, self.auth = sweep, db, connect, auth
        self.concurrency, self.resume, self.progress, self.lease_ms = concurrency, resume, progress, lease_ms
        self.join_timeout_s, self.on_start, self.check = join_timeout_s, on_start, check
        self.pool = Pool()
        self.book = Retries(retries)
        self.events: "queue.Queue[tuple]" = queue.Queue()
        self.inflight: dict[str, Attempt] = {}
        self.todo: list[tuple[dict, str]] = []
        self.retried = 0
        self.waiting_said = False
        self.launched = False                    # the first trial started: changes to the pool are said from then on
        self.changes: dict[str, list] = {"gone": [], "back": [], "joined": []}
        self.last_change = 0.0
        self.gone_at: dict[tuple[str, str], float] = {}    # (kind, id) -> when its token went

    # -- the steps ------------------------------------------------------------------------------
    def run(self):
        import zenoh
        from tqdm import tqdm

        self.con = open_store(self.db, full_check=True)   # the whole file checked once, before the sweep adds to it
        try:
            with SweepLock(self.db, self.sweep.name):
                return self._run(zenoh, tqdm)
        finally:
            self.con.close()

    def _run(self, zenoh, tqdm):
        p = plan(self.con, self.sweep, self.resume, self.db)
        self.out = out = Outcome(stored_before=p.stored)
        if not p.todo:
            return out
        self.todo = [(c, config_hash(c)) for c in p.todo]
        self.concurrency = self.concurrency or len(self.todo)
        self.t0 = time.perf_counter()
        with zenoh.open(self._session_config()) as session:
            self.session = session
            self.watch = RouterWatch(session).start()
            live = session.liveliness().declare_subscriber(f"{keys.ROOT}/@workers/*/*",
                                                           lambda s: self._on_token(s, zenoh), history=True)
            qbl = session.declare_queryable(keys.results_all(), lambda q: self.events.put(("query", q)))
            self.ro = open_readonly(self.db)
            self.bar = tqdm(total=len(self.todo), desc=f"sweep {self.sweep.name}"
                            + (f" ({p.stored} stored before)" if p.stored else ""),
                            unit="trial", file=sys.stderr, disable=not self.progress, dynamic_ncols=True,
                            smoothing=0.1)
            self.bar.set_postfix(failed=0, retried=0)
            if self.on_start is not None:
                self.on_start()
            try:
                while self.todo or self.inflight:
                    self._loop_once()
            except KeyboardInterrupt:
                out.interrupted = True          # the session closes below: the workers drop the trials under way
            finally:
                out.wall_s = time.perf_counter() - self.t0
                out.retried = self.retried
                self.last_change = 0.0
                self._say_changes()
                self.bar.close()
                self.watch.stop()
                for h in (qbl, live):
                    try:
                        h.undeclare()
                    except Exception:  # noqa: BLE001
                        pass
                self.ro.close()
        return out

    def _session_config(self):
        conf = zenoh_config(connect=self.connect, lease_ms=self.lease_ms, auth=self.auth,
                            mode="client" if self.auth else "peer")
        # a router that is not there at the start is an error (exit 2, one line); once joined, the
        # session reconnects to a router that went away for as long as it takes
        conf.insert_json5("connect/timeout_ms", str(CONNECT_TIMEOUT_MS))
        return conf

    def _on_token(self, sample, zenoh):
        try:
            kind, wid = keys.parse_worker_token(sample.key_expr)
        except IndexError:
            return
        gone = sample.kind == zenoh.SampleKind.DELETE
        (self.pool.left if gone else self.pool.joined)(kind, wid)
        self.events.put(("token", kind, wid, gone, time.perf_counter(), self.launched))

    def _note(self, kind, wid, gone, t, launched):
        """A worker's token went or came (on the main thread): said, grouped, once the changes pause."""
        if gone:
            self.gone_at[(kind, wid)] = t
            if launched:
                self.changes["gone"].append(f"{wid}")
        elif (kind, wid) in self.gone_at:
            away = t - self.gone_at.pop((kind, wid))
            self.changes["back"].append(f"{wid} ({away:.1f} s away)")
        elif launched and self.check is None:
            # a new worker on a router's pool (another host's, say); a local pool's late sets and
            # restarted workers are its own (`check` says what it restarted)
            self.changes["joined"].append(wid)
        self.last_change = time.perf_counter()

    def _say_changes(self):
        """The pool's changes since they were last said (docs/deploy.md: a host cut off, or lost)."""
        if not any(self.changes.values()) or time.perf_counter() - self.last_change < 0.3:
            return
        name, ch = self.sweep.name, self.changes
        if ch["gone"]:
            _say(f"gazelab sweep {name}: {len(ch['gone'])} worker(s) gone: {', '.join(ch['gone'])} (killed, frozen or "
                 f"cut off); their trials under way are run again on others; {self.pool.sets_idle()} full set(s) idle",
                 self.bar)
        if ch["back"]:
            _say(f"gazelab sweep {name}: {len(ch['back'])} worker(s) back in the pool: {', '.join(ch['back'])}", self.bar)
        if ch["joined"]:
            _say(f"gazelab sweep {name}: {len(ch['joined'])} worker(s) joined the pool: {', '.join(ch['joined'])}", self.bar)
        self.changes = {k: [] for k in ch}

    def _loop_once(self):
        if self.check is not None:
            for line in self.check():
                _say(line, self.bar)
        self._say_changes()
        while (self.todo and len(self.inflight) < self.concurrency and self.watch.connected
               and self._launch(*self.todo[0])):
            self.todo.pop(0)
            self.waiting_said = False
            self.launched = True
        if self.todo and not self.inflight and not self.waiting_said:
            why = "the router" if not self.watch.connected else "a full set of idle workers"
            _say(f"gazelab sweep {self.sweep.name}: waiting for {why} ({self.pool.describe()}; a trial needs "
                 + ", ".join(f"{n} {k}" for k, n in NEEDED.items()) + ")", self.bar)
            self.waiting_said = True
        try:
            ev = self.events.get(timeout=0.1)
        except queue.Empty:
            return
        if ev[0] == "query":
            self._answer(ev[1])
        elif ev[0] == "token":
            self._note(*ev[1:])
        else:
            self._settle(self.inflight.pop(ev[1]))

    def _launch(self, cfg, chash) -> bool:
        """Start a trial on a full set of idle workers, on a thread of its own; False if there is none."""
        tid = new_trial_id()
        workers = self.pool.form(tid, task_roles(cfg.get("task")))
        if workers is None:
            return False
        a = Attempt(cfg, chash, tid, workers, self.watch.outages, time.perf_counter())
        self.inflight[tid] = a
        threading.Thread(target=_run_attempt, args=(self.session, a, self.events, self.join_timeout_s),
                         daemon=True, name=f"trial-{tid}").start()
        return True

    def _answer(self, q):
        try:
            q.reply(str(q.key_expr), encode(results_server.answer(self.ro, str(q.key_expr))))
        except Exception:  # noqa: BLE001 - a querier gone or a reply refused: the next query still gets one
            pass
        finally:
            q.drop()

    def _settle(self, a: Attempt):
        """A finished attempt: its workers free again, the attempt recorded, the trial stored or queued again."""
        out, watch = self.out, self.watch
        self.pool.free(a.workers)
        res = a.result
        fault = getattr(res, "fault", None)
        # the workers' tokens go the moment the router does, often before the watch's next
        # poll: a lost attempt looks at the router itself before it is judged
        outage = watch.outages != a.outages or not (watch.check() if fault else watch.connected)
        verdict = self.book.decide(a.chash, fault, outage)
        wall = time.perf_counter() - a.t0
        record_attempt(self.con, self.sweep.name, a.chash, a.trial_id, a.workers,
                       None if fault is None else (f"router outage: {fault}" if outage else fault),
                       {"store": "stored", "retry": "retried", "retry-free": "retried"}[verdict], wall)
        if verdict != "store":
            self.todo.insert(0, (a.cfg, a.chash))
            self.retried += 1
            self.bar.set_postfix(failed=out.failed, retried=self.retried)
            _say(f"trial {a.trial_id} (seed {a.cfg['seed']}, {a.cfg['strategy']}) lost: {fault}; "
                 + ("the router was away: run again, not counted as a retry" if verdict == "retry-free"
                    else f"run again on other workers (retry {self.book.used[a.chash]} of {self.book.limit})"),
                 self.bar)
            return
        try:
            store_trial(self.con, a.cfg, res.summary, res.events, "zenoh", snapshots=res.snapshots)
        except DuplicateTrial as e:        # stored meanwhile by a process that does not hold the lock
            _say(f"gazelab sweep {self.sweep.name}: {e}", self.bar)
            self.bar.update(1)
            return
        out.stored_at.append(time.perf_counter() - self.t0)
        out.ran += 1
        if res.summary["status"] != "completed":
            out.failed += 1
        else:
            out.sim_s += res.summary.get("sim_time_s") or 0.0
        self.bar.set_postfix(failed=out.failed, retried=self.retried)
        self.bar.update(1)


def _run_attempt(session, a: Attempt, events, join_timeout_s: float):
    """One attempt on its workers, on this thread with a bus of its own; the result goes to the main thread."""
    config = TrialConfig.from_dict(a.cfg)
    try:
        a.result = run_on_workers(ZenohBus(session), a.workers, config, a.trial_id,
                                  join_timeout_s=join_timeout_s)
    except Exception as e:  # noqa: BLE001 - e.g. the session closed under it: a fault, run again
        why = f"{type(e).__name__}: {e}"
        a.result = TrialResult(_failed_summary(a.trial_id, config, why, time.perf_counter() - a.t0), [], [],
                               "zenoh", fault=why)
    events.put(("done", a.trial_id))
