"""The wire tap (`gazelab tap`): every message of a router's trials recorded to a file, and the
file checked against the exported schemas (docs/security.md, 'The tap'; PROTOCOL.md).

The tap logs in as user `tap`, whom the router's access rules (orchestrator/run/security.py,
from protocol/graph.py's OBSERVERS) let subscribe to every key of PROTOCOL.md and watch every
liveliness token, and let put nothing: it may read and never publish. Zenoh's `**` matches no
chunk that starts with '@', so the tap subscribes to the `@` keys by name (`@control`,
`@errors/*`, `@ready/*`, the workers' `assign`) besides `gazelab/**`, and watches the
`@workers` and `@orchestrator` tokens.

A recording is JSON lines, one record a message, in the order received:

    {"n": 0, "time": 1766189000.123456, "key": "gazelab/t1/sim/event/frame+left+right",
     "type": "event", "payload": {... the msgpack map decoded, arrays as nested lists, bytes base64 ...}}

a liveliness token's coming or going as {"n", "time", "key", "liveliness": "put" | "delete"}, and
a payload that does not decode as {"n", "time", "key", "error": why, "raw": base64}. Non-finite
floats are written as JSON's NaN / Infinity extensions (Python's json reads them), so that a
record keeps what was sent and the check can name it.

`check(path)` validates each payload record against the definition of its `type` in
`gazelab protocol schema` (jsonschema, Draft 2020-12) and says, per bad record, which field and why.
"""
from __future__ import annotations

import base64
import json
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from orchestrator.run.security import client_auth
from protocol import document, keys, schema
from protocol.codec import DecodeError, decode
from protocol.graph import OBSERVERS, absolute
from protocol.errors import UsageError
from services.runtime.bus import zenoh_config

USER = "tap"
HISTORY = True       # tokens already up when the tap starts are recorded too
TOKENS = (keys.workers("*"), f"{keys.ROOT}/*/@orchestrator")      # the liveliness tokens it watches


def subscriptions(trial: str | None = None) -> list[str]:
    """The key expressions the tap subscribes to: all of OBSERVERS['tap'].reads, or one trial's
    (its keys, and the workers' assignments, which name the trial in their payload)."""
    exprs = [absolute(k) for k in OBSERVERS[USER].reads]
    if trial is None:
        return exprs
    prefix = keys.trial(trial)
    return [e.replace(f"{keys.ROOT}/*/", f"{prefix}/", 1) if e.startswith(f"{keys.ROOT}/*/") else
            (f"{prefix}/**" if e == f"{keys.ROOT}/**" else e) for e in exprs]


def _jsonable_payload(data: bytes):
    msg = decode(data)
    return msg.get("type"), document.jsonable(msg)


@dataclass
class Recorder:
    """Writes one record a message to `out` (a text file open for writing); thread-safe."""
    out: object
    trial: str | None = None
    counts: dict = field(default_factory=dict)
    n: int = 0
    lock: threading.Lock = field(default_factory=threading.Lock)

    def _write(self, rec: dict):
        with self.lock:
            rec = {"n": self.n, "time": round(time.time(), 6), **rec}
            self.n += 1
            self.out.write(json.dumps(rec, separators=(",", ":")) + "\n")

    def message(self, key: str, data: bytes):
        try:
            typ, payload = _jsonable_payload(data)
        except DecodeError as e:
            self.counts["undecodable"] = self.counts.get("undecodable", 0) + 1
            self._write({"key": key, "error": str(e), "raw": base64.b64encode(bytes(data)).decode()})
            return
        if self.trial is not None and "/@workers/" in key and payload.get("trial") != self.trial:
            return                          # another trial's assignment
        self.counts[typ] = self.counts.get(typ, 0) + 1
        self._write({"key": key, "type": typ, "payload": payload})

    def token(self, key: str, alive: bool):
        if self.trial is not None and "/@orchestrator" in key and not key.startswith(keys.trial(self.trial) + "/"):
            return
        self.counts["liveliness"] = self.counts.get("liveliness", 0) + 1
        self._write({"key": key, "liveliness": "put" if alive else "delete"})


class Tap:
    """A recording session on a router: `with Tap(session, path) as tap:` ... `tap.counts`."""

    def __init__(self, session, path: str | Path, trial: str | None = None):
        self.session, self.path, self.trial = session, Path(path), trial
        self._handles = []

    def __enter__(self):
        import zenoh
        if not self.path.parent.is_dir():
            raise UsageError(f"no folder {self.path.parent} for the recording {self.path}")
        self._file = self.path.open("w", buffering=1)
        self.recorder = Recorder(self._file, self.trial)
        rec = self.recorder

        def on_sample(sample):
            if sample.kind == zenoh.SampleKind.PUT:
                rec.message(str(sample.key_expr), sample.payload.to_bytes())

        def on_token(sample):
            rec.token(str(sample.key_expr), sample.kind != zenoh.SampleKind.DELETE)

        for expr in subscriptions(self.trial):
            self._handles.append(self.session.declare_subscriber(expr, zenoh.handlers.Callback(on_sample, indirect=False)))
        for expr in TOKENS:
            self._handles.append(self.session.liveliness().declare_subscriber(
                expr, zenoh.handlers.Callback(on_token, indirect=False), history=HISTORY))
        return self

    @property
    def counts(self) -> dict:
        return dict(self.recorder.counts)

    def __exit__(self, *exc):
        for h in self._handles:
            try:
                h.undeclare()
            except Exception:  # noqa: BLE001 - the session may be closing
                pass
        self._handles = []
        with self.recorder.lock:
            self._file.close()


def tap_session_config(connect: str, secrets: str):
    """A Zenoh client logged in as the tap (orchestrator/run/security.py)."""
    return zenoh_config(connect=connect, mode="client", auth=client_auth(secrets, USER))


# -- the check ---------------------------------------------------------------------------------------

@dataclass
class Problem:
    n: int              # the record's number (its line, from 0)
    key: str
    field: str          # the offending field's path in the payload, e.g. records/3/data/duration
    why: str

    def __str__(self):
        return f"record {self.n} ({self.key}): {self.field or '(the message)'}: {self.why}"


def _validators():
    import jsonschema
    doc = document.json_schema()
    return {t: jsonschema.Draft202012Validator({"$ref": f"#/$defs/{cls.__name__}", "$defs": doc["$defs"]})
            for t, cls in schema.MESSAGES.items()}


def _path(err) -> str:
    """The field an error is about: its path, and for a missing field the field's name."""
    parts = [str(p) for p in err.absolute_path]
    if err.validator == "required":
        missing = err.message.split("'")[1] if "'" in err.message else ""
        parts.append(missing)
    elif err.validator == "additionalProperties" and "'" in err.message:
        parts.append(err.message.split("'")[1])
    return "/".join(p for p in parts if p)


def _deepest(err):
    """The most specific of an error and the errors of the rules it comes from (if/then, allOf)."""
    best = err
    for sub in err.context or ():
        d = _deepest(sub)
        if len(list(d.absolute_path)) > len(list(best.absolute_path)):
            best = d
    return best


def check(path: str | Path) -> tuple[dict, list[Problem]]:
    """Validate every record of a recording: (counts by type, problems). A payload record is
    checked against its type's definition; a record that does not decode is a problem."""
    path = Path(path)
    try:
        lines = path.read_text().splitlines()
    except OSError as e:
        raise UsageError(f"cannot read the recording {path}: {e.strerror or e}") from None
    vs = _validators()
    counts: dict = {}
    problems: list[Problem] = []
    for i, line in enumerate(lines):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
        except ValueError as e:
            problems.append(Problem(i, "?", "", f"not a JSON record: {e}"))
            continue
        key = rec.get("key", "?")
        if "liveliness" in rec:
            counts["liveliness"] = counts.get("liveliness", 0) + 1
            continue
        if "error" in rec:
            problems.append(Problem(i, key, "", f"the payload does not decode: {rec['error']}"))
            continue
        payload, typ = rec.get("payload"), rec.get("type")
        if typ not in vs or not isinstance(payload, dict):
            problems.append(Problem(i, key, "type", f"unknown message type {typ!r}"))
            continue
        counts[typ] = counts.get(typ, 0) + 1
        for err in sorted(vs[typ].iter_errors(payload), key=lambda e: list(map(str, e.absolute_path))):
            d = _deepest(err)
            problems.append(Problem(i, key, _path(d), d.message[:300]))
    return counts, problems
