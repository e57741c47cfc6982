"""Two buses with one declared interface, `Bus`: `LocalBus` (all services in one process) and `ZenohBus`.

A bus moves bytes between keys. `subscribe(key, callback)` with callback(key, payload);
`publish(key, payload)`; `declare_queryable(key, handler)` and `query(key, parameters)`;
`pump(timeout)` runs one pending message on the caller's thread, `drain()` all that are pending;
`declare_token`, `watch_tokens` and `tokens` are Zenoh's liveliness (who is up). The local bus
queues messages and delivers them in order when `pump` or `drain()` runs; the Zenoh bus delivers either into a
queue that the owning process's main loop pumps, or (`direct=True`) on the Zenoh thread that
received the message, under a lock: either way every service handles one message at a time.
Both match keys with Zenoh's own key-expression semantics (`zenoh.KeyExpr`), so a subscription
that Zenoh would never deliver (`gazelab/**` on a key with an `@` chunk) does not match locally
either (docs/architecture.md, 'Protocol').
"""
from __future__ import annotations

import os
import queue
import threading
from collections import defaultdict, deque
from typing import Callable, Protocol, runtime_checkable

Callback = Callable[[str, bytes], None]

# Zenoh's runtimes in a worker process (env ZENOH_RUNTIME, read when the session opens): one
# receive thread, which also runs the handlers, so no two receive workers hand messages to each
# other. (Handing every runtime over to that one thread, so that it also writes a handler's
# answers, measured about 4%, near the noise, and a handler whose messages fill the send queue
# would then wait on itself: docs/results.md.)
WORKER_RUNTIME = "(rx: (worker_threads: 1))"


@runtime_checkable
class Bus(Protocol):
    """What every service, the collector and the orchestrator may use of a bus."""

    def subscribe(self, key: str, callback: Callback, direct: bool | None = None): ...   # -> a handle for unsubscribe

    def unsubscribe(self, handle) -> None: ...

    def publish(self, key: str, payload: bytes) -> None: ...

    def declare_queryable(self, key: str, handler: Callable[[dict], bytes]): ...   # -> a handle

    def query(self, key: str, parameters: dict, timeout: float = 5.0) -> bytes: ...

    def pump(self, timeout: float) -> bool: ...     # run one pending message; False if none came

    def drain(self, stop: Callable[[], bool] = ...) -> int: ...   # run what is pending, waiting for nothing

    def forget_publishers(self, prefix: str) -> None: ...   # a trial is over: drop its publishers

    # liveliness (docs/architecture.md, 'Protocol'): a token lives while its declarer does
    def declare_token(self, key: str): ...          # -> a handle; unsubscribe(handle) withdraws it

    def watch_tokens(self, key: str, callback: Callable[[str, bool], None]): ...   # (token key, alive) -> a handle

    def tokens(self, key: str, timeout: float = 1.0) -> set[str]: ...   # the live tokens matching key


def key_matches(sub: str, key: str) -> bool:
    """Whether Zenoh delivers a sample published on `key` to a subscription on `sub`.

    Zenoh's own rule (`zenoh.KeyExpr.intersects`): `*` is one chunk, `**` any number, `$*` part of
    a chunk, and no wildcard matches a chunk that begins with `@`. Raises zenoh.ZError on a key
    expression Zenoh would refuse."""
    import zenoh

    return zenoh.KeyExpr(sub).intersects(zenoh.KeyExpr(key))


class LocalBus:
    """In-process bus: FIFO delivery, Zenoh's key expressions, no threads."""

    def __init__(self):
        import zenoh

        self._key_expr = zenoh.KeyExpr
        self._subs: dict[str, list[Callback]] = defaultdict(list)
        self._queue: deque[tuple[str, bytes]] = deque()
        self._queryables: dict[str, Callable[[dict], bytes]] = {}
        self._exprs: dict[str, object] = {}         # subscribed expression -> its zenoh.KeyExpr
        self._routes: dict[str, list[str]] = {}     # published key -> subscribed expressions matching it
        self._tokens: dict[str, int] = {}           # live token key -> how many declared it
        self._watchers: list[tuple[object, Callable[[str, bool], None]]] = []

    def subscribe(self, key: str, callback: Callback, direct: bool | None = None):
        """(`direct` is the Zenoh bus's; here every message is queued and delivered in order.)"""
        expr = self._exprs.get(key) or self._key_expr(key)   # an invalid expression fails here, as in Zenoh
        self._subs[key].append(callback)
        self._exprs[key] = expr
        self._routes.clear()
        return (key, callback)

    def unsubscribe(self, handle):
        if handle[0] == "q":
            self._queryables.pop(handle[1], None)
            return
        if handle[0] == "token":
            if handle[2]["live"]:
                handle[2]["live"] = False
                self._tokens[handle[1]] -= 1
                if not self._tokens[handle[1]]:
                    del self._tokens[handle[1]]
                    self._queue.append((None, (handle[1], False)))
            return
        if handle[0] == "watch":
            if handle[1] in self._watchers:
                self._watchers.remove(handle[1])
            return
        key, cb = handle
        if cb in self._subs.get(key, []):
            self._subs[key].remove(cb)
            self._routes.clear()

    def publish(self, key: str, payload: bytes):
        self._queue.append((key, payload))

    def declare_queryable(self, key: str, handler: Callable[[dict], bytes]):
        """handler(parameters) -> reply payload; answered synchronously by `query`."""
        self._queryables[key] = handler
        return ("q", key)

    def query(self, key: str, parameters: dict, timeout: float = 5.0) -> bytes:
        if key not in self._queryables:
            raise LookupError(f"no queryable on {key}")
        return self._queryables[key](dict(parameters))

    def forget_publishers(self, prefix: str):
        """Nothing to forget: the local bus declares no publishers."""

    def declare_token(self, key: str):
        self._key_expr(key)
        self._tokens[key] = self._tokens.get(key, 0) + 1
        if self._tokens[key] == 1:
            self._queue.append((None, (key, True)))
        return ("token", key, {"live": True})

    def watch_tokens(self, key: str, callback: Callable[[str, bool], None]):
        """callback(token key, alive) as tokens matching `key` come and go, delivered in turn with
        the messages (Zenoh's liveliness subscriber)."""
        w = (self._key_expr(key), callback)
        self._watchers.append(w)
        return ("watch", w)

    def tokens(self, key: str, timeout: float = 1.0) -> set[str]:
        ke = self._key_expr(key)
        return {k for k in self._tokens if ke.intersects(self._key_expr(k))}

    def _deliver(self, key: str | None, payload):
        if key is None:                         # a token came or went
            token, alive = payload
            ke = self._key_expr(token)
            for expr, cb in list(self._watchers):
                if expr.intersects(ke):
                    cb(token, alive)
            return
        route = self._routes.get(key)
        if route is None:
            ke = self._key_expr(key)
            route = self._routes[key] = [k for k, e in self._exprs.items() if e.intersects(ke)]
        for expr in route:
            for cb in list(self._subs.get(expr, ())):
                cb(key, payload)

    def pump(self, timeout: float = 0.0) -> bool:
        """Deliver one queued message; False if none is queued (nothing else can bring one, so
        this never waits: `timeout` is there for the interface)."""
        if not self._queue:
            return False
        self._deliver(*self._queue.popleft())
        return True

    def drain(self, stop: Callable[[], bool] = lambda: False) -> int:
        """Deliver queued messages (and those they cause) until none are left or stop() is true."""
        n = 0
        while self._queue and not stop():
            self._deliver(*self._queue.popleft())
            n += 1
        return n


def zenoh_config(connect: str | None = None, listen: str | None = None, mode: str = "peer",
                 lease_ms: int | None = None, auth=None):
    """A Zenoh config. Services are peers that join through a router (`connect`) and wait for it
    forever (connect.timeout_ms = -1); the router's gossip then links peers directly, which
    halves a message's latency (measured here: 550 -> 275 us round trip). A peer listens on an
    ephemeral loopback port unless `listen` says otherwise. `auth`: config entries to add
    (orchestrator/run/security.py: a client's credentials, or a router's dictionary and access
    control); an authenticated process is a client, so all its traffic passes the router's checks."""
    import json

    import zenoh

    # a deployer's own settings (TLS between hosts: docs/security.md) come from $ZENOH_CONFIG
    conf = zenoh.Config.from_env() if os.environ.get("ZENOH_CONFIG") else zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps([connect]))
        if mode in ("client", "peer"):
            conf.insert_json5("connect/timeout_ms", "-1")
    if mode == "peer" and listen is None:
        listen = "tcp/127.0.0.1:0"
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps([listen]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    # Zenoh 1.x moves every message over 3 KB through shared memory between processes of one
    # host ("transport optimization"); for our messages (beliefs ~17 KB) that costs more per hop
    # than the plain TCP link (benchmarks/hop.py, docs/results.md), and containers share no memory
    conf.insert_json5("transport/shared_memory/enabled", "false")
    if lease_ms is not None:
        conf.insert_json5("transport/link/tx/lease", str(int(lease_ms)))
        conf.insert_json5("transport/link/tx/keep_alive", "4")
    for key, value in (auth or {}).items():     # credentials, or a router's dictionary and rules
        conf.insert_json5(key, json.dumps(value))
    return conf


class ZenohBus:
    """Zenoh transport. By default callbacks run on the owner's thread via `inbox` (see `pump`).

    `direct=True` runs them on the Zenoh thread that received the message, under `lock`, so a
    service still handles one message at a time, and a hop costs no thread hand-off in Python
    (a worker's services use it; measured in docs/results.md). `subscribe(..., direct=False)`
    keeps one subscription on the queue (a worker's assignments, which declare subscribers)."""

    def __init__(self, session, direct: bool = False):
        import zenoh

        self._zenoh = zenoh
        self.session = session
        self.direct = direct
        self.lock = threading.RLock()       # one handler at a time, whichever thread runs it
        self.inbox: "queue.Queue[tuple[Callback, str, bytes]]" = queue.Queue()
        self._pubs: dict[str, object] = {}
        self._subs: dict[int, object] = {}
        self._live: dict[int, dict] = {}

    def subscribe(self, key: str, callback: Callback, direct: bool | None = None):
        live = {"on": True}         # a sample that waited for the lock past unsubscribe is dropped
        if self.direct if direct is None else direct:
            def on_sample(sample, cb=callback):
                with self.lock:
                    if live["on"]:
                        cb(str(sample.key_expr), sample.payload.to_bytes())
        else:
            def on_sample(sample, cb=callback):
                self.inbox.put((cb, str(sample.key_expr), sample.payload.to_bytes()))

        # indirect=False: run on the Zenoh thread that received the sample, not on a Python
        # thread of its own fed by a channel (one thread hand-off less per message)
        sub = self.session.declare_subscriber(key, self._zenoh.handlers.Callback(on_sample, indirect=False))
        self._subs[id(sub)] = sub
        self._live[id(sub)] = live
        return sub

    def unsubscribe(self, handle):
        self._subs.pop(id(handle), None)
        self._live.pop(id(handle), {})["on"] = False
        try:
            handle.undeclare()
        except Exception:  # noqa: BLE001 - the session may already be closing
            pass

    def publish(self, key: str, payload: bytes):
        pub = self._pubs.get(key)
        if pub is None:
            pub = self.session.declare_publisher(key, congestion_control=self._zenoh.CongestionControl.BLOCK,
                                                 reliability=self._zenoh.Reliability.RELIABLE)
            self._pubs[key] = pub
        pub.put(payload)

    def declare_queryable(self, key: str, handler: Callable[[dict], bytes]):
        """Replies are computed on the owner's thread (queued like samples), then sent."""
        def on_query(query):
            params = {k: v for k, v in query.parameters.items()} if hasattr(query.parameters, "items") else {}

            def answer(_key, _payload, q=query, p=params):
                try:
                    q.reply(str(q.key_expr), handler(p))
                finally:
                    q.drop()
            self.inbox.put((answer, key, b""))

        qbl = self.session.declare_queryable(key, on_query)
        self._subs[id(qbl)] = qbl
        return qbl

    def query(self, key: str, parameters: dict, timeout: float = 5.0) -> bytes:
        sel = key + ("?" + ";".join(f"{k}={v}" for k, v in parameters.items()) if parameters else "")
        for reply in self.session.get(sel, timeout=timeout):
            if reply.ok is not None:
                return reply.ok.payload.to_bytes()
        raise TimeoutError(f"no reply from {key} within {timeout} s")

    def forget_publishers(self, prefix: str):
        for k in [k for k in self._pubs if k.startswith(prefix)]:
            try:
                self._pubs.pop(k).undeclare()
            except Exception:  # noqa: BLE001
                pass

    def declare_token(self, key: str):
        tok = self.session.liveliness().declare_token(key)
        self._subs[id(tok)] = tok
        return tok

    def watch_tokens(self, key: str, callback: Callable[[str, bool], None]):
        """callback(token key, alive) as liveliness tokens matching `key` come and go; run like a
        subscription's callbacks (on the owner's thread via `pump`, or directly under the lock)."""
        zenoh = self._zenoh

        def on_sample(sample, cb=callback):
            alive = sample.kind != zenoh.SampleKind.DELETE
            if self.direct:
                with self.lock:
                    cb(str(sample.key_expr), alive)
            else:
                self.inbox.put((lambda k, a, c=cb: c(k, a), str(sample.key_expr), alive))

        sub = self.session.liveliness().declare_subscriber(key, on_sample)
        self._subs[id(sub)] = sub
        return sub

    def tokens(self, key: str, timeout: float = 1.0) -> set[str]:
        return {str(r.ok.key_expr) for r in self.session.liveliness().get(key, timeout=timeout) if r.ok is not None}

    def drain(self, stop: Callable[[], bool] = lambda: False) -> int:
        """Run the callbacks already queued, waiting for none, until none is left or stop() is true."""
        n = 0
        while not stop() and self.pump(0.0):
            n += 1
        return n

    def pump(self, timeout: float) -> bool:
        """Run one queued callback on this thread; False if none came within timeout seconds."""
        try:
            cb, key, payload = self.inbox.get(timeout=timeout)
        except queue.Empty:
            return False
        with self.lock:
            cb(key, payload)
        return True
