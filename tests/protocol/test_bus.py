"""The bus interface: both buses declare it, and the local bus matches keys as Zenoh does."""
import inspect

import pytest
import zenoh

from protocol import keys
from services.runtime.bus import Bus, LocalBus, ZenohBus, key_matches

T = "t1"
# (subscription, published key, does Zenoh deliver it)
TABLE = [
    (keys.sim_event(T, keys.frame_tags()), keys.sim_event(T, "frame"), True),
    (keys.sim_event(T, keys.frame_tags()), keys.sim_event(T, "frame+left"), True),
    (keys.sim_event(T, keys.frame_tags()), keys.sim_event(T, "arm+left"), False),
    (keys.sim_event(T, keys.arm_event_tags()), keys.sim_event(T, "arm+left+right"), True),
    (keys.sim_event(T, keys.arm_tags("left")), keys.sim_event(T, "frame+left"), True),
    (keys.sim_event(T, keys.arm_tags("left")), keys.sim_event(T, "arm+right+left"), True),
    (keys.sim_event(T, keys.arm_tags("left")), keys.sim_event(T, "arm+right"), False),
    (keys.sim_event(T, keys.any_tag()), keys.sim_event(T, "arm"), True),
    (keys.beliefs(T, keys.frame_tags()), keys.beliefs(T, "frame+right"), True),
    (keys.beliefs(T, keys.frame_tags()), keys.beliefs("t2", "frame+right"), False),   # another trial
    ("gazelab/**", keys.sim_log(T), True),
    ("gazelab/**", "gazelab", True),                   # ** also matches no chunk at all
    ("gazelab/*", keys.sim_log(T), False),             # * is exactly one chunk
    ("gazelab/*/sim/*", keys.sim_log(T), True),
    # '@' chunks are verbatim: no wildcard matches them, only the same chunk written out
    ("gazelab/**", keys.errors(T, "sim"), False),
    ("gazelab/**", keys.ready(T, "memory"), False),
    ("gazelab/*/*", keys.errors(T, "sim"), False),
    ("gazelab/*/@errors", keys.errors(T, "sim"), False),
    (keys.errors_all(T), keys.errors(T, "sim"), True),
    (keys.ready_all(T), keys.ready(T, "memory"), True),
    (f"{keys.trial(T)}/@ready/**", keys.ready(T, "memory"), True),
    (keys.workers(), keys.worker_token("sim", "w1"), True),
    ("gazelab/**", keys.worker_token("sim", "w1"), False),
    ("gazelab/@workers/**", keys.worker_assign("sim", "w1"), True),
]


@pytest.mark.parametrize("sub,key,expected", TABLE)
def test_local_matching_agrees_with_zenoh_key_expressions(sub, key, expected):
    assert zenoh.KeyExpr(sub).intersects(zenoh.KeyExpr(key)) is expected
    assert key_matches(sub, key) is expected
    bus, got = LocalBus(), []
    bus.subscribe(sub, lambda k, p: got.append((k, p)))
    bus.publish(key, b"x")
    bus.drain()
    assert got == ([(key, b"x")] if expected else [])


def test_local_bus_refuses_a_key_expression_zenoh_refuses():
    with pytest.raises(zenoh.ZError):
        LocalBus().subscribe("gazelab//sim", lambda k, p: None)


def test_a_route_is_recomputed_when_a_subscription_is_added_or_removed():
    bus, got = LocalBus(), []
    bus.publish(keys.sim_log(T), b"1")
    bus.drain()                                   # routed to nobody, and that route is cached
    h = bus.subscribe("gazelab/*/sim/log", lambda k, p: got.append(p))
    bus.publish(keys.sim_log(T), b"2")
    bus.drain()
    bus.unsubscribe(h)
    bus.publish(keys.sim_log(T), b"3")
    bus.drain()
    assert got == [b"2"]


@pytest.mark.parametrize("cls", [LocalBus, ZenohBus])
def test_both_buses_implement_the_declared_interface(cls):
    assert issubclass(cls, Bus)
    for name, proto in inspect.getmembers(Bus, inspect.isfunction):
        if name.startswith("_"):
            continue
        impl = getattr(cls, name)
        params = [p for p in inspect.signature(proto).parameters.values()]
        got = inspect.signature(impl).parameters
        for p in params:                          # every parameter of the interface is accepted
            assert p.name in got, (cls.__name__, name, p.name)
        extra = [q for n, q in got.items() if n not in {p.name for p in params}]
        assert all(q.default is not inspect.Parameter.empty for q in extra), (cls.__name__, name, extra)


def test_local_pump_runs_one_message_and_says_when_none_is_left():
    bus, got = LocalBus(), []
    bus.subscribe("a/b", lambda k, p: (got.append(p), p == b"1" and bus.publish("a/b", b"3")))
    bus.publish("a/b", b"1")
    bus.publish("a/b", b"2")
    assert bus.pump(0.1) and got == [b"1"]
    while bus.pump(0.1):
        pass
    assert got == [b"1", b"2", b"3"] and bus.pump(0.0) is False


def test_both_buses_deliver_the_same_messages_over_a_real_zenoh_session():
    from services.runtime.bus import zenoh_config

    with zenoh.open(zenoh_config(listen="tcp/127.0.0.1:0")) as session:
        buses = {"local": LocalBus(), "zenoh": ZenohBus(session)}
        got = {name: [] for name in buses}
        for name, bus in buses.items():
            for sub, _key, _ in TABLE[10:18]:
                bus.subscribe(sub, lambda k, p, n=name, s=sub: got[n].append((s, k)))
        for name, bus in buses.items():
            for _sub, key, _ in TABLE[10:18]:
                bus.publish(key, b"x")
            for _ in range(200):
                if not bus.pump(0.05) and (name == "local" or len(got[name]) >= len(got["local"])):
                    break
        assert sorted(got["zenoh"]) == sorted(got["local"])
        assert len(got["local"]) > 0


# -- one behaviour, both buses ----------------------------------------------------------------

@pytest.fixture(scope="module")
def zenoh_session():
    from services.runtime.bus import zenoh_config

    with zenoh.open(zenoh_config(listen="tcp/127.0.0.1:0")) as session:
        yield session


@pytest.fixture(params=["local", "zenoh"])
def bus(request, zenoh_session):
    return LocalBus() if request.param == "local" else ZenohBus(zenoh_session)


def _settle(bus, done, within_s: float = 5.0):
    """Pump until done() holds (the Zenoh bus delivers from its own threads, a moment later)."""
    import time
    deadline = time.monotonic() + within_s
    while not done() and time.monotonic() < deadline:
        bus.pump(0.05)
    return done()


def test_a_bus_delivers_in_order_and_drain_runs_what_is_pending(bus):
    got = []
    h = bus.subscribe("tbus/a/*", lambda k, p: got.append((k, p)))
    for i in range(5):
        bus.publish(f"tbus/a/{i % 2}", bytes([i]))
    assert _settle(bus, lambda: len(got) == 5)
    assert got == [(f"tbus/a/{i % 2}", bytes([i])) for i in range(5)]
    assert bus.drain() == 0                       # nothing left: drain waits for nothing
    bus.unsubscribe(h)
    bus.publish("tbus/a/0", b"late")
    _settle(bus, lambda: False, within_s=0.3)
    assert len(got) == 5


def test_a_bus_tells_who_is_alive_through_tokens(bus):
    seen = []
    w = bus.watch_tokens("tbus/@workers/**", lambda k, alive: seen.append((k, alive)))
    tok = bus.declare_token("tbus/@workers/sim/w1")
    assert _settle(bus, lambda: ("tbus/@workers/sim/w1", True) in seen)
    assert bus.tokens("tbus/@workers/*/*") == {"tbus/@workers/sim/w1"}
    assert bus.tokens("tbus/@workers/arm/*") == set()
    bus.unsubscribe(tok)
    assert _settle(bus, lambda: ("tbus/@workers/sim/w1", False) in seen)
    assert bus.tokens("tbus/@workers/**") == set()
    bus.unsubscribe(w)
    bus.declare_token("tbus/@workers/sim/w2")     # nobody watches any more
    _settle(bus, lambda: False, within_s=0.3)
    assert seen == [("tbus/@workers/sim/w1", True), ("tbus/@workers/sim/w1", False)]
