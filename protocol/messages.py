"""Messages: making them, checking them, and what a rejection says (docs/architecture.md,
'Protocol'; documented in PROTOCOL.md).

Every payload is a map with `v` (the schema version) and `type`. The schemas themselves are the
typed definitions of protocol/schema.py; a received payload is decoded and checked against them
in one pass by `protocol.codec.receive`; `protocol.codec.validate(msg, expected_type)` checks a
map built or decoded here the same way and raises `InvalidMessage` saying what was wrong; services
count and report what fails, and go on.
"""
from __future__ import annotations

import reprlib
from protocol.errors import GazelabError

from protocol.schema import (  # noqa: F401 - the names the services spell
    ACTIONS,
    ARM_POSITIONS,
    ARMS,
    BELIEF_ECHO,
    EVENT_FIELDS,
    HAND_STATUS,
    KINDS,
    MESSAGES,
    SCHEMA_VERSION,
    TABLE_STATUS,
    TARGET_STATUS,
    WORLD_KINDS,
)

# message type -> its Struct (protocol/schema.py)
SCHEMAS = MESSAGES


class InvalidMessage(GazelabError, ValueError):
    """A payload that does not match its schema; str() says which field and why."""


_SHOW = reprlib.Repr()
_SHOW.maxstring = _SHOW.maxother = 60


def show(x) -> str:
    """A bounded repr for error messages: a 64 MB field must not make a 256 MB report."""
    if isinstance(x, (bytes, bytearray)) and len(x) > 60:     # reprlib would repr it whole first
        return f"{x[:60]!r}..."
    return _SHOW.repr(x)


def make(type_: str, **fields) -> dict:
    """A message of the given type with the current schema version."""
    return {"v": SCHEMA_VERSION, "type": type_, **fields}
