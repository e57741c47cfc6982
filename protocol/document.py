"""The protocol's definitions as documents: JSON Schema for other languages, the field tables of
PROTOCOL.md. Both come from protocol/schema.py, so neither can drift from the code.

* `json_schema(names)`: a JSON Schema (draft 2020-12) document whose `oneOf` holds the named
  messages (all by default), tagged by `type`, with every map they contain under `$defs`.
  It describes a message in its JSON-able form (`jsonable`): numpy arrays as nested lists.
* `tables()`: the markdown field tables; `rewrite(text)` puts them between the markers of
  PROTOCOL.md (`gazelab protocol tables --write`).
"""
from __future__ import annotations

import json
import re
from pathlib import Path

import msgspec
import numpy as np

from protocol import config, schema

DIALECT = "https://json-schema.org/draft/2020-12/schema"
BEGIN = "<!-- BEGIN FIELD TABLES: generated from protocol/schema.py by `gazelab protocol tables --write`; do not edit -->"
END = "<!-- END FIELD TABLES -->"
PROTOCOL_MD = Path(__file__).with_name("PROTOCOL.md")
_FINITE = 1.7976931348623157e308


def _hook(t):
    """JSON Schema of the types msgspec does not know: the float arrays."""
    if isinstance(t, type) and issubclass(t, schema.FloatArray):
        node: dict = {"type": "number"}
        for axis in range(t.ndim_):
            node = {"type": "array", "items": node}
            if axis == 0 and t.last is not None:
                node.update(minItems=t.last, maxItems=t.last)
        node["x-gazelab-array"] = {"msgpack_ext": 1, "dtypes": ["<f4", "<f8"], "ndim": t.ndim_, "last": t.last}
        node["description"] = (f"a float array of {t.ndim_} axes{'' if t.last is None else f', the last of {t.last}'}, "
                               "finite; on the msgpack wire extension type 1 holding [dtype, shape, raw little-endian "
                               "bytes], in JSON nested lists")
        return node
    raise NotImplementedError(t)


def message_names() -> list[str]:
    return list(schema.MESSAGES)


def json_schema(names: list[str] | None = None) -> dict:
    """A JSON Schema document for the named message types (all if None)."""
    names = names or message_names()
    unknown = [n for n in names if n not in schema.MESSAGES]
    if unknown:
        raise KeyError(f"no message type {', '.join(unknown)} (there are: {', '.join(message_names())})")
    refs, defs = msgspec.json.schema_components([*(schema.MESSAGES[n] for n in names), *schema.EXPORTED_PARTS],
                                                schema_hook=_hook, ref_template="#/$defs/{name}")
    refs = refs[:len(names)]
    defs = complete(defs)
    title = names[0] if len(names) == 1 else "message"
    return {
        "$schema": DIALECT,
        "$id": f"https://gazelab.invalid/protocol/v{schema.SCHEMA_VERSION}/{title}.schema.json",
        "title": f"gazelab protocol v{schema.SCHEMA_VERSION}: {title}",
        "description": "A gazelab payload in JSON-able form: the msgpack map decoded, with numpy arrays (msgpack "
                       "extension type 1) as nested lists. Tagged by `type`; `v` is the schema version. "
                       "Generated from protocol/schema.py (protocol/PROTOCOL.md).",
        **(refs[0] if len(refs) == 1 else {"oneOf": list(refs)}),
        "$defs": defs,
    }


def complete(defs: dict) -> dict:
    """The definitions with what msgspec's own schema leaves out: the TrialConfig (a dataclass
    validated by its own code), the rules across fields (schema.RULES: a frame carries a camera,
    a log record's data by its kind), the export-only enums, and a NaN guard on every number
    (JSON Schema's minimum/maximum let NaN through in validators that test `x < minimum`)."""
    defs = {**defs, "TrialConfig": config.json_schema()}
    for name, rules in schema.RULES.items():
        if name in defs:
            defs[name] = {**defs[name], "allOf": [*defs[name].get("allOf", ()), *rules]}
    for name, enums in schema.RULE_ENUMS.items():
        for field, values in (enums.items() if name in defs else ()):
            defs[name]["properties"][field] = {**defs[name]["properties"][field], "enum": values}
    return _guard_nan(defs)


def _guard_nan(node):
    if isinstance(node, list):
        return [_guard_nan(n) for n in node]
    if not isinstance(node, dict):
        return node
    out = {k: _guard_nan(v) for k, v in node.items()}
    if out.get("type") == "number" and "not" not in out:
        out.update(config.NOT_NAN)
    return out


def jsonable(msg):
    """A decoded message in the JSON-able form the schema describes (arrays as nested lists)."""
    def hook(x):
        if isinstance(x, np.ndarray):
            return x.tolist()
        raise TypeError(f"cannot convert {type(x).__name__}")
    return msgspec.to_builtins(msg, enc_hook=hook)


# -- field tables ------------------------------------------------------------------------------------

def _type(node: dict, defs: dict) -> str:
    """A schema node in words."""
    if "$ref" in node:
        name = node["$ref"].rsplit("/", 1)[1]
        return f"[{_part(name)}](#{_part(name)})"
    if "x-gazelab-array" in node:
        a = node["x-gazelab-array"]
        shape = "×".join(["N"] * (a["ndim"] - 1) + [str(a["last"] if a["last"] is not None else "N")])
        return f"float array {shape} (ext 1)"
    if "enum" in node:
        return " \\| ".join(json.dumps(v) for v in node["enum"])
    if "anyOf" in node:
        members = [m for m in node["anyOf"] if m.get("type") != "null"]
        kinds = {m.get("type") for m in members}
        if kinds == {"integer", "number"}:                   # int | float: a number, an int stays an int
            return _number(next(m for m in members if m["type"] == "number"))
        return " or ".join(_type(m, defs) for m in members)
    t = node.get("type")
    if t == "integer":
        return "int" + (f" ≥ {node['minimum']}" if "minimum" in node else "")
    if t == "number":
        return _number(node)
    if t == "string":
        return "bytes (base64 in JSON)" if node.get("contentEncoding") == "base64" else "string"
    if t == "boolean":
        return "bool"
    if t == "array":
        item = _type(node.get("items", {}), defs)
        lo, hi = node.get("minItems"), node.get("maxItems")
        if lo is not None and lo == hi:
            return f"[{item} × {lo}]"
        return f"list of {item}" + (f" (≤ {hi})" if hi is not None and hi != 10_000 else "")
    if t == "object":
        return "map"
    return "any"


def _number(node: dict) -> str:
    lo = node.get("minimum")
    return "number" + (f" ≥ {lo:g}" if lo is not None and lo > -_FINITE else "")


def _part(name: str) -> str:
    """A Struct name as the tables spell it: ArmResult -> arm_result."""
    return re.sub(r"(?<!^)(?=[A-Z])", "_", name).lower()


def _table(name: str, node: dict, defs: dict) -> list[str]:
    required = set(node.get("required", ()))
    out = [f"#### {_part(name)}", "", node.get("description", ""), "",
           "| field | type | | description |", "|---|---|---|---|"]
    for field, sub in node["properties"].items():
        nullable = any(m.get("type") == "null" for m in sub.get("anyOf", ()))
        need = "required" if field in required else "optional"
        if field == "type" and "enum" in sub:
            desc = "the message type"
        else:
            desc = sub.get("description", "")
            if "$ref" in sub and not desc:
                desc = defs[sub["$ref"].rsplit("/", 1)[1]].get("description", "")
        out.append(f"| `{field}` | {_type(sub, defs)}{' or nil' if nullable else ''} | {need} | {desc} |")
    return out + [""]


def tables() -> str:
    """The field tables of every message and of the maps inside them, in markdown."""
    doc = json_schema()
    defs = doc["$defs"]
    messages = {schema.MESSAGES[n].__name__ for n in message_names()}
    lines = ["Generated from `protocol/schema.py`. *optional* fields may be absent or nil; a field marked "
             "\"or nil\" may be nil. Numbers are finite (JSON has no NaN or infinity); an integer may stand "
             "for a number. No other fields are allowed. The same definitions as JSON Schema: "
             "`gazelab protocol schema`.", "", "### Messages", ""]
    for n in message_names():
        lines += _table(schema.MESSAGES[n].__name__, defs[schema.MESSAGES[n].__name__], defs)
    lines += ["### Maps inside messages", ""]
    for name, node in defs.items():
        if name not in messages:
            lines += _table(name, node, defs)
    return "\n".join(lines).rstrip() + "\n"


def rewrite(text: str) -> str:
    """PROTOCOL.md's text with the generated tables between its markers."""
    if BEGIN not in text or END not in text:
        raise ValueError(f"PROTOCOL.md has no markers {BEGIN!r} ... {END!r}")
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    return f"{head}{BEGIN}\n{tables()}{END}{tail}"
