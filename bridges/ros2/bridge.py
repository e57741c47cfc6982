"""The ROS 2 bridge process (`gazelab bridge ros2`, docs/ros2.md): reads a trial's traffic on
gazelab's router and republishes it as ROS 2 topics in rmw_zenoh's wire format, so that a ROS 2
node on rmw_zenoh (`ros2 topic list`, `ros2 topic echo`, RViz) sees gazelab.

On the gazelab side it is a client with its own login (`bridge`: it may read the keys below and
publish nothing; orchestrator/run/security.py); it subscribes to a trial's (or every trial's)
events, beliefs, arm and gaze commands and summary, and decodes and validates each message as any
service does (protocol/codec.py): a malformed one is counted and dropped, the bridge goes on.
On the ROS 2 side (a session of its own joined to the ROS 2 system's router, or the same session
on a router without logins) it is one ROS 2 node, `/gazelab/bridge`: a node liveliness token while
it runs, and per topic a publisher token (MP) declared when the topic's first sample comes and
undeclared when its trial ends, so `ros2 topic list` shows what is live. Every sample carries
rmw_zenoh's attachment (sequence number, source timestamp, the publisher's GID). A trial that ends
without a summary (its orchestrator's `@orchestrator` token gone) has its topics removed too.

Samples are received on Zenoh's threads and queued; this process's thread decodes, maps and
publishes them in the order they came (services/runtime/bus.py `ZenohBus.pump`). A publisher puts
with CongestionControl.BLOCK, reliably: a ROS 2 side slower than the trial slows the bridge's
queue, never the trial (the bridge publishes nothing to gazelab).
"""
from __future__ import annotations

import sys
import time
from collections import Counter, OrderedDict
from dataclasses import dataclass, field

from bridges.ros2 import messages as rm
from bridges.ros2.rmw_zenoh import PUBLISHER, Node, QoS, attachment, gid, ros_token, topic_key
from protocol import keys
from protocol.codec import DecodeError, receive
from protocol.messages import InvalidMessage
from services.runtime.bus import ZenohBus

NODE_NAME = "bridge"
TIMES_KEPT = 512          # per trial: the times of the last events, for the commands that answer them


def trial_of(key: str) -> str:
    return str(key).split("/")[1]


def gazelab_keys(trial: str = "*") -> dict[str, str]:
    """What the bridge reads: key expression -> message type (the graph's `bridge` reads, protocol/graph.py)."""
    p = f"{keys.ROOT}/{trial}"
    return {f"{p}/sim/event/**": "event", f"{p}/memory/beliefs/**": "beliefs", f"{p}/arm/*/command": "arm_command",
            f"{p}/gaze/command": "gaze_command", f"{p}/sim/summary": "summary"}


@dataclass
class _Publisher:
    token_key: str
    key: str
    gid: bytes
    token: object
    pub: object
    seq: int = 0


@dataclass
class Ros2Bridge:
    """Bridge one trial (`trial`) or every trial ("*") of `gazelab_session` onto `ros_session`."""
    gazelab_session: object
    ros_session: object
    domain_id: int = 0
    namespace: str = "gazelab"
    trial: str = "*"
    qos: QoS = field(default_factory=QoS)
    log: object = sys.stderr
    received: Counter = field(default_factory=Counter)
    published: Counter = field(default_factory=Counter)
    rejected: int = 0
    ended: list = field(default_factory=list)          # trials whose summary came

    def __post_init__(self):
        import zenoh
        self._zenoh = zenoh
        self.namespace = "/" + "/".join(ros_token(p) for p in self.namespace.strip("/").split("/"))
        self.node = Node(self.domain_id, str(self.ros_session.zid()), 0, self.namespace, NODE_NAME)
        self._next_entity = 1
        self._pubs: dict[tuple[str, str], _Publisher] = {}
        self._times: dict[str, OrderedDict] = {}
        self.bus = ZenohBus(self.gazelab_session)
        self._node_token = self.ros_session.liveliness().declare_token(self.node.token())
        self._subs = [self.bus.subscribe(k, lambda key, payload, t=t: self._on(key, payload, t))
                      for k, t in gazelab_keys(self.trial).items()]
        # a trial that ends without a summary (its orchestrator gone) leaves the graph all the same
        self._subs.append(self.bus.watch_tokens(keys.orchestrator_token(self.trial) if self.trial != "*"
                                                else f"{keys.ROOT}/*/@orchestrator", self._on_orchestrator))

    # -- the ROS 2 side -------------------------------------------------------------------
    def topic_name(self, trial: str, topic: str) -> str:
        return f"{self.namespace}/{ros_token(trial)}/{topic}"

    def _publisher(self, trial: str, topic: str, ros_type: str) -> _Publisher:
        p = self._pubs.get((trial, topic))
        if p is None:
            name, h = self.topic_name(trial, topic), rm.type_hash(ros_type)
            token_key = self.node.entity_token(self._next_entity, PUBLISHER, name, ros_type, h, self.qos)
            self._next_entity += 1
            key = topic_key(self.domain_id, name, ros_type, h)
            p = _Publisher(token_key, key, gid(token_key), self.ros_session.liveliness().declare_token(token_key),
                           self.ros_session.declare_publisher(key, congestion_control=self._zenoh.CongestionControl.BLOCK,
                                                              reliability=self._zenoh.Reliability.RELIABLE))
            self._pubs[(trial, topic)] = p
        return p

    def publish(self, trial: str, out: rm.Out):
        p = self._publisher(trial, out.topic, out.ros_type)
        p.seq += 1
        p.pub.put(rm.serialize(out.msg, out.ros_type), attachment=attachment(p.seq, time.time_ns(), p.gid))
        self.published[out.topic] += 1

    def end_trial(self, trial: str):
        """Undeclare the trial's publishers and their tokens: its topics leave `ros2 topic list`."""
        for k in [k for k in self._pubs if k[0] == trial]:
            p = self._pubs.pop(k)
            for ent in (p.pub, p.token):
                try:
                    ent.undeclare()
                except Exception:  # noqa: BLE001 - the session may be closing
                    pass
        self._times.pop(trial, None)
        self.ended.append(trial)

    # -- the gazelab side -----------------------------------------------------------------
    def _time(self, trial: str, seq: int, t: float | None = None) -> float:
        times = self._times.setdefault(trial, OrderedDict())
        if t is not None:
            times[seq] = t
            while len(times) > TIMES_KEPT:
                times.popitem(last=False)
            return t
        return times.get(seq, next(reversed(times.values()), 0.0) if times else 0.0)

    def _on(self, key: str, payload: bytes, mtype: str):
        trial = trial_of(key)
        try:
            msg = receive(payload, mtype)
        except (DecodeError, InvalidMessage) as e:
            self.rejected += 1
            print(f"gazelab bridge: rejected a message on {key}: {e}", file=self.log)
            return
        self.received[mtype] += 1
        if mtype == "summary":
            self.end_trial(trial)
            return
        if mtype == "event":
            outs = rm.from_event(msg)
            self._time(trial, msg["seq"], msg["t"])
        elif mtype == "beliefs":
            outs = rm.from_beliefs(msg)
            self._time(trial, msg["seq"], msg["t"])
        elif mtype == "arm_command":
            outs = rm.from_arm_command(msg, self._time(trial, msg["seq"]))
        else:
            outs = rm.from_gaze_command(msg, self._time(trial, msg["seq"]))
        for out in outs:
            self.publish(trial, out)

    def _on_orchestrator(self, key: str, alive: bool):
        trial = trial_of(key)
        if not alive and (trial in self._times or any(k[0] == trial for k in self._pubs)):
            self.end_trial(trial)

    def pump(self, timeout: float) -> bool:
        return self.bus.pump(timeout)

    def run(self, stop=lambda: False):
        """Handle messages until stop() (or, bridging one trial, until its summary came)."""
        while not stop() and not (self.trial != "*" and self.ended):
            self.pump(0.1)

    def stats(self) -> dict:
        return {"received": dict(self.received), "published": dict(self.published), "rejected": self.rejected,
                "trials_ended": list(self.ended), "node": self.node.token()}

    def close(self):
        for s in self._subs:
            self.bus.unsubscribe(s)
        for trial in {k[0] for k in self._pubs}:
            self.end_trial(trial)
        try:
            self._node_token.undeclare()
        except Exception:  # noqa: BLE001
            pass
