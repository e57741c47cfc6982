"""The command `gazelab protocol schema|tables`: the protocol's documents (protocol/document.py)
printed or written. The documents themselves are the protocol's; the verb is the CLI's."""
from __future__ import annotations

import json
from pathlib import Path

from protocol.errors import UsageError
from protocol.document import PROTOCOL_MD, json_schema, message_names, rewrite, tables

def cmd_protocol(args) -> int:
    """`gazelab protocol schema [--out DIR|FILE] [MESSAGE ...]` and `gazelab protocol tables [--write|--check]`."""
    if args.action == "schema":
        names = args.messages or None
        try:
            doc = json_schema(names)
        except KeyError as e:
            raise UsageError(e.args[0]) from None
        if args.out is None:
            print(json.dumps(doc, indent=2))
            return 0
        out = Path(args.out)
        if out.is_dir() or args.out.endswith("/"):
            out.mkdir(parents=True, exist_ok=True)
            for n in names or message_names():
                (out / f"{n}.schema.json").write_text(json.dumps(json_schema([n]), indent=2) + "\n")
            (out / "protocol.schema.json").write_text(json.dumps(doc, indent=2) + "\n")
            print(f"wrote {len(names or message_names()) + 1} schemas to {out}/")
        else:
            if not out.parent.is_dir():
                raise UsageError(f"no folder {out.parent} for --out")
            out.write_text(json.dumps(doc, indent=2) + "\n")
            print(f"wrote {out}")
        return 0
    path = Path(args.file) if args.file else PROTOCOL_MD
    if not args.write and not args.check:
        print(tables(), end="")
        return 0
    try:
        text = path.read_text()
        new = rewrite(text)
    except (OSError, ValueError) as e:
        raise UsageError(f"tables: {e}") from None
    if args.check:
        if new != text:
            print(f"{path}: the field tables differ from protocol/schema.py; run 'gazelab protocol tables --write'")
            return 1
        print(f"{path}: the field tables match protocol/schema.py")
        return 0
    if new != text:
        path.write_text(new)
        print(f"{path}: field tables rewritten")
    else:
        print(f"{path}: field tables already up to date")
    return 0
