"""The command `gazelab protocol schema|tables`: the protocol's documents (protocol/document.py)
printed or written. The documents themselves are the protocol's; the verb is the CLI's."""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from protocol.errors import UsageError

def register(sub) -> None:
    pr = sub.add_parser("protocol", formatter_class=argparse.RawDescriptionHelpFormatter,
                        help="the wire protocol as data: JSON Schema, PROTOCOL.md's field tables",
                        description="The message schemas of protocol/schema.py, for a driver written in another "
                                    "language (docs/robot-driver.md).\n\n"
                                    "  schema  JSON Schema (draft 2020-12) of every message, or of the MESSAGE types named,\n"
                                    "          for a message in JSON-able form (msgpack decoded, numpy arrays as nested\n"
                                    "          lists). Printed, or --out FILE (one document), or --out DIR/ (one\n"
                                    "          <type>.schema.json per message and protocol.schema.json).\n"
                                    "  tables  the markdown field tables; --write puts them into protocol/PROTOCOL.md\n"
                                    "          between its markers, --check exits 1 if the file differs.\n\n"
                                    "examples:\n"
                                    "  gazelab protocol schema --out schemas/\n"
                                    "  gazelab protocol schema event arm_command gaze_command > driver.schema.json\n"
                                    "  gazelab protocol tables --write")
    pr.add_argument("action", choices=("schema", "tables"), help="schema | tables")
    pr.add_argument("messages", nargs="*", metavar="MESSAGE",
                    help="schema: message types (default: all of control, assign, ..., results)")
    pr.add_argument("--out", default=None, help="schema: a FILE, or a DIR/ for one file per message (default: print)")
    pr.add_argument("--write", action="store_true", help="tables: rewrite the tables in PROTOCOL.md")
    pr.add_argument("--check", action="store_true", help="tables: exit 1 if PROTOCOL.md's tables are not what the schemas give")
    pr.add_argument("--file", default=None, help="tables: the markdown file (default: protocol/PROTOCOL.md)")
    pr.set_defaults(run=cmd_protocol)


def cmd_protocol(args) -> int:
    """`gazelab protocol schema [--out DIR|FILE] [MESSAGE ...]` and `gazelab protocol tables [--write|--check]`."""
    from protocol.document import PROTOCOL_MD, json_schema, message_names, rewrite, tables
    if args.action == "tables" and args.messages:
        raise UsageError("tables takes no MESSAGE (see gazelab protocol --help)")
    if args.action == "schema" and (args.write or args.check or args.file):
        raise UsageError("--write, --check and --file are for tables, not schema (see gazelab protocol --help)")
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
