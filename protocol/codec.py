"""msgpack codec with numpy arrays as an extension type, and the typed receipt path
(docs/architecture.md, 'Protocol').

Ext type 1 carries an array as msgpack([dtype str, shape list, raw bytes]); only plain numeric
dtypes are allowed, so a payload can never make the decoder build arbitrary objects, and the
shape must fit the bytes before anything is allocated.

`receive(payload, expected)` is how every service reads a message: one msgspec decode straight
into the message's Struct (protocol/schema.py) parses and validates in one pass; the services
then get the plain maps they read (absent optional fields stay absent). A failure raises
DecodeError (not a gazelab payload) or InvalidMessage (saying which field and why), as before.
`encode` writes maps with msgpack-python, `decode` reads one without a schema.
"""
from __future__ import annotations

import math
import re
from typing import Any

import msgpack
import msgspec
from msgspec import inspect as mi
import numpy as np

from protocol import schema
from protocol.messages import SCHEMA_VERSION, InvalidMessage, show
from protocol.errors import GazelabError

NDARRAY_EXT = 1
_ALLOWED = {s: np.dtype(s) for s in ("<f8", "<f4", "<i8", "<i4", "<u8", "<u4", "|u1", "|i1", "|b1", "<i2", "<u2")}


class DecodeError(GazelabError, ValueError):
    """Bytes that are not a gazelab payload."""


def _default(obj):
    if isinstance(obj, np.ndarray):
        arr = np.ascontiguousarray(obj)
        dt = arr.dtype.newbyteorder("<") if arr.dtype.byteorder == ">" else arr.dtype
        arr = arr.astype(dt, copy=False)
        return msgpack.ExtType(NDARRAY_EXT, msgpack.packb([dt.str, list(arr.shape), arr.tobytes()]))
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"cannot encode {type(obj).__name__}")


def _ext_hook(code, data):
    """Extension type 1 -> a numpy array (both decoders call it: bytes or memoryview)."""
    if code != NDARRAY_EXT:
        raise DecodeError(f"unknown msgpack extension type {code}")
    try:
        dtype, shape, raw = msgspec.msgpack.decode(data)
    except Exception as e:  # noqa: BLE001 - any failure here is a malformed payload
        raise DecodeError(f"malformed array extension: {e}") from None
    dt = _ALLOWED.get(dtype) if isinstance(dtype, str) else None
    if dt is None:
        raise DecodeError(f"array dtype {show(dtype)} not allowed")
    if not (isinstance(shape, list) and all(type(s) is int and s >= 0 for s in shape)):
        raise DecodeError(f"bad array shape {show(shape)}")
    if not isinstance(raw, bytes):
        raise DecodeError(f"array data must be bytes, got {type(raw).__name__}")
    if math.prod(shape) * dt.itemsize != len(raw):
        raise DecodeError(f"array of shape {shape} and dtype {dtype} does not fit {len(raw)} bytes")
    try:
        return np.frombuffer(raw, dtype=dt).reshape(shape).copy()
    except ValueError as e:                                   # e.g. more axes than numpy allows
        raise DecodeError(f"bad array shape {show(shape)}: {e}") from None


def encode(msg: dict) -> bytes:
    return msgpack.packb(msg, default=_default, use_bin_type=True)


def decode(data: bytes) -> dict:
    """Any gazelab payload as a map, without a schema (receive() is the checked path)."""
    try:
        msg = msgpack.unpackb(bytes(data), ext_hook=_ext_hook, raw=False, strict_map_key=True)
    except DecodeError:
        raise
    except Exception as e:  # noqa: BLE001
        raise DecodeError(f"not msgpack: {e}") from None
    if not isinstance(msg, dict):
        raise DecodeError(f"payload must be a map, got {type(msg).__name__}")
    return msg


# -- the typed path ---------------------------------------------------------------------------------

def _dec_hook(typ, obj):
    """Check a decoded array against its FloatArray type (schema.Particles, ...)."""
    if isinstance(typ, type) and issubclass(typ, schema.FloatArray):
        if not isinstance(obj, np.ndarray) or obj.dtype.kind != "f":
            raise ValueError("expected a float array")
        if obj.ndim != typ.ndim_ or (typ.last is not None and obj.shape[-1] != typ.last):
            ending = "" if typ.last is None else f" ending in {typ.last}"
            raise ValueError(f"expected an array of {typ.ndim_} axes{ending}, got shape {obj.shape}")
        if not np.isfinite(obj).all():
            raise ValueError("array holds non-finite values")
        return obj.view(typ)
    raise NotImplementedError(typ)


def _plain(obj):
    """to_builtins: a FloatArray view back to the plain ndarray the services read."""
    if isinstance(obj, np.ndarray):
        return obj.view(np.ndarray)
    raise TypeError(f"cannot convert {type(obj).__name__}")


_PASS = (np.ndarray, bytes, bytearray)      # left as they are in the maps handed over


def _open_paths(t, path=()):
    """Where a Struct type holds open maps (schema.Open): paths of field names, '*' for a list item."""
    if isinstance(t, mi.Metadata):
        t = t.type
    if isinstance(t, mi.DictType) and isinstance(t.value_type, mi.AnyType):
        yield path
    elif isinstance(t, mi.StructType):
        for f in t.fields:
            yield from _open_paths(f.type, path + (f.encode_name,))
    elif isinstance(t, mi.ListType):
        yield from _open_paths(t.item_type, path + ("*",))
    elif isinstance(t, mi.UnionType):
        for m in t.types:
            yield from _open_paths(m, path)


def _map_ok(x: dict) -> bool:
    """Every key of x, at any depth, is a string (recursive: the fastest walk in CPython)."""
    for k, v in x.items():
        if type(k) is not str:
            return False
        t = type(v)
        if (t is dict and not _map_ok(v)) or (t is list and not _list_ok(v)):
            return False
    return True


def _list_ok(x: list) -> bool:
    for v in x:
        t = type(v)
        if (t is dict and not _map_ok(v)) or (t is list and not _list_ok(v)):
            return False
    return True


def _bad_key(x):
    """The first map key that is not a string, at any depth of x (else None); for the error message."""
    if type(x) is dict:
        for k, v in x.items():
            if type(k) is not str:
                return (k,)
            if (bad := _bad_key(v)) is not None:
                return bad
    elif type(x) is list:
        for v in x:
            if (bad := _bad_key(v)) is not None:
                return bad
    return None


def _check_open(node, path, i, where):
    if node is None:
        return
    if i == len(path):
        bad = _bad_key(node)
        if bad is not None:
            raise InvalidMessage(f"{where}: map keys must be strings, got {show(bad[0])}")
        return
    k = path[i]
    if k == "*":
        for j, x in enumerate(node):
            _check_open(x, path, i + 1, f"{where}[{j}]")
    elif k in node:
        _check_open(node[k], path, i + 1, f"{where}.{k}")


class _Reader:
    """The decoder of one expected type (or several: a union tagged by `type`)."""

    def __init__(self, expected: tuple[str, ...]):
        types = [schema.MESSAGES[t] for t in expected]
        self.expected = expected
        # always a union tagged by `type`: a lone tagged Struct would take a map without `type`
        self.type = _union([*types, _NoMessage])
        self.decoder = msgspec.msgpack.Decoder(self.type, ext_hook=_ext_hook, dec_hook=_dec_hook)
        self.opens = {t: list(_open_paths(mi.type_info(schema.MESSAGES[t]))) for t in expected}

    def read(self, data) -> dict:
        try:
            struct = self.decoder.decode(data)
        except msgspec.ValidationError as e:
            raise _explain(decode(data), self.expected, str(e)) from None      # decode: DecodeError first
        except DecodeError:
            raise
        except Exception as e:  # noqa: BLE001 - truncated, not msgpack, nested too deep
            raise DecodeError(f"not msgpack: {e}") from None
        if type(struct) is _NoMessage:
            raise _explain(decode(data), self.expected, "")
        msg = msgspec.to_builtins(struct, builtin_types=_PASS, enc_hook=_plain)
        self._check_keys(msg)
        return msg

    def check(self, msg: dict) -> dict:
        """The same checks on a map built in this process: as the receiver would see it, if it can
        be encoded; else (an integer msgpack cannot hold, in an open map) with msgspec.convert."""
        try:
            data = encode(msg)
        except (TypeError, ValueError, OverflowError):
            try:
                msgspec.convert(msg, self.type, dec_hook=_dec_hook)
            except msgspec.ValidationError as e:
                raise _explain(msg, self.expected, str(e)) from None
            except Exception as e:  # noqa: BLE001 - convert trips on objects the wire has no form for
                raise InvalidMessage(f"{show(msg.get('type'))}: cannot be encoded: {e}") from None
            self._check_keys(msg)
            return msg
        try:
            self.read(data)
        except DecodeError as e:
            raise InvalidMessage(str(e)) from None
        return msg

    def _check_keys(self, msg: dict):
        typ = msg["type"]
        if not self.opens[typ]:
            return
        try:
            if _map_ok(msg):                                    # only open maps can hold another key
                return
            for path in self.opens[typ]:
                _check_open(msg, path, 0, typ)                  # raises, saying where
        except RecursionError:
            raise InvalidMessage(f"{typ}: maps nested too deep") from None


class _NoMessage(schema.Message, tag="\x00", kw_only=True):
    """A tag no payload may carry: it makes every expected type a tagged union (see _Reader)."""


def _union(types):
    from typing import Union
    return Union[tuple(types)]  # noqa: UP007 - built at run time


_READERS: dict[tuple[str, ...], _Reader] = {}


def _reader(expected: str | tuple[str, ...]) -> _Reader:
    key = (expected,) if isinstance(expected, str) else tuple(expected)
    reader = _READERS.get(key)
    if reader is None:
        unknown = [t for t in key if t not in schema.MESSAGES]
        if unknown:
            raise ValueError(f"no message type {', '.join(unknown)}")
        reader = _READERS[key] = _Reader(key)
    return reader


def receive(data: bytes, expected: str | tuple[str, ...]) -> dict:
    """Decode and validate a payload of the expected type(s) in one pass; the message as a map.

    Raises DecodeError (not msgpack, a bad array extension) or InvalidMessage (which field, why)."""
    return _reader(expected).read(data)


def check(msg: dict, expected: str | tuple[str, ...]) -> dict:
    """Validate a message map against the same schemas (`validate`, without its map check); returns it."""
    return _reader(expected).check(msg)


def validate(msg: Any, expected: str | tuple[str, ...]) -> dict:
    """Check a message map against its schema; returns it, or raises InvalidMessage saying what was wrong.

    For a map built or decoded in this process (checked as it is, with msgspec.convert). Received
    bytes go through codec.receive, which decodes and checks them in one pass."""
    if not isinstance(msg, dict):
        raise InvalidMessage(f"payload must be a map, got {type(msg).__name__}")
    return check(msg, expected)


# -- saying what was wrong (only on failure) -------------------------------------------------------

_AT = re.compile(r"^(?P<what>.*?)(?: - at `(?:key in )?\$(?P<path>[^`]*)`)?$", re.S)
_STEP = re.compile(r"\.([^.\[]+)|\[(\d+)\]")
_GOT = {"array": "list", "object": "map", "null": "nil", "ext": "array extension"}
_NAMES = {"str": "a string", "int": "an integer", "float": "a number", "bool": "true/false", "null": "nil",
          "array": "a list", "object": "a map", "ndarray": "an array"}


def _explain(msg: dict, expected: tuple[str, ...], error: str) -> Exception:
    """The error for a message (as a map) the typed decoder refused, worded as the services report it.

    The version and the type are checked first (a message of another version or type is
    reported as such, whatever its fields); then msgspec's error, with the field's path from the
    message type ("beliefs.landmarks[1].last_seen") and the offending value."""
    v = msg.get("v")
    if not isinstance(v, int) or isinstance(v, bool) or v != SCHEMA_VERSION:
        return InvalidMessage(f"schema version {show(v)} not supported (this build speaks v{SCHEMA_VERSION})")
    typ = msg.get("type")
    if not isinstance(typ, str) or typ not in expected:
        return InvalidMessage(f"message type {show(typ)} where {' or '.join(expected)} was expected")
    m = _AT.match(error)
    what, path = m["what"], m["path"] or ""
    steps = [s[0] or int(s[1]) for s in _STEP.findall(path)]
    where = typ + path
    value, found = msg, True
    for s in steps:
        try:
            value = value[s]
        except (KeyError, IndexError, TypeError):
            found = False
            break
    got = f", got {show(value)}" if found else ""
    if r := re.match(r"Object missing required field `(.+)`", what):
        return InvalidMessage(f"{where}.{r[1]}: missing")
    if r := re.match(r"Object contains unknown field `(.+)`", what):
        return InvalidMessage(f"{where}: unknown field(s) {show(r[1])}")
    if r := re.match(r"Expected `int` >= (-?\d+)", what):
        return InvalidMessage(f"{where}: must be >= {r[1]}{got}")
    if r := re.match(r"Expected `(?:float|int \| float)` >= (\S+)", what):
        lo = float(r[1])
        below = found and isinstance(value, (int, float)) and math.isfinite(value) and value < lo
        return InvalidMessage(f"{where}: " + (f"must be >= {r[1]}{got}" if below else f"expected a finite number{got}"))
    if re.match(r"Expected `(?:float|int \| float)`", what):
        return InvalidMessage(f"{where}: expected a finite number{got}")
    if r := re.match(r"Expected `int`, got `(\w+)`", what):
        return InvalidMessage(f"{where}: expected an integer, got {_GOT.get(r[1], r[1])}")
    if r := re.match(r"Expected `str`, got `(\w+)`", what):
        return InvalidMessage(f"{where}: expected a string, got {_GOT.get(r[1], r[1])}")
    if re.match(r"Expected `bool`", what):
        return InvalidMessage(f"{where}: expected true/false{got}")
    if r := re.match(r"Expected `array` of length <= (\d+)", what):
        return InvalidMessage(f"{where}: list longer than {r[1]}")
    if r := re.match(r"Expected `bytes` of length <= (\d+)", what):
        return InvalidMessage(f"{where}: more than {r[1]} bytes")
    if r := re.match(r"Expected `array` of length >= (\d+)", what):
        return InvalidMessage(f"{where}: list shorter than {r[1]}")
    if r := re.match(r"Expected `(array|object)`, got `(\w+)`", what):
        return InvalidMessage(f"{where}: expected a {_GOT[r[1]]}, got {_GOT.get(r[2], r[2])}")
    if r := re.match(r"Expected `([^`]+)`, got `(\w+)`$", what):
        wanted = " or ".join(_NAMES.get(w.strip(), w.strip()) for w in r[1].split("|"))
        return InvalidMessage(f"{where}: expected {wanted}, got {_GOT.get(r[2], r[2])}")
    if re.match(r"Invalid enum value", what):
        choices = _choices(schema.MESSAGES[typ], steps)
        return InvalidMessage(f"{where}: {show(value) if found else 'value'} is not one of {', '.join(map(str, choices))}")
    return InvalidMessage(f"{where}: {what[:1].lower()}{what[1:]}")


def _choices(t: Any, steps) -> tuple:
    """The allowed values of the enum at a path of a Struct type (for the error message)."""

    def walk(node, steps):
        if isinstance(node, mi.Metadata):
            return walk(node.type, steps)
        if isinstance(node, mi.UnionType):
            return next((c for m in node.types if (c := walk(m, steps))), ())
        if not steps:
            return tuple(node.values) if isinstance(node, mi.LiteralType) else ()
        s, rest = steps[0], steps[1:]
        if isinstance(s, int) and isinstance(node, mi.ListType):
            return walk(node.item_type, rest)
        if isinstance(s, str) and isinstance(node, mi.StructType):
            return next((walk(f.type, rest) for f in node.fields if f.encode_name == s), ())
        return ()
    return walk(mi.type_info(t), list(steps))


def check_part(obj: Any, part: str) -> None:
    """Check a map (or a list of maps) meant for one part of a message (a schema.Part's name, e.g.
    "ArmResult", "Camera", "WorldEvent", "Truth") as a receiver would; InvalidMessage says which
    field and why. The driver runtime checks what a robot returns before it is sent."""
    typ = getattr(schema, part)
    try:
        msgspec.convert(_builtin(obj), list[typ] if isinstance(obj, (list, tuple)) else typ, dec_hook=_dec_hook)
    except msgspec.ValidationError as e:
        m = _AT.match(str(e))
        what, path = (m.group("what"), m.group("path")) if m else (str(e), "")
        raise InvalidMessage(f"{path.lstrip('.') or part}: {what}") from None
    except Exception as e:  # noqa: BLE001 - convert trips on objects the wire has no form for
        raise InvalidMessage(f"{part}: cannot be encoded: {e}") from None


def _builtin(x):
    """numpy scalars and arrays as the Python numbers and lists the wire carries them as."""
    if isinstance(x, dict):
        return {k: _builtin(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_builtin(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    return x
