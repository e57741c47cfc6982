"""Two buses with one interface: `LocalBus` (all services in one process) and `ZenohBus`.

A bus moves bytes between keys. `subscribe(key, callback)` with callback(key, payload);
`publish(key, payload)`. The local bus queues messages and delivers them in order when
`drain()` runs; the Zenoh bus delivers from Zenoh's threads into a queue that the owning
process's main loop drains, so every service handles one message at a time on one thread.
"""
from __future__ import annotations

import queue
from collections import defaultdict, deque
from typing import Callable

Callback = Callable[[str, bytes], None]


class LocalBus:
    """In-process bus: FIFO delivery, exact keys, no threads."""

    def __init__(self):
        self._subs: dict[str, list[Callback]] = defaultdict(list)
        self._queue: deque[tuple[str, bytes]] = deque()

    def subscribe(self, key: str, callback: Callback):
        self._subs[key].append(callback)
        return (key, callback)

    def unsubscribe(self, handle):
        key, cb = handle
        if cb in self._subs.get(key, []):
            self._subs[key].remove(cb)

    def publish(self, key: str, payload: bytes):
        self._queue.append((key, payload))

    def drain(self, stop: Callable[[], bool] = lambda: False) -> int:
        """Deliver queued messages (and those they cause) until none are left or stop() is true."""
        n = 0
        while self._queue and not stop():
            key, payload = self._queue.popleft()
            for cb in list(self._subs.get(key, ())):
                cb(key, payload)
            n += 1
        return n


def zenoh_config(connect: str | None = None, listen: str | None = None, mode: str = "client",
                 lease_ms: int | None = None):
    """A Zenoh config: clients wait for their router forever (connect.timeout_ms = -1)."""
    import json

    import zenoh

    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps([connect]))
        if mode == "client":
            conf.insert_json5("connect/timeout_ms", "-1")
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps([listen]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    if lease_ms is not None:
        conf.insert_json5("transport/link/tx/lease", str(int(lease_ms)))
        conf.insert_json5("transport/link/tx/keep_alive", "4")
    return conf


class ZenohBus:
    """Zenoh transport. Callbacks run on the owner's thread via `inbox` (see `pump`)."""

    def __init__(self, session):
        import zenoh

        self._zenoh = zenoh
        self.session = session
        self.inbox: "queue.Queue[tuple[Callback, str, bytes]]" = queue.Queue()
        self._pubs: dict[str, object] = {}
        self._subs: dict[int, object] = {}

    def subscribe(self, key: str, callback: Callback):
        def on_sample(sample, cb=callback):
            self.inbox.put((cb, str(sample.key_expr), sample.payload.to_bytes()))

        sub = self.session.declare_subscriber(key, on_sample)
        self._subs[id(sub)] = sub
        return sub

    def unsubscribe(self, handle):
        self._subs.pop(id(handle), None)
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

    def forget_publishers(self, prefix: str):
        for k in [k for k in self._pubs if k.startswith(prefix)]:
            try:
                self._pubs.pop(k).undeclare()
            except Exception:  # noqa: BLE001
                pass

    def pump(self, timeout: float) -> bool:
        """Run one queued callback on this thread; False if none came within timeout seconds."""
        try:
            cb, key, payload = self.inbox.get(timeout=timeout)
        except queue.Empty:
            return False
        cb(key, payload)
        return True
