"""Results over Zenoh (orchestrator/results/server.py): the answers to each key kind, error replies
for bad keys, the access rule (only the orchestrator's login), and end to end through a router."""
import json
import os
import subprocess
import time

import pytest

from orchestrator.run.cluster import free_port
from orchestrator.results.server import answer
from orchestrator.run.security import acl
from orchestrator.results.store import open_readonly, open_store, store_trial
from protocol import keys
from protocol.codec import decode, encode, validate
from protocol.config import TrialConfig
from tests.helpers import GAZELAB


def put(con, seed, strategy, placed, sweep="s1", experiment="noise", noise=1.0, status="completed"):
    cfg = TrialConfig(strategy=strategy, seed=seed, sweep=sweep, experiment=experiment, noise=noise).to_dict()
    tid = f"t-{strategy}-{noise:g}-{seed}"
    s = {"trial_id": tid, "objects_placed": placed, "fixations": 5, "sim_time_s": 300.0, "wall_s": 1.0,
         "status": status, "error": None}
    store_trial(con, cfg, s, [], "local")
    return tid


@pytest.fixture
def db(tmp_path):
    path = tmp_path / "r.db"
    con = open_store(path)
    put(con, 1, "rug", 4)
    put(con, 2, "rug", 6)
    put(con, 3, "random", 1, noise=2.0)
    put(con, 4, "random", 0, noise=2.0, status="failed")
    con.close()
    return path


def ask(con, key):
    return validate(decode(encode(answer(con, key))), "results")     # the reply is a valid message


def test_each_key_kind_is_answered_from_the_store(db):
    con = open_readonly(db)
    r = ask(con, keys.results_trial("t-rug-1-1"))
    assert r["ok"] and r["result"]["summary"]["objects_placed"] == 4
    r = ask(con, keys.results_sweep("s1"))
    trials = {t["trial_id"]: t for t in r["result"]["trials"]}
    assert len(trials) == 4 and trials["t-random-2-4"]["status"] == "failed"
    assert trials["t-rug-1-2"]["placed"] == 6 and trials["t-rug-1-2"]["settings"]["noise"] == 1.0
    assert "seed" not in trials["t-rug-1-2"]["settings"]
    groups = ask(con, keys.results_sweep_summary("s1"))["result"]["groups"]
    by = {(g["strategy"], g["value"]): g for g in groups}
    assert set(by) == {("rug", "1"), ("random", "2")}                 # value: the setting varied (noise)
    assert by["rug", "1"]["n"] == 2 and by["rug", "1"]["mean_placed"] == 5.0
    assert by["random", "2"]["trials"] == 2 and by["random", "2"]["n"] == 1 and by["random", "2"]["mean_placed"] == 1.0


@pytest.mark.parametrize("key, why", [
    ("gazelab/@results/trial/nope", "no trial"),
    ("gazelab/@results/sweep/nope", "no sweep"),
    ("gazelab/@results/sweep/nope/summary", "no sweep"),
    ("gazelab/@results/**", "not a results key"),
    ("gazelab/@results/trial", "not a results key"),
    ("gazelab/@results/trial/a/b", "not a results key"),
    ("gazelab/@results/sweep/s1/other", "not a results key"),
    ("gazelab/@results/trial/$*", "may only hold"),
    ("gazelab/t1/sim/log", "not a results key"),
])
def test_a_key_it_cannot_answer_gets_an_error_reply(db, key, why):
    r = ask(open_readonly(db), key)
    assert not r["ok"] and r["result"] is None and why in r["error"]


def test_only_the_orchestrator_may_declare_or_query_results():
    rules = {r["id"]: r for r in acl()["rules"]}
    for pol in acl()["policies"]:
        on_results = [rules[rid] for rid in pol["rules"]
                      if any(k.startswith(keys.RESULTS) for k in rules[rid]["key_exprs"])]
        if pol["subjects"] == ["orchestrator"]:
            assert {m for r in on_results for m in r["messages"]} == {"declare_queryable", "query", "reply"}
        else:
            assert on_results == [], pol["id"]


@pytest.mark.parametrize("args, why", [
    (["fetch", "gazelab/t1/sim/log"], "results fetch needs a key under gazelab/@results/"),
    (["fetch"], "results fetch needs a key"),
    (["serve", "--db", "/nonexistent/r.db", "--insecure"], "does not exist"),
    (["fetch", "gazelab/@results/trial/t1", "--timeout", "0"], "--timeout"),
])
def test_bad_results_arguments_exit_2_with_one_line(args, why, capsys):
    from orchestrator.cli import main
    assert main(["results", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert why in err and len(err.splitlines()) == 1


def gazelab(*args, **kw):
    return subprocess.Popen([*GAZELAB, *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=dict(os.environ, PYTHONWARNINGS="ignore"), **kw)


@pytest.mark.slow
def test_results_are_served_over_a_router_to_the_orchestrator_login_only(db, tmp_path):
    import zenoh

    from orchestrator.run.security import client_auth, make_secrets
    from services.runtime.bus import zenoh_config

    secrets = str(make_secrets(tmp_path / "secrets"))
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = gazelab("router", "--listen", endpoint, "--secrets", secrets)
    server = gazelab("results", "serve", "--db", str(db), "--connect", endpoint, "--secrets", secrets)
    try:
        assert "serving" in server.stdout.readline()
        time.sleep(0.5)                  # the queryable's declaration reaches the router

        def fetch(key, *extra):
            p = gazelab("results", "fetch", key, "--connect", endpoint, "--secrets", secrets, *extra)
            out, err = p.communicate(timeout=60)
            return p.returncode, out, err
        code, out, _ = fetch(keys.results_trial("t-rug-1-2"))
        assert code == 0 and json.loads(out)["result"]["summary"]["objects_placed"] == 6
        code, out, _ = fetch(keys.results_sweep("s1"))
        assert code == 0 and len(json.loads(out)["result"]["trials"]) == 4
        code, out, _ = fetch(keys.results_sweep_summary("s1"))
        assert code == 0 and {g["mean_placed"] for g in json.loads(out)["result"]["groups"]} == {5.0, 1.0}
        for bad in ("gazelab/@results/**", "gazelab/@results/trial/nope", "gazelab/@results/sweep/s1/x"):
            code, out, err = fetch(bad)
            assert code == 1 and json.loads(out)["ok"] is False and json.loads(out)["error"], (bad, err)
        code, out, err = fetch("gazelab/t1/sim/log")
        assert code == 2 and "results fetch needs a key" in err and "Traceback" not in err
        assert server.poll() is None                           # still serving after the bad keys
        # another kind's login: the router drops its query, so it hears nothing
        with zenoh.open(zenoh_config(connect=endpoint, auth=client_auth(secrets, "arm-left"), mode="client")) as s:
            replies = [r for r in s.get(keys.results_trial("t-rug-1-2"), timeout=2.0) if r.ok is not None]
        assert replies == []
        # while the orchestrator's login, in the same way, is answered (the control)
        with zenoh.open(zenoh_config(connect=endpoint, auth=client_auth(secrets, "orchestrator"), mode="client")) as s:
            replies = [r for r in s.get(keys.results_trial("t-rug-1-2"), timeout=5.0) if r.ok is not None]
        assert len(replies) == 1 and decode(replies[0].ok.payload.to_bytes())["ok"]
    finally:
        for p in (server, router):
            p.terminate()
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
