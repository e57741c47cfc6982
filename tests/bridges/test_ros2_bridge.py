"""The ROS 2 bridge on real Zenoh sessions (bridges/ros2/bridge.py, `gazelab bridge ros2`): what it
publishes arrives on rmw_zenoh's keys with rmw_zenoh's attachments and liveliness tokens, and decodes
with rosbags to what gazelab sent; a malformed message is counted and the bridge goes on; a trial on
the kinematic driver over Zenoh runs with the bridge in the loop (slow: a router and six workers)."""
import json
import os
import subprocess
import sys
import threading
import time

import pytest
import zenoh

from bridges.ros2 import messages as rm
from bridges.ros2 import rmw_zenoh as rz
from bridges.ros2.bridge import Ros2Bridge
from orchestrator import cli
from orchestrator.run.cluster import LocalCluster, free_port
from orchestrator.run.trial import run_on_workers, wait_for_workers
from protocol import keys
from protocol.codec import encode
from protocol.config import TrialConfig
from services.runtime.bus import ZenohBus, zenoh_config
from tests.samples import VALID


class RosSide:
    """What a ROS 2 node on rmw_zenoh would receive: every sample under the domain (key, CDR,
    attachment) and the graph's liveliness tokens as they come and go."""

    def __init__(self, session, domain: int):
        self.samples, self.tokens, self.gone, self.lock = [], set(), set(), threading.Lock()

        def on_sample(s):
            with self.lock:
                att = s.attachment.to_bytes() if s.attachment is not None else None
                self.samples.append((str(s.key_expr), s.payload.to_bytes(), att))

        def on_token(s):
            with self.lock:
                k = str(s.key_expr)
                if s.kind == zenoh.SampleKind.DELETE:
                    self.gone.add(k)
                else:
                    self.tokens.add(k)
        self.subs = [session.declare_subscriber(f"{domain}/**", on_sample),
                     session.liveliness().declare_subscriber(f"{rz.ADMIN_SPACE}/{domain}/**", on_token, history=True)]

    def wait(self, cond, timeout=20.0):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self.lock:
                if cond():
                    return True
            time.sleep(0.05)
        return False

    def decoded(self):
        """[(topic name, ros type, message, (seq, ts, gid))] in arrival order, each decoded by rosbags."""
        out = []
        for key, payload, att in self.samples:
            domain, rest = key.split("/", 1)
            name, dds, h = rest.rsplit("/", 2)
            ros_type = rz.ros_type_name(dds)
            assert h == rm.type_hash(ros_type)
            out.append(("/" + name, ros_type, rm.deserialize(payload, ros_type), rz.parse_attachment(att)))
        return out

    def close(self):
        for s in self.subs:
            s.undeclare()


@pytest.fixture
def pair():
    """Two sessions on loopback: `bridge_side` (the bridge's) and `other` (gazelab's services and a ROS 2 node)."""
    port = free_port()
    a = zenoh.open(zenoh_config(listen=f"tcp/127.0.0.1:{port}"))
    b = zenoh.open(zenoh_config(connect=f"tcp/127.0.0.1:{port}"))
    yield a, b
    b.close()
    a.close()


def test_the_bridge_republishes_a_trials_messages_on_rmw_zenoh_keys(pair):
    bridge_side, other = pair
    ros = RosSide(other, domain=7)
    bridge = Ros2Bridge(bridge_side, bridge_side, domain_id=7, trial="t-1.x", log=open(os.devnull, "w"))
    try:
        node = bridge.node.token()
        assert ros.wait(lambda: node in ros.tokens), "the bridge's node token never arrived"
        assert node == f"@ros2_lv/7/{bridge_side.zid()}/0/0/NN/%/%gazelab/bridge"
        bus = ZenohBus(other)
        time.sleep(0.5)            # the bridge's subscriptions reach the other session
        T = "t-1.x"
        sent = [(keys.sim_event(T, "frame+left"), VALID["event"]), (keys.beliefs(T, "frame+left"), VALID["beliefs"]),
                (keys.arm_command(T, "left"), VALID["arm_command"]), (keys.gaze_command(T), VALID["gaze_command"])]
        for key, msg in sent:
            bus.publish(key, encode(msg))
        bus.publish(keys.gaze_command(T), b"\x93not a message")                 # malformed: counted, dropped
        bus.publish(keys.gaze_command(T), encode({**VALID["gaze_command"], "target": [0.0, 0.1, float("nan")]}))
        bus.publish(keys.gaze_command("another"), encode(VALID["gaze_command"]))  # another trial: not bridged
        deadline = time.monotonic() + 20
        while bridge.received["gaze_command"] + bridge.rejected < 3 and time.monotonic() < deadline:
            bridge.pump(0.1)
        assert bridge.rejected == 2 and bridge.received["gaze_command"] == 1
        assert ros.wait(lambda: len(ros.samples) == 5), ros.samples
        got = {name: (t, m, att) for name, t, m, att in ros.decoded()}
        ns = "/gazelab/t_1_x"
        assert set(got) == {f"{ns}/head/joint_states", f"{ns}/memory/beliefs", f"{ns}/arm/left/action",
                            f"{ns}/arm/left/target", f"{ns}/gaze/target"}
        target = got[f"{ns}/gaze/target"][1]
        assert [target.point.x, target.point.y, target.point.z] == VALID["gaze_command"]["target"]
        # the gaze answers beliefs seq 2, the time of which the bridge has not seen: the latest it has (event 3's)
        assert target.header.stamp.sec == 1 and target.header.stamp.nanosec == 500_000_000
        assert got[f"{ns}/arm/left/action"][1].data == "moveToObject"
        [cloud] = got[f"{ns}/memory/beliefs"][1].markers[1:]
        assert [[p.x, p.y] for p in cloud.points] == VALID["beliefs"]["landmarks"][0]["particles"].tolist()
        # every topic has its publisher token, whose GID its samples carry, and sequence numbers from 1
        pubs = {rz.parse_token(k).topic: k for k in ros.tokens if rz.parse_token(k).kind == rz.PUBLISHER}
        assert set(pubs) == set(got)
        for name, (ros_type, _, (seq, ts, gid)) in got.items():
            e = rz.parse_token(pubs[name])
            assert (e.ros_type, e.type_hash, e.node_name, e.namespace) == (ros_type, rm.type_hash(ros_type), "bridge", "/gazelab")
            assert seq == 1 and gid == rz.gid(pubs[name]) and abs(ts - time.time_ns()) < 60e9
        # the trial's summary: its topics leave the graph, the node stays until the bridge closes
        bus.publish(keys.sim_summary(T), encode(VALID["summary"]))
        bridge.run(stop=lambda: time.monotonic() > deadline)
        assert bridge.ended == [T]
        assert ros.wait(lambda: set(pubs.values()) <= ros.gone), "the trial's publisher tokens stayed"
        assert node not in ros.gone
    finally:
        bridge.close()
        ros.close()
    assert ros.wait(lambda: node in ros.gone)


def test_a_trial_whose_orchestrator_goes_without_a_summary_leaves_the_graph(pair):
    """Bridging every trial: two trials' gaze commands make two publishers; one trial's orchestrator
    token goes (the orchestrator died, no summary came): only that trial's publisher token goes."""
    bridge_side, other = pair
    ros = RosSide(other, domain=0)
    bridge = Ros2Bridge(bridge_side, bridge_side, log=open(os.devnull, "w"))
    try:
        bus = ZenohBus(other)
        owners = {t: other.liveliness().declare_token(keys.orchestrator_token(t)) for t in ("ta", "tb")}
        time.sleep(0.5)
        for t in owners:
            bus.publish(keys.gaze_command(t), encode(VALID["gaze_command"]))
        deadline = time.monotonic() + 20
        while bridge.received["gaze_command"] < 2 and time.monotonic() < deadline:
            bridge.pump(0.1)
        pubs = lambda: {rz.parse_token(k).topic: k for k in ros.tokens if rz.parse_token(k).kind == rz.PUBLISHER}  # noqa: E731
        assert ros.wait(lambda: set(pubs()) == {"/gazelab/ta/gaze/target", "/gazelab/tb/gaze/target"})
        owners.pop("ta").undeclare()
        while not bridge.ended and time.monotonic() < deadline:
            bridge.pump(0.1)
        assert bridge.ended == ["ta"]
        assert ros.wait(lambda: ros.gone == {pubs()["/gazelab/ta/gaze/target"]}), ros.gone
        owners.pop("tb").undeclare()
    finally:
        bridge.close()
        ros.close()


@pytest.mark.parametrize("args, says", [
    (["bridge", "ros2"], "give --ros-connect"),
    (["bridge", "ros2", "--insecure", "--domain", "233"], "outside [0, 232]"),
    (["bridge", "ros2", "--insecure", "--namespace", "a/9b"], "is not a ROS 2 namespace"),
    (["bridge", "ros2", "--insecure", "--trial", "a/b"], "may only hold"),
    (["bridge", "ros3"], "invalid choice"),
])
def test_bad_arguments_exit_2_with_one_line(args, says, capsys):
    assert cli.main(args) == 2
    err = capsys.readouterr().err
    assert says in err and len(err.strip().splitlines()) == 1, err


def test_without_its_login_the_bridge_says_which_file(tmp_path, capsys):
    d = tmp_path / "secrets"
    d.mkdir(mode=0o700)
    assert cli.main(["bridge", "ros2", "--secrets", str(d), "--ros-connect", "tcp/127.0.0.1:1"]) == 2
    err = capsys.readouterr().err
    assert "no credentials for 'bridge'" in err and "bridge.cred" in err, err


@pytest.mark.slow
def test_a_kinematic_trial_over_zenoh_runs_with_the_bridge_in_the_loop(tmp_path):
    """A secured local cluster runs a kinematic trial; `gazelab bridge ros2` logs in as `bridge` and
    republishes to a second router (the ROS 2 side's); a subscriber there decodes every sample with
    rosbags and finds the trial's fixations and arm actions in them, as the event log has them."""
    ros_port = free_port()
    ros_router = subprocess.Popen([sys.executable, "-m", "orchestrator.cli", "router", "--insecure", "--listen",
                                   f"tcp/127.0.0.1:{ros_port}"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    trial_id = "tbridge1"
    try:
        with LocalCluster(lease_ms=3000) as cluster, \
                zenoh.open(zenoh_config(connect=f"tcp/127.0.0.1:{ros_port}", mode="client")) as ros_session:
            ros = RosSide(ros_session, domain=3)
            bridge = subprocess.Popen([sys.executable, "-m", "orchestrator.cli", "bridge", "ros2", "--connect",
                                       cluster.endpoint, "--secrets", cluster.secrets, "--ros-connect",
                                       f"tcp/127.0.0.1:{ros_port}", "--domain", "3", "--trial", trial_id, "--json"],
                                      stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            try:
                assert ros.wait(lambda: any(rz.parse_token(k).kind == rz.NODE for k in ros.tokens), 60), \
                    "the bridge's node never joined the ROS 2 side"
                with zenoh.open(cluster.session_config(3000)) as session:
                    bus = ZenohBus(session)
                    wait_for_workers(bus, cluster.workers, 60.0, cluster)
                    time.sleep(1.0)        # the bridge's subscriptions reach the router
                    res = run_on_workers(bus, cluster.workers, TrialConfig(strategy="rug", seed=2, duration_s=60,
                                                                           driver="kinematic"), trial_id)
                out, err = bridge.communicate(timeout=60)
            finally:
                if bridge.poll() is None:
                    bridge.kill()
            assert res.summary["status"] == "completed", res.summary
            assert bridge.returncode == 0, err
            stats = json.loads(out.strip().splitlines()[-1])
            assert stats["rejected"] == 0 and stats["trials_ended"] == [trial_id]
            assert ros.wait(lambda: len(ros.samples) == sum(stats["published"].values()), 30), \
                (len(ros.samples), stats)
            got = ros.decoded()
            ros.close()
    finally:
        ros_router.terminate()
        ros_router.wait(timeout=10)
    ns = f"/gazelab/{trial_id}"
    by_topic = {}
    for name, _, m, (seq, _, _) in got:
        by_topic.setdefault(name, []).append((seq, m))
    # sequence numbers 1, 2, ... per publisher, none lost
    for name, ms in by_topic.items():
        assert [s for s, _ in ms] == list(range(1, len(ms) + 1)), name
    fixations = [e for e in res.events if e["kind"] == "fixation"]
    targets = [(m.point.x, m.point.y, m.point.z) for _, m in by_topic[f"{ns}/gaze/target"]]
    # the first fixation is the home one, no command's; each later one is at the target of the gaze
    # command before it, as the bridge published it (the last command's fixation had not ended at the end)
    logged = [tuple(f["data"]["target"]) for f in fixations]
    assert len(fixations) > 5 and len(targets) in (len(logged) - 1, len(logged))
    assert targets[:len(logged) - 1] == logged[1:]
    for side in ("left", "right"):
        actions = [e["data"]["action"] for e in res.events if e["kind"] == "action" and e["source"] == side]
        bridged = [m.data for _, m in by_topic[f"{ns}/arm/{side}/action"]]
        assert [a for a in bridged if a != "noAction"] == actions and actions, side
    assert len(by_topic[f"{ns}/memory/beliefs"]) == stats["received"]["beliefs"] >= len(fixations)
    assert len(by_topic[f"{ns}/head/joint_states"]) in (len(logged) - 1, len(logged))
