"""Whole trials: determinism, scoring, gaze feeding the arms, bad input, lost services."""
import json
import os
import signal
import sqlite3
import threading
import time

import pytest

from protocol import keys
from protocol.config import TrialConfig
from protocol.messages import SCHEMA_VERSION
from orchestrator.run.trial import run_local, run_zenoh
from tests.helpers import comparable_result
from tests.helpers import gazelab


@pytest.fixture(scope="module")
def rr300():
    return run_local(TrialConfig(strategy="roundrobin", threshold_cm=1.0, seed=1, duration_s=300))


def test_same_seed_same_trial_different_seed_different_trial():
    a = run_local(TrialConfig(strategy="random", seed=4, duration_s=90))
    b = run_local(TrialConfig(strategy="random", seed=4, duration_s=90))
    c = run_local(TrialConfig(strategy="random", seed=5, duration_s=90))
    assert a.summary["status"] == "completed", a.summary
    assert comparable_result(a) == comparable_result(b)
    assert comparable_result(a)[1] != comparable_result(c)[1]


def test_roundrobin_300s_places_objects(rr300):
    s = rr300.summary
    assert s["status"] == "completed", s
    assert s["objects_placed"] >= 1
    assert s["sim_time_s"] == pytest.approx(300, abs=3)
    assert s["fixations"] >= 100          # 300 s / 2.65 s per fixation
    assert sum(s["actions"].values()) > 20


def test_fixations_land_on_the_landmarks_the_arms_use(rr300):
    """Every object an arm reaches for was fixated before (it is only known through fixations)."""
    fixated_at: dict[str, list[float]] = {}
    seen: set[str] = set()
    used = 0
    fixated_before = 0
    for e in rr300.events:
        if e["kind"] == "fixation":
            seen.update(e["data"]["seen"])
            if e["data"]["landmark"]:
                fixated_at.setdefault(e["data"]["landmark"], []).append(e["t"])
        if e["kind"] == "action" and e["data"]["action"] in ("moveToObject", "moveToContainer"):
            lm = e["data"]["landmark"]
            assert lm in seen, f"{lm} targeted before any frame saw it"
            used += 1
            fixated_before += any(t <= e["t"] for t in fixated_at.get(lm, []))
    assert used > 5
    assert fixated_before / used > 0.8


def test_event_log_holds_fixations_actions_and_outcomes(rr300):
    kinds = {e["kind"] for e in rr300.events}
    assert {"fixation", "action", "outcome", "spawned", "start", "end"} <= kinds
    seqs = [e["seq"] for e in rr300.events]
    assert seqs == list(range(len(seqs)))


def test_arms_select_after_each_fixation_on_the_updated_memory(rr300):
    """arm_decisions = after_fixation (Fig. 2a): an arm whose action ends waits for the frame that
    ends the current fixation and selects on the memory that frame updated; on_action_end selects
    at once."""
    frames = {e["t"] for e in rr300.events if e["kind"] == "fixation"}
    starts = [e["t"] for e in rr300.events if e["kind"] == "action"]
    assert len(starts) > 20 and all(t in frames for t in starts)
    assert all(e["data"]["p_success"] is None or 0 <= e["data"]["p_success"] <= 1
               for e in rr300.events if e["kind"] == "action")
    other = run_local(TrialConfig(strategy="roundrobin", seed=1, duration_s=60, arm_decisions="on_action_end"))
    frames = {e["t"] for e in other.events if e["kind"] == "fixation"}
    assert sum(e["t"] not in frames for e in other.events if e["kind"] == "action") > 5


@pytest.mark.parametrize("strategy", ["unc", "ru", "rug"])
def test_the_models_decisions_are_in_the_event_log(strategy):
    res = run_local(TrialConfig(strategy=strategy, seed=1, duration_s=30))
    decisions = [e["data"] for e in res.events if e["kind"] == "decision"]
    fixations = [e for e in res.events if e["kind"] == "fixation"]
    assert len(decisions) >= len(fixations) - 2 > 5
    for d in decisions:
        if d["allocated"] is not None:
            scores = {a: c["score"] for a, c in d["arms"].items() if c is not None}
            assert d["allocated"] == max(scores, key=scores.get) and d["arms"][d["allocated"]]["landmark"] == d["landmark"]


def test_malformed_message_is_counted_reported_and_the_trial_goes_on(monkeypatch):
    from protocol.codec import encode
    from services.runtime import bus as busmod

    original = busmod.LocalBus.publish
    injected = {"/sim/event/frame": 0, "/sim/event/arm": 0, "/memory/beliefs/frame": 0}

    def publish(self, key, payload):
        original(self, key, payload)
        for part, typ in (("/sim/event/frame", "event"), ("/sim/event/arm", "event"), ("/memory/beliefs/frame", "beliefs")):
            if part in key and injected[part] < 3:
                injected[part] += 1
                original(self, key, b"\x93\x01\x02\x03")                      # msgpack, but not a map
                original(self, key, encode({"v": SCHEMA_VERSION, "type": typ, "seq": "x"}))     # bad fields
    monkeypatch.setattr(busmod.LocalBus, "publish", publish)
    # arm events exist when the arms select at their actions' ends
    res = run_local(TrialConfig(strategy="roundrobin", seed=2, duration_s=30, arm_decisions="on_action_end"))
    assert res.summary["status"] == "completed"
    errs = [e for e in res.errors if not e["fatal"]]
    assert errs and any("payload must be a map" in e["error"] for e in errs)
    assert any("seq" in e["error"] for e in errs)
    assert {e["service"] for e in errs} >= {"perception", "memory", "gaze"}


@pytest.mark.parametrize("args, why", [
    (["--strategy", "best"], "unknown strategy"),
    (["--task", "juggling"], "unknown task"),
    (["--threshold", "0"], "threshold"),
    (["--threshold", "-1"], "threshold"),
    (["--fov", "0x40"], "fov"),
    (["--duration", "0"], "duration"),
    (["--duration", "-5"], "duration"),
    (["--seed", "abc"], "invalid int"),
    (["--range-mode", "sonar"], "range-mode"),
])
def test_bad_trial_arguments_exit_2_with_one_line_and_store_nothing(tmp_path, args, why):
    db = tmp_path / "r.db"
    p = gazelab("trial", "--db", str(db), *args)
    assert p.returncode == 2
    assert len(p.stderr.strip().splitlines()) == 1 and why in p.stderr
    assert not db.exists()


def test_unwritable_db_exits_2(tmp_path):
    p = gazelab("trial", "--db", str(tmp_path / "no" / "such" / "dir" / "r.db"), "--duration", "10")
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1
    p = gazelab("trial", "--db", str(tmp_path), "--duration", "10")
    assert p.returncode == 2 and "directory" in p.stderr


def test_cli_trial_stores_summary_and_events(tmp_path):
    db = tmp_path / "r.db"
    p = gazelab("trial", "--strategy", "random", "--duration", "40", "--seed", "3", "--db", str(db), "--json")
    assert p.returncode == 0, p.stderr
    s = json.loads(p.stdout)
    for k in ("trial_id", "task", "strategy", "seed", "threshold_cm", "noise", "fov", "objects_placed",
              "fixations", "actions", "failures", "sim_time_s", "wall_s"):
        assert k in s
    con = sqlite3.connect(db)
    row = con.execute("SELECT strategy, seed, status, fixations FROM trials WHERE trial_id=?", (s["trial_id"],)).fetchone()
    assert row == ("random", 3, "completed", s["fixations"])
    n = con.execute("SELECT count(*) FROM events WHERE trial_id=? AND kind='fixation'", (s["trial_id"],)).fetchone()[0]
    assert n == s["fixations"]
    assert con.execute("PRAGMA journal_mode").fetchone()[0] == "wal"


def test_cli_trial_takes_the_papers_belief_range(tmp_path):
    db = tmp_path / "r.db"
    p = gazelab("trial", "--range-mode", "belief", "--duration", "20", "--db", str(db), "--json")
    assert p.returncode == 0, p.stderr
    cfg = json.loads(sqlite3.connect(db).execute("SELECT config FROM trials").fetchone()[0])
    assert cfg["range_mode"] == "belief"


@pytest.mark.slow
@pytest.mark.parametrize("strategy, extra", [
    ("roundrobin", {}), ("rug", {}),                     # rug: the gaze also waits for arm commands
    ("rug", {"fov": (25.0, 20.0), "visual_search": "on"}),   # visual search fixations (Sec. 4.3)
    ("oracle", {}),                                      # ground truth in the events, oracle trials only
    ("ru", {"arm_decisions": "on_action_end", "current_value": "cached"}),   # the switches' other readings
])
def test_zenoh_processes_give_the_same_trial_as_one_process(strategy, extra):
    cfg = TrialConfig(strategy=strategy, seed=7, duration_s=120, **extra)
    a = run_local(cfg)
    b = run_zenoh(cfg)
    assert b.transport == "zenoh" and b.summary["status"] == "completed", b.summary
    assert comparable_result(a) == comparable_result(b)


@pytest.mark.slow
def test_killed_service_fails_the_trial_with_a_clear_error_within_seconds():
    import zenoh

    from orchestrator.run.cluster import LocalCluster
    from orchestrator.run.trial import run_on_workers, wait_for_workers
    from services.runtime.bus import ZenohBus, zenoh_config

    with LocalCluster(lease_ms=1000) as cluster:
        with zenoh.open(cluster.session_config(1000)) as session:
            bus = ZenohBus(session)
            wait_for_workers(bus, cluster.workers, 60, cluster)
            if hasattr(os, "sched_getaffinity"):      # a trial's processes share one core, as batch tasks
                for name, proc in cluster.procs.items():
                    assert os.sched_getaffinity(proc.pid) == {cluster.cpu}, name
                    assert os.sched_getscheduler(proc.pid) == os.SCHED_BATCH, name
            out = {}

            def run():
                out["res"] = run_on_workers(bus, cluster.workers,
                                            TrialConfig(seed=1, duration_s=900, response_timeout_s=30),
                                            trial_id="tkill")
            th = threading.Thread(target=run)
            th.start()
            time.sleep(2.0)
            # the memory process answers belief queries across processes while the trial runs
            from protocol.codec import decode
            ans = decode(bus.query(keys.belief_query("tkill"), {"seq": 1}))
            assert ans["type"] == "beliefs" and ans["seq"] >= 1 and ans["landmarks"]
            t_kill = time.monotonic()
            cluster.procs["memory"].send_signal(signal.SIGKILL)
            th.join(timeout=30)
            assert not th.is_alive(), "trial hung after a service was killed"
            elapsed = time.monotonic() - t_kill
    s = out["res"].summary
    assert s["status"] == "failed"
    assert "memory" in s["error"]
    assert elapsed < 10


@pytest.mark.parametrize("strategy, range_mode", [("roundrobin", "support_plane"), ("rug", "belief")])
def test_each_service_subscribes_only_to_what_it_reads(strategy, range_mode):
    from orchestrator.run.services import ROLES, build
    from services.runtime.bus import LocalBus

    cfg = TrialConfig(strategy=strategy, seed=1, range_mode=range_mode)
    subs = {role: set(build(role, "ts", cfg, LocalBus()).inputs()) for role in ROLES}
    topics = {role: {"/".join(k.split("/")[2:4]) for k in ks} for role, ks in subs.items()}
    assert topics["memory"] == {"sim/event", "perception/observations"}
    assert topics["perception"] == ({"sim/event", "memory/beliefs"} if range_mode == "belief" else {"sim/event"})
    assert topics["arm-left"] == topics["arm-right"] == {"memory/beliefs"}
    reads_arms = strategy == "rug"
    assert topics["gaze"] == ({"memory/beliefs", "arm/left", "arm/right"} if reads_arms else {"memory/beliefs"})
    assert keys.sim_event("ts", keys.arm_event_tags()) in subs["memory"]          # frames come via perception
    assert keys.sim_event("ts", keys.frame_tags()) in subs["perception"]


def test_memory_answers_belief_queries_consistent_with_a_seq():
    from protocol.codec import decode, encode
    from protocol.messages import make
    from services.memory.service import MemoryService
    from services.runtime.bus import LocalBus

    bus = LocalBus()
    mem = MemoryService("tq", TrialConfig(seed=1), bus)
    mem.attach()
    q = keys.belief_query("tq")
    assert "not yet applied" in decode(bus.query(q, {"seq": 0}))["error"]
    # a frame event reaches memory inside perception's observations
    event = dict(seq=0, t=0.0, kind="frame", acting=[], arm_results=[], world=[], frame=True,
                 commands={"left": -1, "right": -1})
    bus.publish(keys.observations("tq"), encode(make("observations", seq=0, t=0.0, fixation=[0.45, 0.0, 0.02], event=event,
        observations=[{"landmark": "obj-1", "kind": "object", "omega": [0.45, 0.1],
                       "geometry": [134.0, 0.0, 0.0, 0.0, 0.6], "new": True}])))
    bus.drain()
    ans = decode(bus.query(q, {"seq": 0}))
    assert ans["type"] == "beliefs" and ans["seq"] == 0 and ans["landmarks"][0]["id"] == "obj-1"
    assert "not yet applied" in decode(bus.query(q, {"seq": 1}))["error"]
    assert "integer" in decode(bus.query(q, {"seq": "x"}))["error"]


def test_a_service_that_breaks_fails_the_trial_with_its_name_and_the_error(monkeypatch):
    from services.gaze.strategies import RoundRobinGaze

    def broken(self, inp):
        raise RuntimeError("strategy exploded")
    monkeypatch.setattr(RoundRobinGaze, "choose", broken)
    res = run_local(TrialConfig(strategy="roundrobin", seed=1, duration_s=30))
    assert res.summary["status"] == "failed"
    assert res.summary["error"].startswith("gaze: RuntimeError: strategy exploded")
    assert "strategies.py" in res.summary["error"] or "test_trial.py" in res.summary["error"]


def test_stepping_physics_ahead_while_the_gaze_answers_changes_nothing(monkeypatch):
    from robots.sapien_sim.driver import SimService

    cfg = TrialConfig(strategy="random", seed=8, duration_s=150)
    ahead = run_local(cfg)
    monkeypatch.setattr(SimService, "prestep", lambda self: None)
    plain = run_local(cfg)
    assert comparable_result(ahead) == comparable_result(plain)


def test_memory_reports_a_repeated_event_and_goes_on(monkeypatch):
    from services.runtime import bus as busmod

    cfg = TrialConfig(strategy="roundrobin", seed=2, duration_s=60, arm_decisions="on_action_end")   # arm events
    clean = run_local(cfg)

    original = busmod.LocalBus.publish
    sent = {"n": 0}

    def publish(self, key, payload):
        original(self, key, payload)
        if "/sim/event/arm" in key and sent["n"] < 2:
            sent["n"] += 1
            original(self, key, payload)                 # the same arm event once more
    monkeypatch.setattr(busmod.LocalBus, "publish", publish)
    res = run_local(cfg)
    assert res.summary["status"] == "completed", res.summary
    assert sum("came twice" in e["error"] for e in res.errors if e["service"] == "memory") == 2
    assert comparable_result(res) == comparable_result(clean)           # the repeat changed nothing
