"""The wire contract of gazelab: key expressions, message schemas, codec (docs/architecture.md, 'Protocol').

This package is the only place a key or a field is spelled. `PROTOCOL.md` beside it documents
the same for someone writing a robot driver in another language.
"""
from protocol.codec import decode, encode, validate  # noqa: F401
from protocol.messages import SCHEMA_VERSION, InvalidMessage  # noqa: F401
