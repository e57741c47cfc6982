"""The shell every service shares: subscribe to its inputs, validate each receipt, dispatch.

A service lists what it reads in `inputs()` (key -> (message type, handler)) and writes with
`send()`. A message that fails to decode or validate is counted, reported on the trial's
@errors key with what was wrong, and dropped; the service goes on. An exception inside a
handler is a bug or a broken invariant: it is reported as fatal, which fails the trial.
"""
from __future__ import annotations

import bisect
import traceback
from typing import Callable

from protocol import keys
from protocol.codec import DecodeError, encode, receive
from protocol.config import TrialConfig
from protocol.messages import InvalidMessage, make
from robots.description import Robot, robot_named

Handler = Callable[[dict], None]


class Service:
    name = "service"
    # A service whose handlers wait on other I/O (a driver whose robot answers over a network of its
    # own, robots/ros2/driver.py) has its messages queued for the owner's thread, never run on the
    # transport's receiving threads (ZenohBus direct=True), which the answer it waits for needs.
    blocking_io = False

    def __init__(self, trial_id: str, config: TrialConfig, bus, robot: Robot | None = None):
        self.trial = trial_id
        self.config = config
        self.bus = bus
        self.robot = robot or robot_named(config.robot)
        self.rng = config.rng(self.name)
        self.rejected = 0
        self.failed: str | None = None
        self._handles = []
        self._pending: list[int] = []

    # -- wiring ------------------------------------------------------------------------
    def inputs(self) -> dict[str, tuple[str, Handler]]:
        return {}

    def queries(self) -> dict[str, Callable[[dict], dict]]:
        """Queryables: key -> handler(parameters) -> reply message."""
        return {}

    def attach(self):
        for key, (typ, handler) in self.inputs().items():
            self._handles.append(self.bus.subscribe(key, self._dispatcher(typ, handler),
                                                    **({"direct": False} if self.blocking_io else {})))
        for key, handler in self.queries().items():
            self._handles.append(self.bus.declare_queryable(key, lambda p, h=handler: encode(h(p))))
        self.on_attach()

    def detach(self):
        for h in self._handles:
            self.bus.unsubscribe(h)
        self._handles.clear()

    def on_attach(self):
        """Called once the subscriptions exist."""

    def tick(self) -> float | None:
        """Time-driven work (the driver's timeouts and wall clock); whoever runs the service calls
        it at the time.perf_counter() it returns. None: no wake-up wanted."""
        return None

    def _dispatcher(self, typ: str, handler: Handler):
        def dispatch(key: str, payload: bytes):
            if self.failed:
                return
            try:
                msg = receive(payload, typ)
            except (DecodeError, InvalidMessage) as e:
                self.reject(f"{key}: {e}")
                return
            try:
                handler(msg)
            except Exception as e:  # noqa: BLE001 - reported as a fatal trial error, never swallowed
                self.fail(f"{type(e).__name__}: {e}", detail=traceback.format_exc(limit=-6))
        return dispatch

    def speaks_for(self, key: str, field: str, value: str, handler: Handler) -> Handler:
        """The handler of `key`, which only `value`'s login may publish on (the router's rules,
        protocol/graph.py): a message whose `field` names another sender is rejected, not believed
        (a login speaks only for itself, docs/security.md)."""
        def checked(msg):
            if msg[field] != value:
                self.reject(f"{key}: {msg['type']} names {field} {msg[field]!r}, but only {value}'s login "
                            "may publish on this key")
                return
            handler(msg)
        return checked

    # -- 'at least seq N' work (docs/architecture.md, 'Time') ---------------------------------------------
    def expect(self, seq: int):
        """Queue the work of event `seq`; it runs, in seq order, once `ready(seq)` holds."""
        bisect.insort(self._pending, seq)
        self.catch_up()

    def catch_up(self):
        while self._pending and self.ready(self._pending[0]):
            self.run(self._pending.pop(0))

    def ready(self, seq: int) -> bool:
        return True

    def run(self, seq: int):
        """The service's work for event `seq` (its inputs are all in)."""

    # -- output ------------------------------------------------------------------------
    def send(self, key: str, type_: str, **fields):
        self.bus.publish(key, encode(make(type_, **fields)))

    def reject(self, why: str):
        self.rejected += 1
        if len(why) > 2000:         # the report must stay small whatever the input was
            why = why[:2000] + "..."
        self.send(keys.errors(self.trial, self.name), "error", service=self.name, error=why, fatal=False, count=self.rejected)

    def fail(self, why: str, detail: str = ""):
        self.failed = why
        where = [ln.strip() for ln in detail.strip().splitlines() if ln.strip().startswith("File ")]
        self.send(keys.errors(self.trial, self.name), "error", service=self.name,
                  error=f"{why}{' (at ' + where[-1] + ')' if where else ''}", fatal=True, count=self.rejected)


class SeqBuffer:
    """Messages keyed by sequence number, for 'at least seq N' reads within a window.

    (docs/architecture.md, 'Time'.)

    The receiver expects seqs in [floor, floor + keep): `put` refuses any other seq, and a second
    message for a seq it holds, and says why (the caller rejects it); nothing put is ever pushed
    out by a later message, so a flood of valid-looking seqs cannot displace the real one.
    `advance(floor)` forgets what the receiver no longer needs."""

    def __init__(self, keep: int = 64):
        self._by_seq: dict[int, dict] = {}
        self.keep = keep
        self.floor = 0

    def put(self, msg: dict) -> str | None:
        """Buffer msg; None if taken, else why it was refused."""
        s = msg["seq"]
        if not self.floor <= s < self.floor + self.keep:
            return (f"seq {s} is outside the window [{self.floor}, {self.floor + self.keep - 1}] "
                    f"this receiver can expect")
        old = self._by_seq.get(s)
        if old is not None:
            same = encode(old) == encode(msg)
            return f"seq {s} came twice{'' if same else ' with different content (the first is kept)'}"
        self._by_seq[s] = msg
        return None

    def advance(self, floor: int):
        """Expect only seqs >= floor from now on."""
        if floor > self.floor:
            self.floor = floor
            for s in [s for s in self._by_seq if s < floor]:
                del self._by_seq[s]

    def get(self, seq: int) -> dict | None:
        return self._by_seq.get(seq)

    def pop(self, seq: int) -> dict | None:
        return self._by_seq.pop(seq, None)

    def __len__(self):
        return len(self._by_seq)
