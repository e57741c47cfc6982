"""What the verbs' parsers share: the parser that turns bad input into one line and exit 2, the
argparse types (an endpoint, a number in a range, a worker id, a seed) and the options several
verbs take. The only place besides the verbs' own modules where argparse is used."""
from __future__ import annotations

import argparse
import os
import re

from protocol.errors import ConfigError, UsageError

MIN_LEASE_MS, MAX_LEASE_MS = 500, 600_000   # below 500 ms a busy process on a shared core can miss its keep-alives
ENDPOINT = re.compile(r"^(tcp|udp|tls|quic|ws)/(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9.-]+):(\d{1,5})$")


def endpoint(text: str) -> str:
    """A Zenoh locator such as tcp/127.0.0.1:7447 (argparse type)."""
    m = ENDPOINT.match(text)
    if not m or not 0 < int(m.group(3)) < 65536:
        raise argparse.ArgumentTypeError(f"{text!r} is not an endpoint like tcp/127.0.0.1:7447 (protocol/host:port)")
    return text


def ranged(kind, lo, hi, what=""):
    """An argparse type: a finite number of `kind` in [lo, hi]."""
    def parse(text):
        try:
            x = kind(text)
        except (TypeError, ValueError):
            raise argparse.ArgumentTypeError(f"invalid {kind.__name__} value: {text!r}") from None
        if not (lo <= x <= hi):        # also false for nan
            raise argparse.ArgumentTypeError(f"{text} is outside [{lo}, {hi}]{what}")
        return x
    parse.__name__ = kind.__name__
    return parse


def worker_id(text: str) -> str:
    if not re.fullmatch(r"[A-Za-z0-9_.-]{1,200}", text):
        raise argparse.ArgumentTypeError(f"{text!r} may only hold letters, digits, '_', '.', '-'")
    return text


SEED = ranged(int, 0, 2 ** 63 - 1, " (seeds are in [0, 2^63))")
DEFAULT_SECRETS = os.environ.get("GAZELAB_SECRETS", os.path.join("~", ".gazelab", "secrets"))


class Parser(argparse.ArgumentParser):
    def error(self, message):
        raise UsageError(f"{self.prog}: {message} (see {self.prog} --help)")


class _Formatter(argparse.ArgumentDefaultsHelpFormatter):
    """argparse's, but a description's lines that begin with two spaces (example commands) stay
    lines of their own; the rest is reflowed as usual."""

    def _fill_text(self, text, width, indent):
        out, para = [], []
        for line in text.splitlines():
            if line.startswith("  "):
                if para:
                    out.append(super()._fill_text(" ".join(para), width, indent))
                    para = []
                out.append(indent + line)
            else:
                para.append(line)
        if para:
            out.append(super()._fill_text(" ".join(para), width, indent))
        return "\n".join(out)


def fmt(prog):
    return _Formatter(prog, max_help_position=32)


def selection_args(p):
    """--db and --sweep of the verbs that read stored trials (report, analyze)."""
    p.add_argument("--db", default="results.db", help="SQLite results store (opened read-only)")
    p.add_argument("--sweep", default=None, help="only this sweep's trials (None: every stored trial)")


def pool_args(p):
    p.add_argument("--retries", type=ranged(int, 0, 100), default=2,
                   help="zenoh: times a trial lost to its workers (a worker killed, frozen past its lease, cut "
                        "off) is run again on others; each loss is stored in table attempts")


def parse_settings(items) -> dict:
    """`--set FIELD=VALUE` pairs as TrialConfig fields, each VALUE read as its field's type."""
    from protocol.config import TrialConfig
    fields = TrialConfig.__dataclass_fields__
    out = {}
    for item in items or ():
        name, sep, value = str(item).partition("=")
        name = name.strip().replace("-", "_")
        if not sep or name not in fields:
            raise ConfigError(f"--set {item!r}: expected FIELD=VALUE with FIELD one of: "
                              f"{', '.join(sorted(f for f in fields if f not in ('fov', 'seed', 'strategy', 'task')))}")
        kind = type(fields[name].default)
        try:
            out[name] = value if kind is str else (kind(float(value)) if kind is int else kind(value))
        except ValueError:
            raise ConfigError(f"--set {name}: {value!r} is not a valid {kind.__name__}") from None
    return out


def size_args(p):
    """--max-trials of the verbs that run sweeps (None: orchestrator/run/sweep.py's MAX_TRIALS)."""
    p.add_argument("--max-trials", type=ranged(int, 1, 2 ** 63 - 1), default=None,
                   help="refuse a sweep of more trials than this; its size is counted before anything is built "
                        "(default: 50,000, MAX_TRIALS in orchestrator/run/sweep.py)")
