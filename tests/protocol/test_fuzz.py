"""Fuzzing the receipt path of every service: codec.decode, messages.validate, Service._dispatcher.

Inputs: random bytes, truncated and bit-flipped valid payloads of every message type, wrong types
in every field, NaN/inf, huge lists and strings, deep nesting, array extensions with lying
shapes/dtypes, and a few oversized payloads. No exception may escape the dispatcher, every input
known to be invalid must be counted as rejected (and reported on @errors), and a mutation that
happens to stay valid must reach the handler instead; nothing may make decode allocate much more
than the payload's own size.
"""
from __future__ import annotations

import copy
import tracemalloc

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from protocol.codec import DecodeError, decode, encode, validate
from protocol.config import TrialConfig
from protocol.messages import SCHEMAS, InvalidMessage, make
from services.runtime.service import Service
from tests.samples import BELIEF, CAMERA, EVENT, TYPES, VALID, paths, set_path  # noqa: F401 - the samples the tests vary



def test_every_message_type_has_a_valid_sample():
    assert set(VALID) == set(SCHEMAS)
    for typ, msg in VALID.items():
        validate(decode(encode(msg)), typ)


class Recorder:
    """A bus that only counts what the service publishes (the @errors reports)."""

    def __init__(self):
        self.errors = 0
        self.last = None

    def publish(self, key, payload):
        self.errors += 1
        self.last = payload


class Sink(Service):
    name = "fuzz"

    def __init__(self):
        super().__init__("fuzz", TrialConfig(seed=1), Recorder())
        self.accepted = 0

    def dispatcher(self, typ):
        def handler(msg):
            self.accepted += 1
        return self._dispatcher(typ, handler)


@pytest.fixture(scope="module")
def sink():
    return Sink()


def feed(sink, dispatch, payload, invalid: bool | None):
    """Dispatch one payload; check it was counted exactly once, as rejected if it must be."""
    r, a, e = sink.rejected, sink.accepted, sink.bus.errors
    dispatch("gazelab/fuzz/in", payload)          # an exception escaping here fails the test
    assert sink.failed is None
    dr, da = sink.rejected - r, sink.accepted - a
    assert dr + da == 1 and sink.bus.errors - e == dr
    if invalid is True:
        assert dr == 1, f"an invalid payload was accepted: {payload[:200]!r}"
    elif invalid is False:
        assert da == 1, "a valid payload was rejected"
    return dr


# -- structured corruptions: wrong types in every field ------------------------------------
BAD_VALUES = [None, True, -1, 2**63, -2**63, 1.5, float("nan"), float("inf"), -float("inf"), "", "x" * 100_000,
              b"\x00\xff", [], [1] * 20_000, {}, {"a": 1}, [[[[[]]]]], np.zeros((2, 2)), np.array([np.nan, 1.0]),
              np.zeros(3, dtype=np.int64)]


def _is_valid(msg, typ) -> bool:
    try:
        validate(decode(encode(msg)), typ)
        return True
    except (DecodeError, InvalidMessage):
        return False


def test_wrong_types_in_every_field_are_rejected(sink):
    """Each field of each message type, replaced by each bad value: validation decides, the count agrees.

    A replacement the schema allows (null in an optional field, any map in an open one) is accepted;
    one it does not is rejected. The field 'v', 'type', every enum and number must reject nearly all."""
    n = rejected = 0
    for typ in TYPES:
        dispatch = sink.dispatcher(typ)
        for path in paths(VALID[typ]):
            for bad in BAD_VALUES:
                msg = set_path(VALID[typ], path, bad)
                n += 1
                rejected += feed(sink, dispatch, encode(msg), invalid=not _is_valid(msg, typ))
            # also a missing field
            m = copy.deepcopy(VALID[typ])
            node = m
            for p in path[:-1]:
                node = node[p]
            if isinstance(node, dict):
                del node[path[-1]]
                n += 1
                rejected += feed(sink, dispatch, encode(m), invalid=not _is_valid(m, typ))
    assert n > 3000 and rejected > 0.8 * n


OPEN_MAPS = {"config", "summary", "data", "values"}     # schema `anymap`: any content is the receiver's business


def test_nan_and_inf_in_every_number_are_rejected(sink):
    for typ in TYPES:
        dispatch = sink.dispatcher(typ)
        for path in paths(VALID[typ]):
            if OPEN_MAPS & set(path):
                continue
            leaf = VALID[typ]
            for p in path:
                leaf = leaf[p]
            if isinstance(leaf, float):
                for bad in (float("nan"), float("inf"), -float("inf")):
                    feed(sink, dispatch, encode(set_path(VALID[typ], path, bad)), invalid=True)
            if isinstance(leaf, np.ndarray):
                arr = leaf.copy()
                arr.flat[0] = np.nan
                feed(sink, dispatch, encode(set_path(VALID[typ], path, arr)), invalid=True)


def _ext(dtype, shape, raw):
    return msgpack.ExtType(1, msgpack.packb([dtype, shape, raw]))


LYING_ARRAYS = [
    _ext("<f8", [2**40, 2**20], b"\0" * 16),         # claims 8 PB
    _ext("<f8", [10**7, 2], b"\0" * 16),             # claims 160 MB: allocating it first would show in the peak
    _ext("<f8", [2**62, 2**62], b""),                 # product overflows int64
    _ext("<f8", [0] * 100, b""),                      # more axes than numpy allows
    _ext("<f8", [10, 2], b"\0" * 8),                  # too short
    _ext("<f8", [1, 2], b"\0" * 800),                 # too long
    _ext("<f8", [1.5, 2], b"\0" * 24),                # float axis
    _ext("<f8", [True, 2], b"\0" * 16),               # bool axis
    _ext("<f8", "5", b"\0" * 40),                     # shape not a list
    _ext("|O", [1], b"\0" * 8),                       # object dtype
    _ext("<U4", [1], b"\0" * 16),                     # unicode dtype
    _ext("V8", [1], b"\0" * 8),                       # void dtype
    _ext(">f8", [1], b"\0" * 8),                      # big-endian: not on the list
    _ext("<f8", [1], "\0" * 8),                       # text, not bytes
    msgpack.ExtType(1, msgpack.packb(["<f8", [1]])),  # two items
    msgpack.ExtType(1, b"\xc1"),                      # not msgpack inside
    msgpack.ExtType(1, b""),
    msgpack.ExtType(2, b"x"),                         # unknown extension
    msgpack.Timestamp(1, 0),                          # msgpack's timestamp extension (-1)
    _ext("<i8", [5, 2], b"\0" * 80),                  # an integer array where floats are needed
    _ext("|b1", [5, 2], b"\0" * 10),                  # a bool array
    _ext("<f8", [5, 3], b"\0" * 120),                 # the wrong last axis
    _ext("<f8", [10], b"\0" * 80),                    # one axis
]


def test_lying_array_extensions_are_rejected_before_allocating(sink):
    dispatch = sink.dispatcher("beliefs")
    for ext in LYING_ARRAYS:
        msg = copy.deepcopy(VALID["beliefs"])
        msg["landmarks"][0]["particles"] = ext
        payload = msgpack.packb(msg, use_bin_type=True)
        tracemalloc.start()
        feed(sink, dispatch, payload, invalid=True)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        assert peak < 64 * len(payload) + 1_000_000, f"{ext}: decode allocated {peak} bytes for {len(payload)}"


def test_deep_nesting_and_huge_containers_are_rejected(sink):
    dispatch = sink.dispatcher("summary")
    deep = b"\x91" * 100_000 + b"\xc0"                       # [[[[...]]]] 100 000 deep
    deep_map = b"\x81\xa1a" * 100_000 + b"\xc0"              # {"a": {"a": ...}}
    feed(sink, dispatch, deep, invalid=True)
    feed(sink, dispatch, deep_map, invalid=True)
    feed(sink, dispatch, msgpack.packb({"v": 2, "type": "summary", "summary": 1, "pad": [[1]] * 200_000}), invalid=True)
    # headers that promise more items or bytes than the payload holds must not allocate them
    for header in (b"\xdd\xff\xff\xff\xff", b"\xdf\xff\xff\xff\xff", b"\xc6\xff\xff\xff\xff", b"\xdb\xff\xff\xff\xff",
                   b"\xc9\xff\xff\xff\xff\x01"):
        tracemalloc.start()
        feed(sink, dispatch, header + b"\0" * 16, invalid=True)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        assert peak < 1_000_000
    dispatch = sink.dispatcher("log")
    too_many = make("log", records=[VALID["log"]["records"][0]] * 1025)
    feed(sink, dispatch, encode(too_many), invalid=True)


def test_oversized_payloads_are_rejected(sink):
    """A few 64 MB payloads: a string, a binary, an array; counted and rejected, no copy explosion."""
    big = 64 * 2**20
    dispatch = sink.dispatcher("beliefs")
    lm = dict(BELIEF, particles=np.zeros((big // 16, 2)))           # 64 MB of particles ...
    feed(sink, dispatch, encode(make("beliefs", **{**VALID["beliefs"], "landmarks": [lm], "v": 1})), invalid=True)
    feed(sink, dispatch, encode({**VALID["beliefs"], "seq": "x" * big}), invalid=True)
    feed(sink, dispatch, encode({**VALID["beliefs"], "t": b"\0" * big}), invalid=True)
    assert len(sink.bus.last) < 10_000, "the error report repeats the oversized input"


# -- hypothesis: structured mutation --------------------------------------------------------
_leaf = st.one_of(st.none(), st.booleans(), st.integers(-2**63, 2**64 - 1), st.floats(allow_nan=True),
                  st.text(max_size=20), st.binary(max_size=20))
_values = st.recursive(_leaf, lambda inner: st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=8), inner, max_size=5),
                       max_leaves=20)


@st.composite
def mutated(draw):
    typ = draw(st.sampled_from(TYPES))
    msg = VALID[typ]
    where = list(paths(msg))
    for _ in range(draw(st.integers(1, 3))):
        path = draw(st.sampled_from(where))
        try:
            msg = set_path(msg, path, draw(_values))
        except (KeyError, IndexError, TypeError):
            pass                                  # an earlier mutation removed the path
    return typ, msg


@pytest.mark.slow     # among the longest of the suite: in `make test-slow` (docs/architecture.md, 'Tests')
@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mutated())
def test_structured_mutations_are_counted(case):
    typ, msg = case
    sink = Sink()
    feed(sink, sink.dispatcher(typ), encode(msg), invalid=not _is_valid(msg, typ))


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(TYPES), st.data())
def test_truncations_and_bit_flips_are_counted(typ, data):
    payload = bytearray(encode(VALID[typ]))
    cut = data.draw(st.integers(0, len(payload) - 1))
    sink = Sink()
    feed(sink, sink.dispatcher(typ), bytes(payload[:cut]), invalid=True)      # every truncation is invalid
    for i in data.draw(st.lists(st.integers(0, len(payload) * 8 - 1), min_size=1, max_size=4)):
        payload[i // 8] ^= 1 << (i % 8)
    feed(sink, sink.dispatcher(typ), bytes(payload), invalid=None)


# -- the bulk: a seeded generator ------------------------------------------------------------
def _bulk(n: int, seed: int):
    """n inputs: a third random bytes, a third truncated valid payloads, a third bit-flipped ones."""
    rng = np.random.default_rng(seed)
    sink = Sink()
    dispatchers = {t: sink.dispatcher(t) for t in TYPES}
    valid = {t: encode(VALID[t]) for t in TYPES}
    known_bad = 0
    for i in range(n):
        typ = TYPES[i % len(TYPES)]
        good = valid[typ]
        kind = i % 3
        if kind == 0:
            payload = rng.bytes(int(rng.integers(0, 256)))
            known_bad += feed(sink, dispatchers[typ], payload, invalid=None)
        elif kind == 1:
            payload = good[:int(rng.integers(0, len(good)))]
            known_bad += feed(sink, dispatchers[typ], payload, invalid=True)
        else:
            buf = np.frombuffer(good, dtype=np.uint8).copy()
            bits = rng.integers(0, len(good) * 8, size=int(rng.integers(1, 9)))
            np.bitwise_xor.at(buf, bits // 8, (1 << (bits % 8)).astype(np.uint8))
            feed(sink, dispatchers[typ], buf.tobytes(), invalid=None)
    assert sink.rejected + sink.accepted == n
    assert sink.bus.errors == sink.rejected
    return sink


@pytest.mark.slow     # among the longest of the suite: in `make test-slow` (docs/architecture.md, 'Tests')
def test_bulk_fuzz_1e5():
    """10^5 inputs (about 3 s): every one counted, every truncation rejected."""
    sink = _bulk(100_000, seed=11)
    assert sink.rejected > 0.9 * 100_000
