"""The service graph is declared once (protocol/graph.py): the router's access rules come from it,
and every service's subscriptions and publications in a real trial lie within what the graph
gives its login (one per role: each arm its own)."""
import re

import pytest
import zenoh

from orchestrator.run.collector import Collector
from orchestrator.run.security import acl
from orchestrator.run.trial import start_local
from orchestrator.run.services import build, roles
from protocol import graph
from protocol.config import TrialConfig
from services.runtime.bus import LocalBus
from tests.helpers import REPO


def within(key: str, exprs) -> bool:
    return any(zenoh.KeyExpr(e).includes(zenoh.KeyExpr(key)) for e in exprs)


def test_the_routers_rules_are_the_graphs():
    a = acl()
    rules = {r["id"]: r["key_exprs"] for r in a["rules"]}
    assert [p["subjects"] for p in a["policies"]] == [[u] for u in [*graph.GRAPH, *graph.OBSERVERS]]
    for user in graph.GRAPH:
        assert rules.get(f"{user}-publishes", []) == graph.publishes(user)
        assert rules[f"{user}-reads"] == rules[f"{user}-receives"] == graph.reads(user)


def test_docs_security_tables_the_graph():
    """docs/security.md's table of who publishes and reads what says what protocol/graph.py declares."""
    def short(expr):
        return expr.removeprefix("gazelab/").replace("*/", "T/", 1) if expr.startswith("gazelab/*/") else \
            expr.removeprefix("gazelab/")
    rows = {}
    for line in (REPO / "docs" / "security.md").read_text().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 4 and cells[0] in graph.GRAPH:
            rows[cells[0]] = [re.findall(r"`([^`]+)`", c) for c in cells[1:3]]
    assert set(rows) == set(graph.GRAPH)
    for user, (pub, read) in rows.items():
        assert pub == [short(k) for k in graph.publishes(user)], user
        assert read == [short(k) for k in graph.reads(user)], user


def test_what_one_kind_reads_another_publishes():
    for user in graph.GRAPH:
        for expr in graph.reads(user):
            sources = [u for u in graph.GRAPH if u != user and any(
                zenoh.KeyExpr(p).intersects(zenoh.KeyExpr(expr))
                for p in graph.publishes(u))]
            assert sources, f"{user} reads {expr}, which no other kind publishes"


class Tap:
    """One service's view of the shared local bus: what it subscribes to and publishes is noted."""

    def __init__(self, bus, kind: str, seen: dict):
        self._bus, self._kind, self._seen = bus, kind, seen

    def subscribe(self, key, cb):
        self._seen["reads"].append((self._kind, key))
        return self._bus.subscribe(key, cb)

    def publish(self, key, payload):
        self._seen["publishes"].append((self._kind, key))
        return self._bus.publish(key, payload)

    def __getattr__(self, name):
        return getattr(self._bus, name)


@pytest.mark.parametrize("setting", [
    dict(strategy="rug"),                                          # the gaze reads the arms' commands
    dict(strategy="roundrobin", range_mode="belief"),              # perception reads beliefs
    dict(strategy="unc", task="johansson"),
    dict(strategy="oracle", driver="kinematic"),
])
def test_every_service_stays_within_its_kinds_keys(setting):
    tid = "tgraph"
    config = TrialConfig(seed=2, duration_s=40, **setting)
    bus = LocalBus()
    col = Collector(bus, tid)
    seen = {"reads": [], "publishes": []}
    services = [build(role, tid, config, Tap(bus, role, seen)) for role in roles(config.task)]
    start_local(bus, tid, services, col)
    for s in services:
        s.detach()
    assert col.summary is not None and col.summary["status"] == "completed"
    kinds = set(roles(config.task))             # each role its own login
    assert {k for k, _ in seen["reads"]} == kinds and {k for k, _ in seen["publishes"]} == kinds
    for kind, key in seen["reads"]:
        assert within(key, graph.reads(kind)), f"{kind} subscribes to {key}, outside protocol/graph.py"
    for kind, key in set(seen["publishes"]):
        assert within(key, graph.publishes(kind)), f"{kind} publishes on {key}, outside protocol/graph.py"
