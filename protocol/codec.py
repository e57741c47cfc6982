"""msgpack codec with numpy arrays as an extension type (docs/architecture.md, 'Protocol').

Ext type 1 carries an array as msgpack([dtype str, shape list, raw bytes]); only plain numeric
dtypes are allowed, so a payload can never make the decoder build arbitrary objects.
"""
from __future__ import annotations

import math

import msgpack
import numpy as np

from protocol.messages import show

NDARRAY_EXT = 1
_ALLOWED = {s: np.dtype(s) for s in ("<f8", "<f4", "<i8", "<i4", "<u8", "<u4", "|u1", "|i1", "|b1", "<i2", "<u2")}


class DecodeError(ValueError):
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
    if code != NDARRAY_EXT:
        raise DecodeError(f"unknown msgpack extension type {code}")
    try:
        dtype, shape, raw = msgpack.unpackb(data)
    except Exception as e:  # noqa: BLE001 - any failure here is a malformed payload
        raise DecodeError(f"malformed array extension: {e}") from None
    dt = _ALLOWED.get(dtype) if isinstance(dtype, str) else None
    if dt is None:
        raise DecodeError(f"array dtype {show(dtype)} not allowed")
    if not (isinstance(shape, list) and all(isinstance(s, int) and s >= 0 for s in shape)):
        raise DecodeError(f"bad array shape {show(shape)}")
    if not isinstance(raw, bytes):
        raise DecodeError(f"array data must be bytes, got {type(raw).__name__}")
    if math.prod(shape) * dt.itemsize != len(raw):
        raise DecodeError(f"array of shape {shape} and dtype {dtype} does not fit {len(raw)} bytes")
    return np.frombuffer(raw, dtype=dt).reshape(shape).copy()


def encode(msg: dict) -> bytes:
    return msgpack.packb(msg, default=_default, use_bin_type=True)


def decode(data: bytes) -> dict:
    try:
        msg = msgpack.unpackb(bytes(data), ext_hook=_ext_hook, raw=False, strict_map_key=True)
    except DecodeError:
        raise
    except Exception as e:  # noqa: BLE001
        raise DecodeError(f"not msgpack: {e}") from None
    if not isinstance(msg, dict):
        raise DecodeError(f"payload must be a map, got {type(msg).__name__}")
    return msg
