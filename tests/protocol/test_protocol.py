"""Codec round trip and rejection of malformed payloads (docs/architecture.md, 'Protocol')."""
import msgpack
import numpy as np
import pytest

from protocol import keys
from protocol.codec import DecodeError, decode, encode, receive, validate
from protocol.config import ConfigError, TrialConfig, parse_fov
from protocol.messages import InvalidMessage, make


def beliefs_msg(**over):
    m = make("beliefs", seq=3, t=1.5, frame=True, acting=["left"], arm_results=[], commands={"left": 2, "right": -1}, landmarks=[
        {"id": "obj-1", "kind": "object", "particles": np.arange(10.0).reshape(5, 2), "last_seen": 1.0}])
    m.update(over)
    return m


def test_codec_round_trips_numpy_arrays_bit_for_bit():
    arr = np.random.default_rng(0).normal(size=(300, 2))
    out = decode(encode({"a": arr, "b": np.int64(3), "c": [1.5, "x"], "d": arr.astype(np.float32)}))
    assert out["a"].dtype == np.float64 and np.array_equal(out["a"], arr)
    assert out["b"] == 3 and out["c"] == [1.5, "x"]
    assert out["d"].dtype == np.float32


def test_codec_round_trips_big_endian_arrays_as_values():
    arr = np.arange(6, dtype=">f8").reshape(3, 2)
    assert np.array_equal(decode(encode({"a": arr}))["a"], arr)


@pytest.mark.parametrize("payload", [
    b"\xc1", b"", msgpack.packb([1, 2, 3]),
    msgpack.packb({"a": msgpack.ExtType(1, msgpack.packb(["<f8", [10], b"\0" * 8]))}),   # wrong size
    msgpack.packb({"a": msgpack.ExtType(1, msgpack.packb(["|O", [1], b"\0" * 8]))}),     # object dtype
    msgpack.packb({"a": msgpack.ExtType(9, b"zz")}),                                       # unknown ext
    msgpack.packb({"a": msgpack.ExtType(1, msgpack.packb(["<f8", [1], "\0" * 8]))}),    # text, not bytes
    msgpack.packb({"a": msgpack.ExtType(1, msgpack.packb(["<f8", [-1], b""]))}),         # negative axis
    msgpack.packb({"a": msgpack.ExtType(1, msgpack.packb([8, [1], b"\0" * 8]))}),          # dtype not a string
])
def test_decode_rejects_malformed_bytes(payload):
    with pytest.raises(DecodeError):
        decode(payload)


def test_valid_message_passes_validation():
    assert validate(decode(encode(beliefs_msg())), "beliefs")["seq"] == 3


@pytest.mark.parametrize("over, why", [
    ({"v": 99}, "schema version"),
    ({"type": "frame"}, "where beliefs was expected"),
    ({"seq": -1}, "must be >= 0"),
    ({"seq": "3"}, "expected an integer"),
    ({"t": float("nan")}, "finite"),
    ({"extra": 1}, "unknown field"),
    ({"landmarks": [{"id": "obj-1", "kind": "cup", "particles": np.zeros((3, 2)), "last_seen": 0.0}]}, "not one of"),
    ({"landmarks": [{"id": "obj-1", "kind": "object", "particles": np.zeros((3, 3)), "last_seen": 0.0}]}, "ending in 2"),
    ({"landmarks": [{"id": "obj-1", "kind": "object", "particles": np.full((3, 2), np.inf), "last_seen": 0.0}]}, "non-finite"),
])
def test_validation_says_what_was_wrong(over, why):
    with pytest.raises(InvalidMessage, match=why):
        validate(decode(encode(beliefs_msg(**over))), "beliefs")


def test_missing_field_is_named():
    m = beliefs_msg()
    del m["t"]
    with pytest.raises(InvalidMessage, match=r"beliefs\.t: missing"):
        validate(m, "beliefs")


def test_a_bad_field_deep_in_a_message_is_named_by_its_path():
    m = beliefs_msg(landmarks=[{"id": "obj-1", "kind": "object", "particles": np.zeros((3, 2)), "last_seen": 0.0},
                               {"id": "obj-2", "kind": "object", "particles": np.zeros((3, 2)), "last_seen": "x"}])
    with pytest.raises(InvalidMessage, match=r"^beliefs\.landmarks\[1\]\.last_seen: expected a finite number"):
        validate(decode(encode(m)), "beliefs")


def test_keys_keep_trials_apart_and_refuse_wildcards():
    assert keys.sim_event("t1", "arm+left") != keys.sim_event("t2", "arm+left")
    assert keys.event_tag(True, ["left", "right"]) == "frame+left+right"
    assert keys.arm_command("t1", "left") == "gazelab/t1/arm/left/command"
    with pytest.raises(ValueError):
        keys.sim_event("a/b", "arm")
    with pytest.raises(ValueError):
        keys.sim_event("*", "arm")


@pytest.mark.parametrize("bad", [dict(strategy="nope"), dict(task="x"), dict(threshold_cm=0),
                                 dict(threshold_cm=-1), dict(duration_s=0), dict(fov=(0, 40)), dict(noise=0)])
def test_trial_config_rejects_bad_settings(bad):
    with pytest.raises(ConfigError):
        TrialConfig(**bad)


def test_fov_parsing():
    assert parse_fov("60x40") == (60.0, 40.0)
    for bad in ("0x40", "60", "axb", "60x200"):
        with pytest.raises(ConfigError):
            parse_fov(bad)


def test_component_generators_are_seeded_and_distinct():
    c = TrialConfig(seed=5)
    assert c.rng("memory").random() == TrialConfig(seed=5).rng("memory").random()
    assert c.rng("memory").random() != c.rng("gaze").random()
    assert TrialConfig(seed=6).rng("memory").random() != c.rng("memory").random()


def test_a_message_without_its_type_is_rejected():
    # found while deriving the JSON Schema: a lone tagged Struct took a map without `type`
    m = beliefs_msg()
    del m["type"]
    with pytest.raises(InvalidMessage, match="message type None where beliefs was expected"):
        validate(m, "beliefs")
    with pytest.raises(InvalidMessage, match="schema version"):        # the version is checked first
        validate({k: v for k, v in m.items() if k != "v"}, "beliefs")
    with pytest.raises(InvalidMessage, match="where beliefs was expected"):  # nor a type no message has
        receive(encode(make("\x00")), "beliefs")


def test_open_maps_take_string_keys_only_at_every_depth():
    rec = {"seq": 0, "t": 0.0, "source": "trial", "kind": "start", "data": {"a": [{"b": 1}]}}
    assert receive(encode(make("log", records=[rec])), "log")["records"][0]["data"] == {"a": [{"b": 1}]}
    rec["data"] = {"a": [{1: 1}]}
    with pytest.raises((InvalidMessage, DecodeError), match="log.records"):
        receive(msgpack.packb(make("log", records=[rec])), "log")


def test_received_maps_keep_absent_fields_absent_and_integers_integers():
    m = make("gaze_command", seq=2, target=[0, 1, 0.5], landmark=None, strategy="rug")
    got = receive(encode(m), "gaze_command")
    assert got == m and "search" not in got and got["landmark"] is None
    assert [type(x) for x in got["target"]] == [int, int, float]
    arr = decode(encode(beliefs_msg()))["landmarks"][0]["particles"]
    assert type(receive(encode(beliefs_msg()), "beliefs")["landmarks"][0]["particles"]) is np.ndarray is type(arr)
